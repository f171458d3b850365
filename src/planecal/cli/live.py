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
    import argparse

    from planecal.cli.values import number, port, quantity
    from planecal.live.defaults import DEFAULT_TARGET_MM, MAX_KEPT, MIN_MOTION_MM, WATER_20C_M_S
    from planecal.live.endings import exit_help

    p = sub.add_parser("live", help="calibrate live from an OpenIGTLink stream (PlusServer, 3D Slicer), with guidance",
                       description="Calibrate while scanning: receives IMAGE and TRANSFORM messages, keeps the frames "
                                   "that add information, recalibrates in the background, says which motion would "
                                   "help most, and stops when the calibration is confident and determined to the "
                                   "target (or when the stream ends, or on Ctrl-C). A change of the images' size, "
                                   "spacing or device name starts a new segment, calibrated on its own and saved in "
                                   "DIR/segment-N. Whatever the ending, what was collected is written. "
                                   "See docs/live.md.",
                       epilog=exit_help(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--host", default="127.0.0.1", help="the OpenIGTLink server (default 127.0.0.1)")
    p.add_argument("--port", type=port(), default=18944, help="its port (default 18944, PlusServer's)")
    p.add_argument("--image", default=None, help="device name of the IMAGE messages (default: the stream's first "
                                                 "image device, PlusServer's 'Image'; a new name that takes over "
                                                 "starts a new segment)")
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
                   help=f"stop when the calibration is confident and its least determined direction, as the written "
                        f"calibration states it (jackknife std of the mapped points), is at most this, mm (default "
                        f"{DEFAULT_TARGET_MM:g}: 3/4 of the verdict's 1 mm tolerance)")
    p.add_argument("--nominal-spacing", type=quantity("spacing"), nargs=2, metavar=("AX", "AY"), default=None,
                   help="--plane unknown: the scanner's nominal mm/px, for the scale plausibility check only (default: no check)")
    p.add_argument("--min-motion-mm", type=number(lo=0, unit="mm"), default=MIN_MOTION_MM,
                   help=f"drop a frame whose image moved less than this from a kept one (default {MIN_MOTION_MM:g})")
    p.add_argument("--calibration-speed", type=quantity("speed_of_sound"), default=None, metavar="M_S",
                   help=f"speed of sound in the medium you scan in, m/s, written into the saved dataset (default: "
                        f"water at 20 C, {WATER_20C_M_S:g}; --dataset: the dataset's calibration_medium)")
    p.add_argument("--imaging-speed", type=quantity("imaging_speed"), default=None, metavar="M_S",
                   help="speed of sound (m/s) of the medium the calibration is used in (the patient): the PLUS and "
                        "3D Slicer matrices written are the calibration for it (default: --dataset's "
                        "speed_of_sound_m_s.imaging_medium, else the scanner's own speed, 1540: soft tissue)")
    p.add_argument("--max-kept", type=number(lo=1, integer=True), default=MAX_KEPT,
                   help=f"keep at most this many frames per segment, then stop (memory and recalibration time "
                        f"bound) (default {MAX_KEPT})")
    p.add_argument("--every-frame", action="store_true",
                   help="process every image even when falling behind the stream (replays) (default: skip to the newest)")
    p.add_argument("--max-frames", type=number(lo=1, integer=True), default=None, help="stop after this many images (default: no limit)")
    view = p.add_mutually_exclusive_group()
    view.add_argument("--viewer", action="store_true", help="show the session in a spawned Rerun viewer (default: the two status lines on the terminal)")
    view.add_argument("--serve-web", action="store_true", help="serve a Rerun web viewer (headless machines) (default: off)")
    view.add_argument("--rrd", default=None, help="record the session's viewer data to this .rrd file (default: none)")
    p.add_argument("--web-port", type=port(), default=None, help="--serve-web: the web viewer's port (default: Rerun's)")

    s = sub.add_parser("serve", help="replay a PLUS recording or a dataset folder as an OpenIGTLink server",
                       description="Stream a recording the way PlusServer does (IMAGE 'Image', TRANSFORM "
                                   "'ProbeToReference' with PLUS's TransformStatus) at the recorded rate times --speed, "
                                   "to one client, then announces the end of the replay (a STRING message 'planecal': "
                                   "END_OF_REPLAY) and closes. For tests, demos and users without a scanner at hand.")
    s.add_argument("recording", help="a PLUS sequence file (.mha, .igs.mha, .nrrd) or a dataset folder")
    s.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    s.add_argument("--port", type=port(allow_zero=True), default=18944,
                   help="port (default 18944; 0 picks a free one); the port is printed alone on stdout")
    s.add_argument("--speed", type=number(lo=0), default=1.0, help="recorded rate times this (default 1; 0: as fast as read)")
    s.add_argument("--transform", default=None, help="the recording's probe transform and the TRANSFORM device name "
                                                     "(default ProbeToReference)")
    s.add_argument("--image", default="Image", help="the IMAGE device name (default Image)")
    s.add_argument("--rate-hz", type=number(lo=0, lo_open=True, unit="Hz"), default=10.0, help="frames without time stamps: sent at this rate, Hz (default 10)")
    s.add_argument("--accept-timeout", type=number(lo=0, lo_open=True, unit="s"), default=None, help="give up when no client connects within this, s (default: wait)")


def main_live(args) -> int:
    from planecal.errors import DatasetError
    from planecal.live.client import run_live
    from planecal.live.defaults import SCANNER_M_S, WATER_20C_M_S
    from planecal.live.display import RerunDisplay, TerminalDisplay
    from planecal.live.igtl import IgtlReceiver
    from planecal.live.modes import KnownPlaneMode, UnknownPlaneMode
    from planecal.live.selection import FrameSelector
    from planecal.live.session import LiveSession

    out = Path(args.out)
    if ((out / "dataset.yaml").exists() or (out / "live.json").exists()) and not args.force:
        raise DatasetError(f"{out}: holds the outputs of an earlier session; give --force to replace them")
    if args.target_mm <= 0:
        raise DatasetError(f"--target-mm {args.target_mm:g}: expected a positive number of mm")
    if args.dataset:
        mode = KnownPlaneMode(args.dataset, args.sequence,
                              speeds={"calibration_medium": args.calibration_speed, "imaging_medium": args.imaging_speed})
        speed = args.calibration_speed
        medium = speed if speed is not None else mode.dataset.speed_of_sound.calibration_medium
    else:
        speed = medium = args.calibration_speed if args.calibration_speed is not None else WATER_20C_M_S
        mode = UnknownPlaneMode(nominal_spacing_mm=args.nominal_spacing,
                                speeds={"scanner": SCANNER_M_S, "calibration_medium": medium,
                                        "imaging_medium": args.imaging_speed or SCANNER_M_S})
        if args.calibration_speed is None:
            print(f"planecal live: note: the medium is taken as water at 20 C ({WATER_20C_M_S:g} m/s), written into "
                  "the saved dataset; give --calibration-speed M_S for another medium", file=sys.stderr)
    # connected before the session loads the line detection's compiled kernels (seconds; tens of
    # seconds while a fresh install compiles them): a server that is not there is said at once.
    # Nothing is read until they are loaded (run_live), so no backlog builds up meanwhile.
    receiver = IgtlReceiver(args.host, args.port, start=False)
    print(f"planecal live: connected to {receiver.where}; loading the compiled line detection (up to a minute "
          "the first time after an install, while it compiles)", file=sys.stderr)
    try:
        displays = [TerminalDisplay()]
        if args.viewer or args.serve_web or args.rrd:
            target = "spawn" if args.viewer else ("serve-web" if args.serve_web else args.rrd)
            displays.append(RerunDisplay(target, web_port=args.web_port))
            if args.serve_web:
                print(f"planecal live: Rerun web viewer served (data at {displays[-1].url})", file=sys.stderr)
        session = LiveSession(mode, target_mm=args.target_mm, selector=FrameSelector(args.min_motion_mm),
                              max_kept=args.max_kept)
    except BaseException:
        receiver.close()
        raise
    res = run_live(session, host=args.host, port=args.port, image_name=args.image, transform_name=args.transform,
                   tracker_lag_s=args.tracker_lag_s, timeout_s=args.timeout, out_dir=out, displays=displays,
                   every_frame=args.every_frame, max_frames=args.max_frames, calibration_speed_m_s=speed,
                   receiver=receiver)
    for d in displays:
        d.close()
    from contextlib import nullcontext

    from planecal.live.client import second_interrupt_exits

    # after a first Ctrl-C a second one exits at once, also while the summary is printed
    with second_interrupt_exits() if res.ending.key == "interrupted" else nullcontext():
        return report(res, out, medium)


def report(res, out: Path, medium=None) -> int:
    """Print how the session ended, each segment's calibration and what was written; returns
    the exit status of the ending (:mod:`planecal.live.endings`)."""
    e = res.ending
    kept = sum(len(s.session.records) for s in res.segments)
    skipped = sum(s.session.dropped_by_reason.get("skipped", 0) for s in res.segments)
    print(f"planecal live: stopped: {e.text}; {res.frames} images received, {kept} frames kept"
          + (f", {skipped} skipped to keep up" if skipped else ""), file=sys.stderr)
    if res.malformed:
        print(f"planecal live: {len(res.malformed)} malformed messages dropped (first: {res.malformed[0]})",
              file=sys.stderr)
    if res.ignored:
        n = sum(res.ignored.values())
        print(f"planecal live: {n} messages ignored (not the named image or transform): "
              + ", ".join(f"{k} {v}" for k, v in sorted(res.ignored.items(), key=lambda kv: -kv[1])[:6]),
              file=sys.stderr)
    several = len(res.segments) > 1
    for seg in res.segments:
        f, s = seg.final, seg.session
        tag = f"segment {seg.index} ({seg.why}): " if several else ""
        if f is not None and f.outcome is not None:
            # imported only to print a calibration: it loads the estimation's compiled kernels (from
            # the cache the recalibration worker wrote; compiled here, tens of seconds, if none ran)
            from planecal.cli.calibrate import format_calibration

            print(format_calibration(f.outcome, f"{out.name} (live{', segment ' + str(seg.index) if several else ''}, "
                                                f"{f.n_frames} frames)"))
            for w in f.outcome.warnings:
                print(f"  WARNING: {w}")
            st = f.stated() or {}
            if st.get("error_mm") is not None:
                print(f"planecal live: {tag}Error {st['error_mm']:.2f} mm (p95 {st['p95_mm']:.2f}), "
                      f"{'confident' if f.confident else 'not confident'}", file=sys.stderr)
        elif e.key not in ("refused", "no_frames") or s.records:
            why = f.error if f is not None else "no frames"
            print(f"planecal live: {tag}no calibration: {why}", file=sys.stderr)
    for k, p in res.files.items():
        print(f"written {k}: {p}", file=sys.stderr)
    if medium is not None and "recording" in "".join(res.files):
        print(f"planecal live: the saved dataset states the medium's speed of sound as {medium:g} m/s", file=sys.stderr)
    if e.error:
        print(f"planecal live: error: {e.error}" + (" (what was collected is in " + str(out) + ")"
                                                   if any(k.startswith("recording") for k in res.files) else ""),
              file=sys.stderr)
    print(f"planecal live: exit status {e.exit_status} ({e.key}; see planecal live --help)", file=sys.stderr)
    return e.exit_status


def main_serve(args) -> int:
    from planecal.io.plus_transforms import DEFAULT_TRANSFORM
    from planecal.live.serve import Server, load_replay

    replay = load_replay(args.recording, args.transform, rate_hz=args.rate_hz)
    server = Server(replay, host=args.host, port=args.port, speed=args.speed, image_name=args.image,
                    transform_name=args.transform or DEFAULT_TRANSFORM)
    print(server.port, flush=True)  # stdout: the port alone (scripts: --port 0)
    print(f"planecal serve: {replay.n_frames} frames of {replay.source} on {server.host}:{server.port} "
          f"(speed x{args.speed:g}); waiting for a client", file=sys.stderr, flush=True)
    try:
        n = server.serve(args.accept_timeout)
    except KeyboardInterrupt:
        print("planecal serve: interrupted", file=sys.stderr)
        return 130
    print(f"planecal serve: sent {n} frames" + ("" if server.announced else " (the client left before the end)"),
          file=sys.stderr)
    return 0
