"""``planecal export-plus CALIBRATION.json --config DEVICESET.xml --out NEW.xml [--lag lag.json]``.

Writes the user's PLUS device-set file anew with planecal's calibration added or replaced
(``Error`` in mm, ``Date`` in fCal's format) and, with ``--lag``, the video device's
``LocalTimeOffsetSec`` set from the temporal calibration; everything else as it was
(:mod:`planecal.io.plus_config`, docs/plus_and_slicer.md). The calibration written is the one
for the imaging medium (``--imaging-speed``, else the document's), in the form ``--form`` asks
for (:mod:`planecal.io.plus_forms`: one ``ImageToProbe``, or a rigid ``TransducerToProbe`` that
holds at every depth), with an XML comment naming the medium, the depth and the verdict.

Refused (exit 2, nothing written): a calibration that is not ``confident`` or is inconsistent
with its data, unless ``--accept-not-confident`` (then written, the reasons printed as a warning);
a device set without the frame the calibration maps to, unless ``--probe-frame`` names it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from planecal.errors import DatasetError


def add_parser(sub) -> None:
    """Add the ``export-plus`` subcommand to the ``planecal`` parser's subparsers."""
    from planecal.cli.values import number, quantity

    e = sub.add_parser("export-plus", help="write a calibration (and a time offset) into a PLUS device-set file",
                       description="Write planecal's ImageToProbe calibration (and, with --lag, the video device's "
                                   "LocalTimeOffsetSec) into a copy of a PLUS device-set configuration file; "
                                   "everything else in the file is kept byte for byte.")
    e.add_argument("calibration", help="calibration document written by planecal calibrate (JSON)")
    e.add_argument("--config", required=True, help="the PLUS device-set file (<PlusConfiguration>) to start from (required)")
    e.add_argument("--out", required=True, help="the new device-set file; may not be --config itself (required)")
    e.add_argument("--lag", default=None,
                   help="lag.json of planecal temporal: sets the video device's LocalTimeOffsetSec to its current "
                        "value + tracker_lag_s (default: none, offsets unchanged)")
    e.add_argument("--video-device", default=None,
                   help="Id of the device whose LocalTimeOffsetSec --lag sets (default: the one Device with a "
                        "Video data source)")
    e.add_argument("--error-mm", type=number(lo=0, unit="mm"), default=None,
                   help="the Error attribute, mm, e.g. your validation's point reconstruction accuracy (default: "
                        "uncertainty.point_error_mm.p50 of the document, or no Error when it has none)")
    e.add_argument("--image-frame", default=None,
                   help="the image frame's name (default: ImageCoordinateFrame of the file's calibration "
                        "sections, else Image)")
    e.add_argument("--probe-frame", default=None,
                   help="the probe marker's frame name (default: ProbeCoordinateFrame of the file's calibration "
                        "sections, else Probe; refused when the file has no such frame)")
    e.add_argument("--imaging-speed", type=quantity("imaging_speed"), default=None, metavar="M_S",
                   help="speed of sound (m/s) of the medium the calibration is used in (default: the document's "
                        "imaging medium, media.imaging_medium)")
    e.add_argument("--form", choices=("auto", "image-to-probe", "transducer", "device"), default="auto",
                   help="image-to-probe: one Image-to-Probe transform for this depth (fCal's; every PLUS version); "
                        "transducer: a static Image-to-Transducer for this depth and a rigid Transducer-to-Probe "
                        "that holds at every depth (every PLUS version and device); device: only the rigid "
                        "Transducer-to-Probe, for a device that computes Image-to-Transducer per frame (SonixVideo "
                        "with ImageToTransducerTransformName, PLUS 2.2+; ClariusOEM's Transd tool, PLUS 2.10+); "
                        "auto (default): device when the file has such a device, else image-to-probe")
    e.add_argument("--device-recording", default=None, metavar="RECORDING",
                   help="--form device: a PLUS recording the device made at the calibration's depth (its frames "
                        "carry the device's ImageToTransducer) (default: none)")
    e.add_argument("--accept-not-confident", action="store_true",
                   help="write a calibration that is not confident or is inconsistent with its data (default: "
                        "refused, exit 2, with the verdict's reasons)")


def _read_json(path, what: str, key: str) -> dict:
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"{p}: {what} not found")
    try:
        doc = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{p}: not a JSON {what}: {exc}") from None
    if not isinstance(doc, dict) or key not in doc:
        raise DatasetError(f"{p}: no {key!r}: not a {what}")
    return doc


def main_export_plus(args) -> int:
    import numpy as np

    from planecal.io.atomic import atomic_path
    from planecal.io.calibration_document import export_comment, exported_calibration, verdict_comment, verdict_problem
    from planecal.io.plus_config import DeviceSetFile, export_to_device_set, find_transform, frame_names
    from planecal.io.plus_forms import device_set_frames, transducer_device
    from planecal.io.plus_xml import plus_date, transform_error_mm

    doc = _read_json(args.calibration, "planecal calibration document", "matrix")
    M = np.asarray(doc["matrix"], dtype=float)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise DatasetError(f"{args.calibration}: matrix: expected 4 x 4 finite numbers")
    lag = None
    if args.lag:
        lag = _read_json(args.lag, "lag.json of planecal temporal", "tracker_lag_s")["tracker_lag_s"]
        if not isinstance(lag, (int, float)) or not np.isfinite(lag):
            raise DatasetError(f"{args.lag}: tracker_lag_s = {lag!r}: expected a finite number of seconds")
    if Path(args.out).resolve() == Path(args.config).resolve():
        raise DatasetError(f"--out {args.out}: is the --config file itself; write a new file and compare first")
    problem = verdict_problem(doc)
    if problem is not None and not args.accept_not_confident:
        what, reasons = problem
        lines = [f"{args.calibration}: the calibration is {what}: not exported (give --accept-not-confident to "
                 "write it anyway)"] + [f"  reason: {r}" for r in reasons]
        raise DatasetError("\n".join(lines))
    if problem is not None:
        print(f"planecal export-plus: WARNING: exporting a calibration that is {problem[0]} (--accept-not-confident):",
              file=sys.stderr)
        for r in problem[1]:
            print(f"  reason: {r}", file=sys.stderr)
    doc = _for_imaging_speed(doc, args.imaging_speed, args.calibration)
    cal = exported_calibration(doc) if "rotation" in ((doc.get("media") or {}).get("imaging_medium") or doc) else None
    config = DeviceSetFile(args.config)
    frames = device_set_frames(config)
    img, prb = frame_names(config, args.image_frame, args.probe_frame)
    if args.probe_frame is None and prb.lower() not in (f.lower() for f in frames):
        raise DatasetError(f"{args.config}: no frame {prb!r}, the probe marker's that the calibration maps to (its "
                           f"frames: {', '.join(frames) or 'none'}): name it with --probe-frame")
    device = transducer_device(config)
    form = args.form if args.form != "auto" else ("device" if device is not None else "image-to-probe")
    if form == "image-to-probe" and find_transform(config, "Transducer", prb) and find_transform(config, img, "Transducer"):
        raise DatasetError(f"{args.config}: it holds the calibration's transducer form ({img}ToTransducer and "
                           f"TransducerTo{prb}); an {img}To{prb} beside them would make two paths, which PLUS refuses: "
                           "use --form transducer, or remove them")
    if form == "image-to-probe" and device is not None:
        raise DatasetError(f"{args.config}: Device {device.device_id!r} ({device.device_type}) computes "
                           f"{device.from_frame}To{device.to_frame} for every frame ({device.how}); an {img}To{prb} "
                           "beside it would make two paths from the image to the probe, which PLUS refuses: "
                           "use --form device")
    error = args.error_mm if args.error_mm is not None else transform_error_mm(doc.get("uncertainty"))
    date = plus_date()
    comment = export_comment(doc) + "; " + verdict_comment(doc)
    transforms, remove = _form_transforms(form, doc, cal, img, prb, device, error, date, args)
    raw, rep = export_to_device_set(args.config, transforms=transforms, remove=remove, error_mm=error, date=date,
                                    tracker_lag_s=lag, video_device=args.video_device, image_frame=args.image_frame,
                                    probe_frame=args.probe_frame, comment=comment)
    with atomic_path(args.out) as tmp:
        tmp.write_bytes(raw)
    how = ("given with --error-mm" if args.error_mm is not None else
           "p50 of the mapped points' misfit-aware 1-sigma uncertainty" if error is not None else "")
    for name, action in rep.written:
        print(f"{name}: {action}")
    print(f"form {form}: " + _form_note(form, device) + "; Error "
          + (f"{error:.3f} mm ({how})" if error is not None else "not written (the document has no uncertainty)")
          + f"; Date {rep.date}")
    for name in rep.removed:
        print(f"{name}: removed (the calibration's other form: PLUS refuses two paths between the same frames)")
    print(comment.replace("planecal calibration of ", "the calibration of "))
    if rep.offset:
        o = rep.offset
        print(f"Device {o['device']!r}: LocalTimeOffsetSec {o['old']:+.6f} s -> {o['new']:+.6f} s "
              f"(old + tracker_lag_s {o['tracker_lag_s'] * 1000:+.2f} ms; PLUS: global time = device time + "
              "LocalTimeOffsetSec, so a tracker lagging the video by the lag is met by delaying the video as much)")
    print(f"written {args.out} (everything else as in {args.config})", file=sys.stderr)
    return 0


def _form_note(form: str, device) -> str:
    if form == "image-to-probe":
        return "the calibration for this depth and zoom only (calibrate or 'planecal transfer' for another)"
    if form == "transducer":
        return ("Image-to-Transducer for this depth, Transducer-to-Probe rigid: another depth needs only its own "
                "Image-to-Transducer ('planecal transfer' then export-plus --form transducer)")
    return f"the rigid Transducer-to-Probe; Device {device.device_id!r} gives Image-to-Transducer at every depth"


def _for_imaging_speed(doc: dict, speed, where) -> dict:
    """The document with its calibration for the imaging medium recomputed for ``speed`` m/s."""
    if speed is None:
        return doc
    from planecal.estimation.outcome import CalibrationOutcome

    if not doc.get("imaging_model"):
        raise DatasetError(f"{where}: imaging_model: the document does not record how its images were formed: it "
                           "cannot be converted to another imaging medium (calibrate again)")
    out = CalibrationOutcome.from_dict(doc).with_imaging_speed(speed)
    return {**doc, "media": out.imaging.media(out.calibration, out.covariance), "imaging_model": out.imaging.to_dict()}


def _form_transforms(form, doc, cal, img, prb, device, error, date, args):
    """``(transforms, remove)`` of the form asked for."""
    import numpy as np

    from planecal.io.plus_forms import PlusTransform, device_form, transducer_form

    if form == "image-to-probe":
        from planecal.io.calibration_document import exported_matrix

        return [PlusTransform(img, prb, exported_matrix(doc), error, date)], []
    if cal is None:
        raise DatasetError(f"{args.calibration}: rotation, scale: the document holds only a matrix: --form {form} needs "
                           "the calibration's parts (a document planecal calibrate wrote)")
    if form == "transducer":
        im = doc.get("imaging_model")
        if not im:
            raise DatasetError(f"{args.calibration}: imaging_model: the document does not record its images' scan "
                               "geometry: --form transducer needs it (calibrate again)")
        from planecal.imaging.model import ImagingModel

        model = ImagingModel.from_dict(im)
        it, tp = transducer_form(cal, model.geometry, model.image_size)
        return ([PlusTransform("Transducer", prb, tp, error, date), PlusTransform(img, "Transducer", it, None, date)],
                [(img, prb)])
    if device is None:
        raise DatasetError(f"{args.config}: --form device: no device computes Image-to-Transducer per frame (a "
                           "SonixVideo device with ImageToTransducerTransformName, or ClariusOEM with a Transd tool): "
                           "use --form transducer")
    if not args.device_recording:
        raise DatasetError(f"--form device: give --device-recording, a recording Device {device.device_id!r} made at "
                           f"the calibration's depth (its frames carry {device.from_frame}To{device.to_frame})")
    from planecal.io.plus import read_sequence

    seq = read_sequence(args.device_recording)
    name = f"{device.from_frame}To{device.to_frame}"
    if name not in seq.transforms or not seq.valid[name].any():
        raise DatasetError(f"{args.device_recording}: no valid {name}Transform in its frames (have: "
                           f"{', '.join(seq.transforms) or 'none'}): record with the device set's {device.how}")
    T = seq.transforms[name][np.flatnonzero(seq.valid[name])[0]]
    tp = device_form(cal, T, source=f"{args.device_recording} ({name})")
    return [PlusTransform(device.to_frame, prb, tp, error, date)], [(img, prb)]
