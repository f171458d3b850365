"""``planecal calibrate RECORDING.mha``: calibrate a PLUS recording of a plane whose pose is unknown.

Reads the recording (``.mha``, ``.igs.mha``, ``.nrrd``, ...), takes the probe poses
(``--transform``, default ``ProbeToReference``, composed from ``ProbeToTracker`` and
``ReferenceToTracker`` when only those are recorded), detects the plane's line in every
frame, estimates the plane in the reference frame together with the calibration
(:mod:`planecal.unknown_plane`), prints the result and writes the calibration document and
the PLUS ``ImageToProbe`` XML beside it.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import numpy as np

from planecal.io.calibration_document import write_calibration

log = logging.getLogger("planecal")

PLUS_SUFFIXES = (".mha", ".mhd", ".nrrd", ".nhdr")


def is_plus_file(path) -> bool:
    """True for a file named like a PLUS sequence (``.mha``, ``.igs.mha``, ``.seq.nrrd``, ...)."""
    p = Path(path)
    return p.is_file() and p.suffix.lower() in PLUS_SUFFIXES


def format_parameter_std(std: dict) -> str:
    """Per-parameter standard deviations for people: rotations in degrees (the document keeps
    radians), translations in mm, scales in mm/px; other keys (e.g. the plane's) as given."""
    parts = []
    for k, v in std.items():
        if k in ("rx", "ry", "rz"):
            parts.append(f"{k} {np.degrees(v):.4f} deg")
        elif k in ("tx", "ty", "tz"):
            parts.append(f"{k} {v:.4f} mm")
        elif k in ("ax", "ay"):
            parts.append(f"{k} {v:.6f} mm/px")
        else:
            parts.append(f"{k} {v:.4g}")
    return ", ".join(parts)


def recording_imaging_model(seq, args, nominal_spacing, kind: str):
    """The recording's imaging model with the command line's speeds
    (:func:`planecal.unknown_plane.plus_recording.recording_imaging_model`); a note when the
    medium is taken as water at 20 C."""
    from planecal.unknown_plane.plus_recording import WATER_20C_M_S
    from planecal.unknown_plane.plus_recording import recording_imaging_model as model_of

    if not args.calibration_speed:
        log.warning("note: the recording's medium is taken as water at 20 C (%g m/s); give --calibration-speed "
                    "(the medium's speed of sound, from its temperature) if it was not", WATER_20C_M_S)
    return model_of(seq, kind=kind, scanner_m_s=args.scanner_speed, calibration_m_s=args.calibration_speed,
                    imaging_m_s=args.imaging_speed, nominal_spacing_mm=nominal_spacing)


def seq_spacing(seq) -> tuple:
    """A recording's ``ElementSpacing`` (:func:`planecal.unknown_plane.plus_recording.element_spacing`)."""
    from planecal.unknown_plane.plus_recording import element_spacing

    return element_spacing(seq)


def main_calibrate_plus(args) -> int:
    from planecal.cli.calibrate import format_calibration, ransac_overrides, timing_line, written
    from planecal.io.plus import read_sequence
    from planecal.io.plus_transforms import DEFAULT_TRANSFORM, resolve_transform
    from planecal.measurements.moving_frames import read_lag_document
    from planecal.pipeline.jobs import Progress, setup_logging
    from planecal.unknown_plane.dataset_run import displayed_frames
    from planecal.unknown_plane.options import PlaneUnknownOptions
    from planecal.unknown_plane.plus_recording import calibrate_recording, frames_from_plus
    from planecal.unknown_plane.procedure import check_motion

    setup_logging(None)
    lag = read_lag_document(args.lag) if getattr(args, "lag", None) else None  # refused before any work
    path = Path(args.dataset)
    seq = read_sequence(path)
    log.info("read %s: %d frames of %dx%d px", path, seq.n_frames, seq.images.shape[2], seq.images.shape[1])
    options = PlaneUnknownOptions().replace(ransac=ransac_overrides(args))
    # the motion first: a recording whose poses cannot determine the calibration is refused before line detection
    poses, valid, _, _ = resolve_transform(seq, args.transform or DEFAULT_TRANSFORM)
    if valid.sum() >= 12:
        check_motion(poses[valid], options=options, name=path.name)
    shift = lag.tracker_lag_s if lag is not None and not args.lag_in_poses else 0.0
    prog = Progress(seq.n_frames, f"detecting lines in {path.name}")
    frames, dropped, used = frames_from_plus(seq, args.transform or DEFAULT_TRANSFORM, progress=prog,
                                             tracker_lag_s=shift)
    prog.finish()
    log.info("poses: %s", used)
    nominal = tuple(args.nominal_spacing) if getattr(args, "nominal_spacing", None) else None
    imaging = recording_imaging_model(seq, args, nominal, options.imaging.kind)
    frames = displayed_frames(frames, imaging)
    log.info("calibrating (plane unknown, %d frames) ...", len(frames))
    up = calibrate_recording(seq, frames, dropped, transform=args.transform, lag=lag, lag_in_poses=args.lag_in_poses,
                             options=options, nominal_spacing_mm=nominal, name=path.name, imaging=imaging)
    out = up.outcome
    wanted = args.transform or DEFAULT_TRANSFORM
    print(f"poses: {used} (in the file)" if used == wanted else f"poses: {wanted} = {used} (composed)")
    print(format_calibration(out, f"{path.name} (plane unknown)"))
    pl = up.plane_dict()
    print(f"  plane in the reference frame: n = {np.round(pl['normal'], 6).tolist()} (unit normal), d = {pl['d_mm']:.3f} mm "
          f"(std {pl.get('jackknife_std_normal_deg', pl['std_normal_deg']):.3f} deg, "
          f"{pl.get('jackknife_std_d_mm', pl['std_d_mm']):.3f} mm)")
    print(f"  residual RMS {out.rms_px:.3f} px, {up.rms_mm:.3f} mm (echo points to the plane)")
    if out.uncertainty:
        u = out.uncertainty
        print("  (the ± above are formal; they count every echo point as independent and are too small)")
        print("  misfit-aware std (frame jackknife, floored by the motion): " + format_parameter_std(u["std"])
              + f"; mapped points {u['mapped_point_std_mm']['rms_mm']:.3f} mm RMS over the image")
    print(f"  frames: {len(out.inlier_frames)} used, {len(up.dropped)} dropped")
    for i, why in up.dropped:
        print(f"    frame {i}: {why}")
    print("  " + timing_line(up.line_timing))
    for w in out.warnings:
        print(f"  WARNING: {w}")
    target = Path(args.out) if args.out else Path(f"{path.name.split('.')[0]}_calibration.json")
    extra = up.extra()
    extra["source"] = {"file": path.name, "transform": used, "frames": seq.n_frames}
    write_calibration(target, out, dataset=path.name, sequence=args.transform or DEFAULT_TRANSFORM, kind="unknown_plane", extra=extra,
                      dropped=up.dropped)
    print(written(target), file=sys.stderr)
    return 0
