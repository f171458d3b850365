"""``planecal calibrate data/<name>``: one calibration from all frames of a dataset.

Runs tracking, segmentation and the calibration procedure (RANSAC over all candidates, then
LM) in-process, prints the calibration with its uncertainty, and writes
``<name>_calibration.json`` in the current folder (or ``--out``; its keys are described in
docs/calibration_document.md) and the same transform in PLUS XML beside it.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import numpy as np

from planecal.dataset import load
from planecal.errors import DatasetError
from planecal.geometry import matrix_to_rotvec
from planecal.io.calibration_document import plus_xml_path, write_calibration
from planecal.measurements import build_measurements
from planecal.procedure import calibrate_sequence, primary_sequence
from planecal.segmentation.driver import segment_dataset

log = logging.getLogger("planecal")


def format_calibration(out, name: str) -> str:
    """Human-readable calibration with 1-sigma uncertainties."""
    cal, std = out.calibration, out.std
    rv = np.degrees(matrix_to_rotvec(cal.rotation))
    lines = [
        f"calibration of {name} (marker_from_image, X_marker = R (ax u, ay v, 0) + t)",
        "  rotation vector (deg): " + ", ".join(f"{v:9.4f} ± {np.degrees(s):.4f}" for v, s in zip(rv, std[:3])),
        "  translation (mm):      " + ", ".join(f"{v:9.4f} ± {s:.4f}" for v, s in zip(cal.translation, std[3:6])),
        f"  scale (mm/px):         ax {cal.scale[0]:.6f} ± {std[6]:.6f}, ay {cal.scale[1]:.6f} ± {std[7]:.6f}",
        f"  rms {out.rms_px:.3f} px over the inliers; inlier frames {len(out.inlier_frames)}/{len(out.frames_used)}; "
        f"{out.n_measurements} candidate measurements; {out.iterations} RANSAC samples",
        "  matrix (marker_from_image):",
    ]
    lines += ["    " + " ".join(f"{x:12.6f}" for x in row) for row in cal.matrix]
    return "\n".join(lines)


def main_calibrate(args) -> int:
    from planecal.jobs import setup_logging
    from planecal.tracking import track_dataset

    setup_logging(None)
    logging.getLogger("planecal").handlers[-1].setLevel(logging.INFO)
    ds = load(args.dataset)
    log.info("tracking %s ...", ds.name)
    tracking = track_dataset(ds, progress=log.info)
    for seq, fid, why in tracking.dropped:
        log.warning("dropped %s frame %s: %s", seq, fid, why)
    log.info("segmenting ...")
    segments = segment_dataset(ds)["sequences"]
    meas = build_measurements(tracking, segments, {k: ds.sequence_kind(k) for k in ds.sequences})
    name = args.sequence or primary_sequence(meas)
    if name not in meas:
        raise DatasetError(f"{ds.file}: --sequence {name!r}: no such calibration sequence (have: {', '.join(meas)})")
    options = {"seed": args.seed, "nominal_spacing_mm": ds.ultrasound.nominal_spacing_mm}
    if args.threshold_px is not None:
        options["threshold_px"] = args.threshold_px
    out = calibrate_sequence(meas[name], **options)
    print(format_calibration(out, f"{ds.name}/{name}"))
    for w in out.warnings:
        print(f"  WARNING: {w}")
    target = Path(args.out) if args.out else Path(f"{ds.name}_calibration.json")
    if not args.out and target.name != str(target):  # only --out chooses a folder
        raise DatasetError(f"{ds.file}: name: {ds.name!r} would write outside the current folder; give --out")
    write_calibration(target, out, dataset=ds.name, sequence=name, kind=meas[name].kind, dropped=meas[name].dropped)
    print(f"written {target} and {plus_xml_path(target)}", file=sys.stderr)
    return 0
