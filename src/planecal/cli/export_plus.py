"""``planecal export-plus CALIBRATION.json --config DEVICESET.xml --out NEW.xml [--lag lag.json]``.

Writes the user's PLUS device-set file anew with planecal's ``Image``-to-``Probe`` transform
added or replaced (``Error`` in mm, ``Date`` in fCal's format) and, with ``--lag``, the video
device's ``LocalTimeOffsetSec`` set from the temporal calibration; everything else as it was
(:mod:`planecal.io.plus_config`, docs/plus_and_slicer.md).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from planecal.errors import DatasetError


def add_parser(sub) -> None:
    """Add the ``export-plus`` subcommand to the ``planecal`` parser's subparsers."""
    from planecal.cli.values import number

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
                        "sections, else Probe)")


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
    from planecal.io.plus_config import export_to_device_set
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
    error = args.error_mm if args.error_mm is not None else transform_error_mm(doc.get("uncertainty"))
    raw, rep = export_to_device_set(args.config, M, error_mm=error, date=plus_date(), tracker_lag_s=lag,
                                    video_device=args.video_device, image_frame=args.image_frame,
                                    probe_frame=args.probe_frame)
    with atomic_path(args.out) as tmp:
        tmp.write_bytes(raw)
    how = ("given with --error-mm" if args.error_mm is not None else
           "p50 of the mapped points' misfit-aware 1-sigma uncertainty" if error is not None else "")
    print(f"{rep.transform}: {rep.action}; Error "
          + (f"{error:.3f} mm ({how})" if error is not None else "not written (the document has no uncertainty)")
          + f"; Date {rep.date}")
    if rep.offset:
        o = rep.offset
        print(f"Device {o['device']!r}: LocalTimeOffsetSec {o['old']:+.6f} s -> {o['new']:+.6f} s "
              f"(old + tracker_lag_s {o['tracker_lag_s'] * 1000:+.2f} ms; PLUS: global time = device time + "
              "LocalTimeOffsetSec, so a tracker lagging the video by the lag is met by delaying the video as much)")
    print(f"written {args.out} (everything else as in {args.config})", file=sys.stderr)
    return 0
