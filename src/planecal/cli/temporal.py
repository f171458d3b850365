"""``planecal temporal VIDEO.mha TRACKER.mha [--transform ProbeToReference] --out lag.json``.

Estimates the constant clock offset between a tracker and an ultrasound video from a recording
of a plane (a water tank's floor) while the probe moves up and down (see
:mod:`planecal.temporal.lag`). Writes ``lag.json`` (``tracker_lag_s`` in PLUS's convention:
positive when the tracker data lags the video; the correlation and residual at the optimum,
the searched range, the sample counts, the lags of the two halves and of the four quarters
of the recording and the standard errors they give, ``std / sqrt(parts)``) and
``lag.png`` beside it: the two signals aligned, and the correlation against the lag. The
output says which PLUS ``LocalTimeOffsetSec`` compensates the lag
(:func:`planecal.io.plus_config.video_local_time_offset_sec`).
"""

from __future__ import annotations

import sys
from pathlib import Path


def add_parser(sub) -> None:
    """Add the ``temporal`` subcommand to the ``planecal`` parser's subparsers."""
    from planecal.cli.values import number
    from planecal.dataset.ranges import QUANTITIES
    from planecal.temporal.lag import DEFAULT_MAX_LAG_S, DEFAULT_STEP_S

    t = sub.add_parser("temporal", help="estimate the tracker's time lag behind the video (plane moved up and down)",
                       description="Estimate the constant time lag of a tracker behind an ultrasound video from a "
                                   "PLUS recording of a plane while the probe moves up and down; writes lag.json "
                                   "and the plot lag.png beside it.")
    t.add_argument("video", help="PLUS file with the images (e.g. VideoBuffer.igs.mha)")
    t.add_argument("tracker", help="PLUS file with the poses (e.g. TrackerBuffer.igs.mha; may be the same file)")
    t.add_argument("--transform", default=None,
                   help="the probe's pose (default: ProbeToReference, composed from ProbeToTracker and "
                        "ReferenceToTracker when the file has only those)")
    t.add_argument("--out", required=True, help="output JSON, e.g. lag.json; the plot is written beside it as .png (required)")
    t.add_argument("--max-lag", type=number(lo=0, lo_open=True, hi=QUANTITIES["lag"].hi, unit="s"), default=None,
                   help=f"searched lag range, plus or minus this many seconds (default: {DEFAULT_MAX_LAG_S:g})")
    t.add_argument("--step", type=number(lo=0, lo_open=True, unit="s"), default=None, help=f"coarse lag grid step, s (default: {DEFAULT_STEP_S:g})")
    t.add_argument("--mask", default=None,
                   help="fan mask PNG, nonzero inside the imaged region (default: estimated from the frames)")
    t.add_argument("--direction", type=number(), nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="project the probe's position on this direction of the reference frame (e.g. the "
                        "plane's normal, once known) (default: its principal direction of motion)")


def main_temporal(args) -> int:
    from planecal.pipeline.jobs import Progress, setup_logging
    from planecal.temporal.driver import run_temporal, summary, summary_details

    setup_logging(None)
    prog = Progress(what=f"detecting the plane in {Path(args.video).name}")
    doc, _ = run_temporal(args.video, args.tracker, args.out, transform=args.transform, max_lag_s=args.max_lag,
                          step_s=args.step, direction=args.direction, mask=args.mask, progress=prog)
    prog.finish()
    print(summary(doc))
    for line in summary_details(doc):
        print(f"  {line}")
    print(f"  planecal export-plus CALIBRATION.json --config DEVICESET.xml --out NEW.xml --lag {args.out} writes it "
          "into your PLUS device set")
    for w in doc["warnings"]:
        print(f"  WARNING: {w}")
    print(f"written {args.out} and {Path(args.out).with_suffix('.png')}", file=sys.stderr)
    return 0
