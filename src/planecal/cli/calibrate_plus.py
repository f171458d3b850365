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


#: The calibration medium of a PLUS recording when the user does not say: water at 20 C (m/s).
WATER_20C_M_S = 1482.0
#: The speed of sound a scanner assumes when the user does not say (soft tissue, m/s).
SCANNER_M_S = 1540.0


def recording_imaging_model(seq, args, nominal_spacing, kind: str):
    """The :class:`~planecal.imaging.model.ImagingModel` of a PLUS recording: the fan found in its
    images (the pixels nonzero in any frame), the speeds from the command line (the calibration
    medium water at 20 C and the scanner 1540 m/s unless given: a note says so)."""
    from planecal.imaging.model import ImagingModel
    from planecal.scan_geometry import fan_from_images

    scanner = float(args.scanner_speed or SCANNER_M_S)
    cal = float(args.calibration_speed or WATER_20C_M_S)
    if not args.calibration_speed:
        log.warning("note: the recording's medium is taken as water at 20 C (%g m/s); give --calibration-speed "
                    "(the medium's speed of sound, from its temperature) if it was not", cal)
    spacing = nominal_spacing if nominal_spacing is not None else seq_spacing(seq)
    geometry = fan_from_images(seq.images, spacing)
    imaging = float(args.imaging_speed or scanner)
    return ImagingModel(kind=kind, geometry=geometry, scanner_speed=scanner, calibration_speed=cal,
                        imaging_speed=imaging, image_size=(int(seq.images.shape[2]), int(seq.images.shape[1])),
                        nominal_spacing_mm=None if nominal_spacing is None else tuple(float(x) for x in nominal_spacing))


def seq_spacing(seq) -> tuple:
    """A recording's ``ElementSpacing`` (x, y), mm/px, or (1, 1) when it has none (PLUS writes 1 1 1)."""
    try:
        sp = [float(x) for x in str((seq.header or {}).get("ElementSpacing", "")).split()]
    except ValueError:
        sp = []
    return (sp[0], sp[1]) if len(sp) >= 2 and sp[0] > 0 and sp[1] > 0 else (1.0, 1.0)


def main_calibrate_plus(args) -> int:
    from planecal.cli.calibrate import format_calibration, ransac_overrides, timing_line, written
    from planecal.io.plus import read_sequence
    from planecal.io.plus_transforms import DEFAULT_TRANSFORM, resolve_transform
    from planecal.measurements.moving_frames import frame_twists, read_lag_document
    from planecal.pipeline.jobs import Progress, setup_logging
    from planecal.unknown_plane import calibrate_unknown_plane
    from planecal.unknown_plane.dataset_run import displayed_frames
    from planecal.unknown_plane.moving import calibrate_moving_pose_frames
    from planecal.unknown_plane.options import PlaneUnknownOptions
    from planecal.unknown_plane.plus_recording import frames_from_plus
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
    kw = dict(options=options, nominal_spacing_mm=nominal, dropped=dropped,
              image_size=(seq.images.shape[2], seq.images.shape[1]), name=path.name, imaging=imaging)
    times = {f.id: float(seq.timestamps[f.id]) + shift for f in frames}
    up = calibrate_moving_pose_frames(
        frames, lambda fr: calibrate_unknown_plane(fr, jackknife=False, **kw),
        final=lambda fr: calibrate_unknown_plane(fr, **kw), twists=frame_twists(seq.timestamps[valid], poses[valid], times),
        frame_times=list(times.values()), images=seq.images, lag=lag,
        lag_applied_s=shift if lag is not None else None,
        lag_source=("lag document" if shift else "already in the recording's poses (--lag-in-poses)")
        if lag is not None else "none")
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
