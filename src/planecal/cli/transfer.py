"""``planecal transfer CAL.json --to TARGET --out OUT.json``: the same probe's calibration at another depth.

Reads a calibration document made with the scan-geometry model, reads the target's image
geometry (a dataset folder: its fan mask or the fan its images outline, its declared spacing
and depth; a PLUS recording: the fan its images outline, ``--spacing`` / ``--depth-mm``),
carries the calibration over (:mod:`planecal.imaging.transfer`) and writes the same three files
as ``planecal calibrate``: ``OUT.json``, ``OUT_plus.xml``, ``OUT_ImageToProbe.tfm``. The verdict,
the uncertainty and the diagnostics are the source calibration's (the transfer adds no data);
``transfer`` in the document says what was assumed and what was checked.

Exit status: 0 written; 2 refused (the target's probe contradicts the calibration's, the zoom
cannot be told, bad input: nothing written).
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from planecal.errors import DatasetError

__all__ = ["add_parser", "main_transfer", "target_images"]


def add_parser(sub) -> None:
    from planecal.cli.values import quantity

    t = sub.add_parser(
        "transfer", help="carry a calibration over to another depth or zoom of the same probe",
        description="Carry a calibration (made with the scan-geometry model) over to images of the same probe at "
                    "another depth or zoom: writes OUT.json, OUT_plus.xml and OUT_ImageToProbe.tfm as "
                    "'planecal calibrate' does. The target's fan gives the image's origin; its declared spacing "
                    "(or, for a curvilinear probe, its fan) the zoom.")
    t.add_argument("calibration", help="the calibration document (a *_calibration.json or reports/<name>/calibration.json)")
    t.add_argument("--to", required=True, dest="target",
                   help="the target: a dataset folder (dataset.yaml) or a PLUS recording (.mha, .igs.mha, .nrrd) "
                        "made at that depth (required)")
    t.add_argument("--out", required=True, help="output JSON, e.g. probe_90mm_calibration.json (required)")
    t.add_argument("--imaging-speed", type=quantity("imaging_speed"), default=None, metavar="M_S",
                   help="speed of sound (m/s) of the medium the transferred calibration is used in (default: the "
                        "target dataset's speed_of_sound_m_s.imaging_medium, else the calibration's imaging medium)")
    t.add_argument("--spacing", type=quantity("spacing"), nargs=2, metavar=("AX", "AY"), default=None,
                   help="PLUS recording: the scanner's nominal mm/px at that depth (default: the file's "
                        "ElementSpacing when not 1 1; without it a curvilinear probe's fan gives the zoom)")
    t.add_argument("--depth-mm", type=quantity("depth"), default=None,
                   help="PLUS recording: the depth set on the scanner, mm (default: none)")


def target_images(path, spacing=None, depth_mm=None):
    """The :class:`~planecal.imaging.transfer.TargetImages` of a dataset folder or a PLUS recording,
    and the target dataset (None for a recording)."""
    from planecal.cli.calibrate_plus import is_plus_file, seq_spacing
    from planecal.imaging.transfer import TargetImages
    from planecal.scan_geometry import fan_from_images

    p = Path(path)
    if is_plus_file(p):
        from planecal.io.plus import read_sequence

        seq = read_sequence(p)
        declared = tuple(spacing) if spacing else (seq_spacing(seq) if seq_spacing(seq) != (1.0, 1.0) else None)
        geometry = fan_from_images(seq.images, declared if declared else (1.0, 1.0))
        return TargetImages(p.name, geometry, (int(seq.images.shape[2]), int(seq.images.shape[1])), declared,
                            depth_mm), None
    if spacing is not None or depth_mm is not None:
        raise DatasetError(f"{p}: --spacing and --depth-mm are for a PLUS recording; a dataset folder declares them "
                           "in its dataset.yaml (ultrasound.nominal_spacing_mm, ultrasound.depth_mm)")
    from planecal.dataset import load
    from planecal.measurements.prior import sequence_geometry

    ds = load(p)
    geometry = sequence_geometry(ds, next(iter(ds.sequences)))
    return TargetImages(str(ds.file), geometry, tuple(int(x) for x in ds.ultrasound.image_size),
                        tuple(float(x) for x in ds.ultrasound.nominal_spacing_mm), float(ds.ultrasound.depth_mm)), ds


def main_transfer(args) -> int:
    from planecal.imaging.model import ImagingModel
    from planecal.imaging.transfer import transfer_calibration
    from planecal.io.calibration_document import plus_xml_path, read_calibration, write_calibration
    from planecal.io.slicer import slicer_path

    src = Path(args.calibration)
    if not src.is_file():
        raise DatasetError(f"{src}: no such file")
    try:
        doc, out = read_calibration(src)
    except (ValueError, KeyError, TypeError) as exc:
        raise DatasetError(f"{src}: not a planecal calibration document ({exc})") from None
    im = out.imaging
    if im is None:
        raise DatasetError(f"{src}: imaging_model: the document does not record its images' scan geometry (written by "
                           "an older planecal, or from synthetic measurements): calibrate again to transfer it")
    if im.kind != "scan_geometry":
        raise DatasetError(f"{src}: imaging_model.kind: {im.kind!r}: only a calibration of the display grid "
                           "(imaging_model.kind: scan_geometry) carries over to another depth; calibrate with it")
    target, ds = target_images(args.target, args.spacing, args.depth_mm)
    res = transfer_calibration(out.calibration, im.geometry, target, source_image_size=im.image_size,
                               source_nominal_spacing_mm=im.nominal_spacing_mm, source_depth_mm=im.depth_mm,
                               source_name=str(src))
    imaging_speed = im.imaging_speed
    if ds is not None and ds.speed_of_sound.imaging_medium is not None:
        imaging_speed = ds.speed_of_sound.imaging_medium
    if args.imaging_speed is not None:
        imaging_speed = float(args.imaging_speed)
    spacing = np.asarray(im.geometry.spacing_mm, float) * res.zoom
    geometry = replace(target.geometry, spacing_mm=spacing if target.nominal_spacing_mm is None
                       else np.asarray(target.nominal_spacing_mm, float))
    if geometry.kind == "curvilinear":  # the probe's face radius, as calibrated (the target's mask checked it)
        geometry = replace(geometry, radius_mm=float(im.geometry.radius_mm) * float(geometry.spacing_mm[1])
                           / (float(im.geometry.spacing_mm[1]) * float(res.zoom[1])))
    new_im = ImagingModel(kind=im.kind, geometry=geometry, scanner_speed=im.scanner_speed,
                          calibration_speed=im.calibration_speed, imaging_speed=imaging_speed,
                          image_size=target.image_size, depth_mm=target.depth_mm,
                          nominal_spacing_mm=target.nominal_spacing_mm)
    cov = res.jacobian @ np.asarray(out.covariance, float) @ res.jacobian.T
    record = {
        "from": str(src), "from_depth_mm": im.depth_mm, "from_image_size": [int(x) for x in im.image_size],
        "to": target.name, "to_depth_mm": target.depth_mm, "to_image_size": [int(x) for x in target.image_size],
        "zoom": [float(x) for x in res.zoom], "zoom_from": res.zoom_source, "assumptions": res.assumptions,
        "checks": res.checks,
        "note": "the verdict, uncertainty and diagnostics are those of the calibration transferred: the transfer "
                "adds no data; its own error is that of the fans' origins and the zoom",
    }
    new = replace(out, calibration=res.calibration, covariance=cov, imaging=new_im)
    target_path = Path(args.out)
    written = write_calibration(target_path, new, dataset=doc.get("dataset", ""), sequence=doc.get("sequence", ""),
                                kind=doc.get("kind"), dropped=doc.get("dropped_frames"),
                                extra={k: v for k, v in {"transfer": record, **_kept(doc)}.items()})
    print(f"transferred {src} ({_depth(im.depth_mm)}, {im.image_size[0]}x{im.image_size[1]} px) to {target.name} "
          f"({_depth(target.depth_mm)}, {target.image_size[0]}x{target.image_size[1]} px)")
    print(f"  zoom x {res.zoom[0]:.4f} (columns), x {res.zoom[1]:.4f} (rows), from {res.zoom_source}")
    for a in res.assumptions:
        print(f"  assumed: {a}")
    for k, v in res.checks.items():
        print(f"  checked {k}: {v}")
    m = written["media"]["imaging_medium"]
    print(f"  the matrix written for PLUS and 3D Slicer is for images taken at {m['speed_m_s']:g} m/s (the imaging medium)"
          + (f" at {m['depth_mm']:g} mm depth" if m.get("depth_mm") else ""))
    print("    " + "\n    ".join(" ".join(f"{x:12.6f}" for x in row) for row in m["matrix"]))
    print(f"written {target_path}, {plus_xml_path(target_path)} (PLUS) and {slicer_path(target_path)} (3D Slicer)",
          file=sys.stderr)
    return 0


def _depth(d) -> str:
    return f"{d:g} mm depth" if d else "depth not declared"


def _kept(doc: dict) -> dict:
    """The source document's optional top-level records a transferred one keeps (the estimated
    plane, the line timing), beside the standard keys the outcome writes."""
    return {k: doc[k] for k in ("method", "plane", "line_timing", "source") if k in doc}
