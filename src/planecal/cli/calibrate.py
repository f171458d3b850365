"""``planecal calibrate data/<name>``: one calibration from all frames of a dataset.

Runs tracking, segmentation and the calibration procedure (RANSAC over all candidates, then
LM) in-process, with one progress line per stage, prints the calibration with its uncertainty
(degrees and mm; the JSON keeps radians where docs/calibration_document.md says so), and writes
``<name>_calibration.json`` in the current folder (or ``--out``; its keys are described in
docs/calibration_document.md) and the same transform beside it for PLUS (``*_plus.xml``) and
3D Slicer (``*_ImageToProbe.tfm``; docs/plus_and_slicer.md).

Exit status: 0 when written; 2 when refused (bad input, undetermined calibration: nothing is
written); 3 (:data:`planecal.trust.verdict.EXIT_INCONSISTENT`) when the calibration was written
for inspection but is known to be inconsistent with its data (the goodness-of-fit test failed,
the data contradict a declared plane or board, or the validation frames' PRA is beyond what the
stated uncertainty predicts), unless ``--accept-inconsistent``.
"""

from __future__ import annotations

import logging
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from planecal.dataset import load
from planecal.errors import DatasetError
from planecal.estimation.moving import calibrate_moving_sequence
from planecal.estimation.options import CalibrationOptions
from planecal.estimation.procedure import primary_sequence
from planecal.geometry import matrix_to_rotvec
from planecal.io.calibration_document import plus_xml_path, write_calibration
from planecal.io.slicer import slicer_path
from planecal.measurements import dataset_measurements
from planecal.segmentation.driver import segment_dataset
from planecal.trust.axial import tracker_axial_line
from planecal.trust.declared import declared_geometry
from planecal.trust.report import basis_lines, competing_line, consistency_lines, sensitivity_lines, validation_lines
from planecal.trust.verdict import EXIT_INCONSISTENT

log = logging.getLogger("planecal")


def format_calibration(out, name: str) -> str:
    """Human-readable calibration with 1-sigma uncertainties (the noise-only ones on the value
    lines, the misfit-aware jackknife ones below them when computed)."""
    cal, std = out.calibration, out.std
    rv = np.degrees(matrix_to_rotvec(cal.rotation))
    lines = [
        f"calibration of {name} (marker_from_image, X_marker = R (ax u, ay v, 0) + t)",
        "  rotation vector (deg): " + ", ".join(f"{v:9.4f} ± {np.degrees(s):.4f}" for v, s in zip(rv, std[:3])),
        "  translation (mm):      " + ", ".join(f"{v:9.4f} ± {s:.4f}" for v, s in zip(cal.translation, std[3:6])),
        f"  scale (mm/px):         ax {cal.scale[0]:.6f} ± {std[6]:.6f}, ay {cal.scale[1]:.6f} ± {std[7]:.6f}",
        "  (± above: noise-only, from the point scatter; it leaves out what moves whole lines)",
        f"  rms {out.rms_px:.3f} px over the inliers; inlier frames {len(out.inlier_frames)}/{len(out.frames_used)}; "
        f"{out.n_measurements} candidate measurements; {out.iterations} RANSAC samples",
    ]
    lines += medium_lines(out)
    lines += format_diagnostics(out)
    return "\n".join(lines)


def medium_lines(out) -> list[str]:
    """Which speed of sound the calibration above is for, and the matrix written for PLUS and
    3D Slicer (the calibration for the imaging medium) with its medium."""
    im = out.imaging
    head = "  matrix (marker_from_image; columns ax*r1, ay*r2 in mm/px, r3 unitless, t in mm; PLUS ImageToProbe)"
    if im is None:
        return [head + ", for images taken in the medium the calibration frames were taken in:",
                *("    " + " ".join(f"{x:12.6f}" for x in row) for row in out.calibration.matrix)]
    model = ("the scanner's geometry modelled: echoes moved along their scan lines from the calibration medium"
             if im.kind == "scan_geometry" else "the paper's 8-DOF model of the echoes as recorded")
    lines = [f"  the values above are the calibration for images taken at {im.estimate_speed:g} m/s ({model})"]
    m = im.for_medium(out.calibration, im.imaging_speed)
    what = "the scanner's own speed" if im.imaging_speed == im.scanner_speed else "the declared imaging medium"
    fit = (f"; the nearest 8-DOF map, {m.fit_rms_mm:.3f} mm RMS (max {m.fit_max_mm:.3f} mm) from the exact one over the fan"
           if m.fit_rms_mm > 0 else "")
    depth = f" at {im.depth_mm:g} mm depth" if im.depth_mm else ""
    lines.append(head + f" WRITTEN for PLUS and 3D Slicer: for images taken at {im.imaging_speed:g} m/s "
                 f"(the imaging medium: {what}){depth}{fit}:")
    lines += ["    " + " ".join(f"{x:12.6f}" for x in row) for row in m.calibration.matrix]
    lines.append(f"  (calibration medium {im.calibration_speed:g} m/s: its own 8-DOF matrix is in the document's "
                 "media.calibration_medium, for images taken in that medium only)")
    return lines


def imaging_speed(out, args):
    """The outcome exported for ``--imaging-speed`` when given (else as the dataset says)."""
    v = getattr(args, "imaging_speed", None)
    return out if v is None or out.imaging is None else out.with_imaging_speed(v)


def format_diagnostics(out) -> list[str]:
    """The diagnostics and the misfit-aware uncertainty of an outcome, as text lines."""
    d, u = out.diagnostics or {}, out.uncertainty
    lines = []
    if u is not None and "std" in u and all(k in u["std"] for k in ("rx", "tx", "ax")):
        js = u["std"]
        lines.append("  misfit-aware 1-sigma (jackknife): rotation about the marker x, y, z "
                     + ", ".join(f"{np.degrees(js[k]):.4f}" for k in ("rx", "ry", "rz")) + " deg; translation "
                     + ", ".join(f"{js[k]:.4f}" for k in ("tx", "ty", "tz")) + f" mm; ax {js['ax']:.6f}, ay {js['ay']:.6f} mm/px")
    if u is not None and "point_error_mm" in u:
        pe = u["point_error_mm"]
        lines.append(f"  misfit-aware uncertainty ({u['method']}): mapped points p50 {pe['p50']:.3f} mm, "
                     f"p95 {pe['p95']:.3f} mm over the image"
                     + ("" if u.get("trustworthy", True) else " (NOT trustworthy: too few frames)"))
        if out.sensitivity:
            lines.append("    (errors in the declared numbers, shared by every frame, are not in it: see the sensitivity)")
    obs = d.get("observability")
    if obs and obs.get("directions"):
        worst = obs["directions"][0]
        lines.append(f"  observability: worst direction {worst.get('text', '')}: noise-only std {worst['std_mm']:.3g} mm"
                     + (f", condition {obs['condition']:.3g} (ratio of the largest to the smallest std)" if obs.get("condition") else ""))
        md = obs.get("misfit_directions")
        if md:
            lines.append(f"    misfit-aware: worst direction std {md[0]['std_mm']:.3g} mm ({md[0].get('text', '')}); "
                         f"tolerance {obs['tolerance_mm']:g} mm")
    c = d.get("section_4_3")
    if c and c.get("line_angle_spread_deg") is not None:
        cp = "n/a" if c.get("common_point_angle_deg") is None else f"{c['common_point_angle_deg']:.2f} deg"
        lines.append(f"  section 4.3: line directions spread {c['line_angle_spread_deg']:.2f} deg, normals out of a "
                     f"common plane {c['normal_out_of_plane_deg']:.2f} deg, planes from a common point {cp} (0 = degenerate)")
    g = d.get("goodness_of_fit")
    if g and g.get("consistent") is not None:
        lines.append(f"  goodness of fit: residuals {g['ratio']:.2f} x the reported noise (critical {g['critical_ratio']:.2f} x; "
                     f"rms {g['rms_px']:.2f} px, expected {g['expected_rms_px']:.2f} px) -> "
                     + ("consistent" if g["consistent"] else "INCONSISTENT"))
    lines += sensitivity_lines(out.sensitivity, bullet="  ")
    lines += consistency_lines(d.get("consistency"), bullet="  ")
    lines += validation_lines(d.get("validation"), bullet="  ")
    lines += basis_lines(d.get("accuracy_basis"), bullet="  ")
    lines += competing_line(d.get("competing_models"), bullet="  ")
    if "confident" in d:
        lines.append("  confident: " + ("yes" if d["confident"] else "NO (see the warnings)"))
    if d.get("consistent") is False:
        lines.append("  consistent with its data: NO (" + "; ".join(d.get("inconsistencies") or []) + ")")
    return lines


def main_calibrate(args) -> int:
    from planecal.pipeline.jobs import Progress, setup_logging
    from planecal.tracking import track_dataset

    setup_logging(None)
    ds = load(args.dataset)
    prog = Progress(what=f"tracking {ds.name}")
    tracking = track_dataset(ds, progress=prog, workers=min(4, os.cpu_count() or 1))
    prog.finish()
    for seq, fid, why in tracking.dropped:
        log.warning("dropped %s frame %s: %s", seq, fid, why)
    segments = segment_dataset(ds)["sequences"]
    kinds = {k: ds.sequence_kind(k) for k in ds.sequences}
    if (kinds.get(args.sequence) if args.sequence else
            ("unknown_plane" if set(kinds.values()) == {"unknown_plane"} else None)) == "unknown_plane":
        return _calibrate_unknown_plane(args, ds, tracking, segments)
    meas = dataset_measurements(ds, tracking, segments)
    name = args.sequence or primary_sequence(meas)
    if name not in meas:
        raise DatasetError(f"{ds.file}: --sequence {name!r}: no such calibration sequence (have: {', '.join(meas)})")
    options = CalibrationOptions().replace(ransac=ransac_overrides(args))  # the schema's defaults, as the pipeline's
    decl = declared_geometry(ds, tracking, name)
    out, timing = calibrate_moving_sequence(meas[name], ds, tracking, name, options=options, declared=decl)
    out = imaging_speed(out, args)
    out = _validated(out, ds, tracking, decl, options)
    print(format_calibration(out, f"{ds.name}/{name}"))
    if timing is not None:
        print("  " + timing_line(timing))
    for w in out.warnings:
        print(f"  WARNING: {w}")
    target = _target(args, ds)
    write_calibration(target, out, dataset=ds.name, sequence=name, kind=meas[name].kind, dropped=meas[name].dropped,
                      extra=None if timing is None else {"line_timing": timing})
    print(written(target), file=sys.stderr)
    return inconsistent_status(out, args)


def _validated(out, ds, tracking, decl, options):
    """``out`` with the validation frames' check in its verdict (:func:`planecal.trust.validated.validate`)."""
    if ds.validation is None or decl is None:
        return out
    from planecal.trust.validated import validate
    from planecal.wires.driver import detect_wires_dataset

    return validate(out, ds, tracking, detect_wires_dataset(ds), decl,
                    tracking_noise_mm=options.diagnostics.tracking_noise_mm)


def timing_line(rec: dict) -> str:
    """One line for a person: the tracker lag and the scan-line timing applied, or the check."""
    lag = rec.get("tracker_lag_s")
    head = "line timing: " + (f"tracker lag {lag * 1000:+.2f} ms ({rec['tracker_lag_source']}); " if lag is not None
                              else "no lag document; ")
    if rec["correction"] == "applied":
        m = rec.get("sweep_motion_mm") or {}
        sweep = f"{rec['sweep_s'] * 1000:.1f} ms" if rec.get("sweep_s") else "measured"
        return (head + f"scan lines' firing times modelled (sweep {sweep}, first line {rec.get('first_line')}, "
                f"{len(rec['passes']) - 1} correction passes): {rec['frames_over_tolerance']} of {rec['frames']} frames "
                f"moved more than {rec['tolerance_mm']:g} mm during their sweep (max {m.get('max', 0):.2f} mm)")
    if rec.get("correction_note"):
        head += rec["correction_note"] + "; "
    u = rec.get("unmodelled_motion")
    if not u:
        return head + "scan lines' firing times not modelled (no frame time stamps to check the motion)"
    line = (head + f"scan lines' firing times not modelled; with a worst-case sweep of {u['worst_case_sweep_s'] * 1000:.0f} ms "
            f"{u['frames_over_tolerance']} of {u['frames']} frames would move more than {u['tolerance_mm']:g} mm "
            f"(max {u['max_mm'] or 0:.2f} mm)")
    return line + ("" if u.get("judgement") in (None, "warning") else f"; {u['judgement']}")


def inconsistent_status(out, args) -> int:
    """0, or :data:`EXIT_INCONSISTENT` (with a message) for a calibration inconsistent with its data."""
    d = out.diagnostics or {}
    if d.get("consistent") is not False:
        return 0
    if getattr(args, "accept_inconsistent", False):
        print("planecal calibrate: the calibration is inconsistent with its data; accepted (--accept-inconsistent)",
              file=sys.stderr)
        return 0
    print(f"planecal calibrate: the calibration is INCONSISTENT with its data ({'; '.join(d.get('inconsistencies') or [])}): "
          f"written for inspection only, exit status {EXIT_INCONSISTENT}; correct dataset.yaml or the acquisition "
          "(see the warnings), or give --accept-inconsistent to accept it", file=sys.stderr)
    return EXIT_INCONSISTENT


def written(target) -> str:
    """The line naming the three files a calibration writes."""
    return f"written {target}, {plus_xml_path(target)} (PLUS) and {slicer_path(target)} (3D Slicer)"


def _calibrate_unknown_plane(args, ds, tracking, segments) -> int:
    """The folder of a plane phantom with ``pose: unknown``: plane estimated with the calibration."""
    from planecal.unknown_plane.dataset_run import calibrate_dataset_unknown_plane, write_unknown_plane_outputs
    from planecal.unknown_plane.options import PlaneUnknownOptions

    log.info("calibrating (plane unknown) ...")
    name, up = calibrate_dataset_unknown_plane(ds, tracking, segments, sequence=args.sequence,
                                               options=PlaneUnknownOptions().replace(ransac=ransac_overrides(args)))
    up = replace(up, outcome=imaging_speed(up.outcome, args))
    out = up.outcome
    print(format_calibration(out, f"{ds.name}/{name} (plane unknown)"))
    pl = up.plane_dict()
    print(f"  plane in the reference frame: n = {np.round(pl['normal'], 6).tolist()} (unit normal), d = {pl['d_mm']:.3f} mm; "
          f"residual RMS {out.rms_px:.3f} px, {up.rms_mm:.3f} mm")
    if up.line_timing is not None:
        print("  " + timing_line(up.line_timing))
    axial = tracker_axial_line(out.calibration, out.uncertainty, out.covariance, ds,
                               None if out.imaging is None else out.imaging.estimate_speed)
    if axial:
        print("  " + axial)
    for w in out.warnings:
        print(f"  WARNING: {w}")
    target = _target(args, ds)
    write_unknown_plane_outputs(target, ds, name, up)
    print(written(target), file=sys.stderr)
    return 0


def ransac_overrides(args) -> dict:
    """The RANSAC options the command line sets (``--seed``, ``--threshold-px``)."""
    out = {"seed": int(args.seed)}
    if args.threshold_px is not None:
        out["threshold_px"] = float(args.threshold_px)
    return out


def _target(args, ds) -> Path:
    target = Path(args.out) if args.out else Path(f"{ds.name}_calibration.json")
    if not args.out and target.name != str(target):  # only --out chooses a folder
        raise DatasetError(f"{ds.file}: name: {ds.name!r} would write outside the current folder; give --out")
    return target
