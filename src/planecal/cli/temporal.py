"""``planecal temporal VIDEO.mha TRACKER.mha [--transform ProbeToReference] --out lag.json``.

Estimates the constant clock offset between a tracker and an ultrasound video from a recording
of a plane (a water tank's floor) while the probe moves up and down (see
:mod:`planecal.temporal.lag`). Writes ``lag.json`` (``tracker_lag_s`` in PLUS's convention:
positive when the tracker data lags the video; the correlation and residual at the optimum,
the searched range, the sample counts, the lags of the two halves and of the four quarters
of the recording and the standard errors they give, ``std / sqrt(parts)``) and
``lag.png`` beside it: the two signals aligned, and the correlation against the lag.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

log = logging.getLogger("planecal")


def add_parser(sub) -> None:
    """Add the ``temporal`` subcommand to the ``planecal`` parser's subparsers."""
    t = sub.add_parser("temporal", help="estimate the tracker's time lag behind the video (plane moved up and down)")
    t.add_argument("video", help="PLUS file with the images (e.g. VideoBuffer.igs.mha)")
    t.add_argument("tracker", help="PLUS file with the poses (e.g. TrackerBuffer.igs.mha; may be the same file)")
    t.add_argument("--transform", default=None,
                   help="the probe's pose (default ProbeToReference, composed from ProbeToTracker and "
                        "ReferenceToTracker when the file has only those)")
    t.add_argument("--out", required=True, help="output JSON, e.g. lag.json (the plot is written beside it as .png)")
    t.add_argument("--max-lag", type=float, default=None, help="searched lag range ± seconds (default 0.5)")
    t.add_argument("--step", type=float, default=None, help="coarse lag grid step, s (default 0.002)")
    t.add_argument("--mask", default=None,
                   help="fan mask PNG (nonzero inside the imaged region); default: estimated from the frames")
    t.add_argument("--direction", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="project the probe's position on this direction of the reference frame (e.g. the "
                        "plane's normal, once known) instead of its principal direction of motion")


def main_temporal(args) -> int:
    from planecal.pipeline.jobs import Progress, setup_logging

    setup_logging(None)
    logging.getLogger("planecal").handlers[-1].setLevel(logging.INFO)
    state = {}

    def progress(done, total):
        state.setdefault("bar", Progress(total, "line detection", every=max(1, total // 4)))()

    from planecal.temporal.driver import run_temporal, summary, summary_details

    doc, _ = run_temporal(args.video, args.tracker, args.out, transform=args.transform, max_lag_s=args.max_lag,
                          step_s=args.step, direction=args.direction, mask=args.mask, progress=progress)
    print(summary(doc))
    for line in summary_details(doc):
        print(f"  {line}")
    for w in doc["warnings"]:
        print(f"  WARNING: {w}")
    print(f"written {args.out} and {Path(args.out).with_suffix('.png')}", file=sys.stderr)
    return 0
