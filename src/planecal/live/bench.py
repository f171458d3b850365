"""Latency of ``planecal live``: per frame (the foreground) and per recalibration (the background).

``python -m planecal.live.bench [--frames N]`` measures, in this process:

- per frame, CPU and wall time of :meth:`planecal.live.session.LiveSession.add_image` (selection,
  line detection, the measurement, the match against the estimate) on the PLUS single-wall sweep's
  488 x 356 frames and on 640 x 480 simulated B-mode frames (:mod:`planecal.simulate.tracked`);
  the sustained frame rate one core keeps up with is 1 / (median CPU time per frame);
- per recalibration, CPU and wall time at 20, 50 and 100 frames (plane unknown, the sweep) and
  20 / 30 frames (plane known, the simulated session), with the guidance on the result.

``stream_bench`` (``python -m planecal.bench --sections live``, and ``--stream`` here) measures the
whole path at a stream's rate: a PlusServer-like stream (``planecal serve`` in its own process: per
frame an IMAGE and a TRANSFORM with the same time stamp, at 30 or 80 Hz, simulated 640 x 480
B-mode frames of a careless operator over a floor) received by :func:`planecal.live.client.run_live`
with its background recalibration and a terminal status redrawn for every frame: the share of the
images processed (the others skipped by :mod:`planecal.live.schedule`) and the latency from an
image's receipt to its status on the terminal.

Wall times depend on the machine's load (they are printed beside the CPU times, whose ratio to
them says how loaded it was); the background recalibration runs in its own process, so on two
cores it does not slow the foreground while its wall time stays below the time between
recalibrations that the user waits for.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

import planecal.estimation  # noqa: F401  (import order: see planecal.live.session)
from planecal.live.modes import KnownPlaneMode, UnknownPlaneMode
from planecal.live.session import LiveSession

SWEEP = Path(__file__).resolve().parents[3] / "data" / "plus-single-wall" / "SingleWallCalibrationTest.mha"


def _per_frame(session, images, poses, ts) -> dict:
    for img, T, t in zip(images, poses, ts):
        session.add_image(img, T, t)
    cpu, wall = np.asarray(session.frame_cpu_s), np.asarray(session.frame_wall_s)
    return {"frames": len(cpu), "cpu_median_ms": 1e3 * float(np.median(cpu)), "cpu_p95_ms": 1e3 * float(np.percentile(cpu, 95)),
            "wall_median_ms": 1e3 * float(np.median(wall)), "wall_p95_ms": 1e3 * float(np.percentile(wall, 95)),
            "sustained_fps_one_core": 1.0 / float(np.median(cpu))}


def _recal(mode, session, n_list) -> list[dict]:
    from planecal.trust.guidance import GuidanceModel, advise

    out = []
    for n in n_list:
        if n > len(session.records):
            continue
        fn, args, kw = mode.job([r.frame for r in session.records[:n]])
        r = fn(*args, **kw)
        g = None
        if r.calibration is not None:
            c0 = time.process_time()
            recs = [session.records[k] for k in r.inliers if k < n]
            pts = [mode.lines(x.frame)[1][r.inliers[x.index]] for x in recs]
            advise(GuidanceModel(r.calibration, r.plane, mode.plane_unknown, mode.image_size, mode.mask),
                   [x.pose for x in recs], pts, target_mm=0.5)
            g = time.process_time() - c0
        out.append({"frames": n, "cpu_s": r.cpu_s, "wall_s": r.wall_s, "guidance_cpu_s": g,
                    "accepted": r.outcome is not None})
    return out


class _TtyBuffer:
    """A terminal that keeps nothing (the status is redrawn per frame, as on a terminal)."""

    def write(self, s):
        return len(s)

    def flush(self):
        pass

    def isatty(self):
        return True

    def fileno(self):
        raise OSError("no terminal")


def stream_bench(rate_hz: float, seconds: float = 6.0, image_size=(640, 480), seed: int = 0) -> dict:
    """The whole path at ``rate_hz`` for ``seconds`` of stream (see the module docstring)."""
    import os
    import subprocess
    import sys

    from planecal.io.plus import write_sequence
    from planecal.live.client import run_live
    from planecal.live.display import TerminalDisplay
    from planecal.simulate.operator import FloorScene, careless_operator

    n = int(round(rate_hz * seconds))
    rng = np.random.default_rng(seed)
    scene = FloorScene.random(rng, image_size)
    op = careless_operator(scene, rng)
    states = [next(op) for _ in range(n)]
    imgs = np.stack([scene.image(s, rng) for s in states])
    poses = np.stack([scene.pose(s) for s in states])
    with tempfile.TemporaryDirectory() as tmp:
        rec = write_sequence(Path(tmp) / "stream.igs.mha", imgs, {"ProbeToReference": poses},
                             timestamps=np.arange(n) / float(rate_hz))
        env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
        proc = subprocess.Popen([sys.executable, "-m", "planecal", "serve", str(rec), "--port", "0", "--speed", "1",
                                 "--accept-timeout", "120"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                text=True, env=env)
        try:
            port = int(proc.stdout.readline())
            session = LiveSession(UnknownPlaneMode(), background=True)
            c0 = time.process_time()
            res = run_live(session, port=port, displays=[TerminalDisplay(_TtyBuffer())], timeout_s=20)
            cpu = time.process_time() - c0
            proc.wait(timeout=60)
        finally:
            proc.kill()
    s = res.session
    lat = np.asarray(s.latency_s, float)
    return {"rate_hz": rate_hz, "sent": n, "received": res.frames, "processed": int(lat.size),
            "skipped": int(s.dropped_by_reason.get("skipped", 0)), "share": lat.size / max(res.frames, 1),
            "latency_median_ms": 1e3 * float(np.median(lat)), "latency_p95_ms": 1e3 * float(np.percentile(lat, 95)),
            "latency_max_ms": 1e3 * float(lat.max()), "frame_cpu_median_ms": 1e3 * float(np.median(s.frame_cpu_s)),
            "foreground_cpu_s": cpu, "recalibrations": len(s.history), "ending": res.ending.key}


def format_stream(r: dict) -> str:
    return (f"stream {r['rate_hz']:g} Hz, 640x480, {r['sent']} frames (PlusServer-like, planecal serve in its own "
            f"process): {r['processed']} of {r['received']} processed ({100 * r['share']:.0f} %), {r['skipped']} "
            f"skipped; latency receive to status median {r['latency_median_ms']:.0f} ms, p95 "
            f"{r['latency_p95_ms']:.0f} ms, max {r['latency_max_ms']:.0f} ms; CPU per processed frame median "
            f"{r['frame_cpu_median_ms']:.0f} ms; {r['recalibrations']} recalibrations in the background; ended "
            f"{r['ending']}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m planecal.live.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=30, help="simulated 640 x 480 frames (default 30)")
    p.add_argument("--stream", type=float, nargs="*", default=None, metavar="HZ",
                   help="only the whole path at these stream rates (e.g. 30 80)")
    a = p.parse_args(argv)
    if a.stream is not None:
        for hz in a.stream or (30.0, 80.0):
            print(format_stream(stream_bench(hz)), flush=True)
        return 0
    from planecal.io.plus import read_sequence

    seq = read_sequence(SWEEP)
    T = seq.transforms["ProbeToReference"]
    s1 = LiveSession(UnknownPlaneMode(), background=False, recalibrate_every=10**9)
    sweep = _per_frame(s1, seq.images, T, seq.timestamps)
    print(f"per frame, PLUS sweep 488x356 ({sweep['frames']} frames): CPU median {sweep['cpu_median_ms']:.1f} ms "
          f"(p95 {sweep['cpu_p95_ms']:.1f}), wall median {sweep['wall_median_ms']:.1f} ms (p95 {sweep['wall_p95_ms']:.1f}); "
          f"sustained {sweep['sustained_fps_one_core']:.1f} frames/s on one core")
    for r in _recal(s1.mode, s1, (20, 50, 100)):
        print(f"recalibration, plane unknown, {r['frames']} frames: CPU {r['cpu_s']:.2f} s, wall {r['wall_s']:.2f} s, "
              f"guidance CPU {r['guidance_cpu_s'] or 0:.3f} s{'' if r['accepted'] else ' (refused: provisional)'}")
    from planecal.simulate.tracked import write_tracked_session

    with tempfile.TemporaryDirectory() as tmp:
        root = write_tracked_session(Path(tmp) / "sim", seed=0, n_frames=a.frames)
        rec = read_sequence(root / "recording.igs.mha")
        mode = KnownPlaneMode(root)
        s2 = LiveSession(mode, background=False, recalibrate_every=10**9)
        sim = _per_frame(s2, rec.images, rec.transforms["ProbeToReference"], rec.timestamps)
        print(f"per frame, simulated 640x480 ({sim['frames']} frames): CPU median {sim['cpu_median_ms']:.1f} ms "
              f"(p95 {sim['cpu_p95_ms']:.1f}), wall median {sim['wall_median_ms']:.1f} ms (p95 {sim['wall_p95_ms']:.1f}); "
              f"sustained {sim['sustained_fps_one_core']:.1f} frames/s on one core")
        for r in _recal(mode, s2, (20, a.frames)):
            print(f"recalibration, plane known, {r['frames']} frames: CPU {r['cpu_s']:.2f} s, wall {r['wall_s']:.2f} s, "
                  f"guidance CPU {r['guidance_cpu_s'] or 0:.3f} s{'' if r['accepted'] else ' (refused: provisional)'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
