"""``planecal live`` and ``planecal serve``: the command lines of :mod:`planecal.live`.

``planecal live --host H --port P [--image NAME] [--transform NAME] (--plane unknown | --dataset
data/<name>) --out DIR [--tracker-lag-s S] [--timeout S] [--target-mm MM] [--viewer ...]``
    Calibrate from an OpenIGTLink stream while the user scans, with guidance (docs/live.md).
``planecal serve RECORDING --port P [--speed X]``
    Replay a PLUS sequence file or a dataset folder as an OpenIGTLink server.
"""

from __future__ import annotations

import sys
from pathlib import Path


def add_parsers(sub) -> None:
    """Register ``live`` and ``serve`` on the ``planecal`` subparsers."""
    from planecal.cli.values import number, port, quantity
    from planecal.live.defaults import DEFAULT_TARGET_MM, MIN_MOTION_MM

    p = sub.add_parser("live", help="calibrate live from an OpenIGTLink stream (PlusServer, 3D Slicer), with guidance",
                       description="Calibrate while scanning: receives IMAGE and TRANSFORM messages, keeps the frames "
                                   "that add information, recalibrates in the background, says which motion would "
                                   "help most, and stops when the calibration is confident and determined to the "
                                   "target (or at the end of the stream, or on Ctrl-C). See docs/live.md.")
    p.add_argument("--host", default="127.0.0.1", help="the OpenIGTLink server (default 127.0.0.1)")
    p.add_argument("--port", type=port(), default=18944, help="its port (default 18944, PlusServer's)")
    p.add_argument("--image", default="Image", help="device name of the IMAGE messages (default Image)")
    p.add_argument("--transform", default="ProbeToReference",
                   help="device name of the probe's TRANSFORM messages (default ProbeToReference)")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--plane", choices=["unknown"], help="a flat plane whose pose is unknown (a water-tank floor); this or --dataset (required)")
    what.add_argument("--dataset", help="a dataset folder whose single-plane phantom has a known pose in the "
                                        "tracker's reference frame (tracking: tracker); this or --plane (required)")
    p.add_argument("--sequence", default=None, help="--dataset: whose phantom (default: the first single-plane one)")
    p.add_argument("--out", required=True, help="output folder: the calibration, the recording as a dataset, the log (required)")
    p.add_argument("--force", action="store_true", help="replace the outputs of an earlier session in --out (default: refuse)")
    p.add_argument("--tracker-lag-s", type=quantity("lag"), default=0.0,
                   help="the tracker's lag behind the video, s, PLUS convention (default 0)")
    p.add_argument("--timeout", type=number(lo=0, lo_open=True, unit="s"), default=10.0, help="stop when no message arrives for this long, s (default 10)")
    p.add_argument("--target-mm", type=number(lo=0, lo_open=True, unit="mm"), default=DEFAULT_TARGET_MM,
                   help=f"stop when every direction is determined to this, mm of mapped points (default "
                        f"{DEFAULT_TARGET_MM:g}: half the 1 mm tolerance, i.e. within it at 2 sigma)")
    p.add_argument("--nominal-spacing", type=quantity("spacing"), nargs=2, metavar=("AX", "AY"), default=None,
                   help="--plane unknown: the scanner's nominal mm/px, for the scale plausibility check only (default: no check)")
    p.add_argument("--min-motion-mm", type=number(lo=0, unit="mm"), default=MIN_MOTION_MM,
                   help=f"drop a frame whose image moved less than this from a kept one (default {MIN_MOTION_MM:g})")
    p.add_argument("--every-frame", action="store_true",
                   help="process every image even when falling behind the stream (replays) (default: skip to the newest)")
    p.add_argument("--max-frames", type=number(lo=1, integer=True), default=None, help="stop after this many images (default: no limit)")
    view = p.add_mutually_exclusive_group()
    view.add_argument("--viewer", action="store_true", help="show the session in a spawned Rerun viewer (default: one terminal line)")
    view.add_argument("--serve-web", action="store_true", help="serve a Rerun web viewer (headless machines) (default: off)")
    view.add_argument("--rrd", default=None, help="record the session's viewer data to this .rrd file (default: none)")
    p.add_argument("--web-port", type=port(), default=None, help="--serve-web: the web viewer's port (default: Rerun's)")

    s = sub.add_parser("serve", help="replay a PLUS recording or a dataset folder as an OpenIGTLink server",
                       description="Stream a recording the way PlusServer does (IMAGE 'Image', TRANSFORM "
                                   "'ProbeToReference' with PLUS's TransformStatus) at the recorded rate times --speed, "
                                   "to one client. For tests, demos and users without a scanner at hand.")
    s.add_argument("recording", help="a PLUS sequence file (.mha, .igs.mha, .nrrd) or a dataset folder")
    s.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    s.add_argument("--port", type=port(allow_zero=True), default=18944, help="port (default 18944; 0 picks a free one and prints it)")
    s.add_argument("--speed", type=number(lo=0), default=1.0, help="recorded rate times this (default 1; 0: as fast as read)")
    s.add_argument("--transform", default=None, help="the recording's probe transform and the TRANSFORM device name "
                                                     "(default ProbeToReference)")
    s.add_argument("--image", default="Image", help="the IMAGE device name (default Image)")
    s.add_argument("--rate-hz", type=number(lo=0, lo_open=True, unit="Hz"), default=10.0, help="frames without time stamps: sent at this rate, Hz (default 10)")
    s.add_argument("--accept-timeout", type=number(lo=0, lo_open=True, unit="s"), default=None, help="give up when no client connects within this, s (default: wait)")


def main_live(args) -> int:
    from planecal.errors import DatasetError
    from planecal.live.client import run_live
    from planecal.live.display import RerunDisplay, TerminalDisplay
    from planecal.live.modes import KnownPlaneMode, UnknownPlaneMode
    from planecal.live.selection import FrameSelector
    from planecal.live.session import LiveSession

    out = Path(args.out)
    if (out / "dataset.yaml").exists() and not args.force:
        raise DatasetError(f"{out}: holds the outputs of an earlier session; give --force to replace them")
    if args.target_mm <= 0:
        raise DatasetError(f"--target-mm {args.target_mm:g}: expected a positive number of mm")
    if args.dataset:
        mode = KnownPlaneMode(args.dataset, args.sequence)
    else:
        mode = UnknownPlaneMode(nominal_spacing_mm=args.nominal_spacing)
    displays = [TerminalDisplay()]
    if args.viewer or args.serve_web or args.rrd:
        target = "spawn" if args.viewer else ("serve-web" if args.serve_web else args.rrd)
        displays.append(RerunDisplay(target, web_port=args.web_port))
        if args.serve_web:
            print(f"planecal live: Rerun web viewer served (data at {displays[-1].url})", file=sys.stderr)
    session = LiveSession(mode, target_mm=args.target_mm, selector=FrameSelector(args.min_motion_mm))
    res = run_live(session, host=args.host, port=args.port, image_name=args.image, transform_name=args.transform,
                   tracker_lag_s=args.tracker_lag_s, timeout_s=args.timeout, out_dir=out, displays=displays,
                   every_frame=args.every_frame, max_frames=args.max_frames)
    for d in displays:
        d.close()
    return report(res, out)


def report(res, out: Path) -> int:
    """Print how the session ended and what was written; the exit code (0: a calibration written)."""
    from planecal.cli.calibrate import format_calibration

    s = res.session
    print(f"planecal live: stopped: {res.stop_reason}; {s.received} frames received, {len(s.records)} kept, "
          f"{len(s.dropped)} dropped", file=sys.stderr)
    if res.malformed:
        print(f"planecal live: {len(res.malformed)} malformed messages dropped (first: {res.malformed[0]})",
              file=sys.stderr)
    f = res.final
    if f is not None and f.outcome is not None:
        print(format_calibration(f.outcome, f"{out.name} (live, {f.n_frames} frames)"))
        for w in f.outcome.warnings:
            print(f"  WARNING: {w}")
    for k, p in res.files.items():
        print(f"written {k}: {p}", file=sys.stderr)
    if res.error:
        print(f"planecal live: error: {res.error}" + (" (what was collected is in " + str(out) + ")"
                                                     if "recording" in res.files else ""), file=sys.stderr)
    if f is None or f.outcome is None:
        why = f.error if f is not None else "no frames"
        print(f"planecal live: no calibration: {why}", file=sys.stderr)
        return 2
    return 2 if res.error else 0


def main_serve(args) -> int:
    from planecal.io.plus_transforms import DEFAULT_TRANSFORM
    from planecal.live.serve import Server, load_replay

    replay = load_replay(args.recording, args.transform, rate_hz=args.rate_hz)
    server = Server(replay, host=args.host, port=args.port, speed=args.speed, image_name=args.image,
                    transform_name=args.transform or DEFAULT_TRANSFORM)
    print(f"planecal serve: {replay.n_frames} frames of {replay.source} on {server.host}:{server.port} "
          f"(speed x{args.speed:g}); waiting for a client", file=sys.stderr, flush=True)
    try:
        n = server.serve(args.accept_timeout)
    except KeyboardInterrupt:
        print("planecal serve: interrupted", file=sys.stderr)
        return 130
    print(f"planecal serve: sent {n} frames", file=sys.stderr)
    return 0
