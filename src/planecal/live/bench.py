"""Latency of ``planecal live``: per frame (the foreground) and per recalibration (the background).

``python -m planecal.live.bench [--frames N]`` measures, in this process:

- per frame, CPU and wall time of :meth:`planecal.live.session.LiveSession.add_image` (selection,
  line detection, the measurement, the match against the estimate) on the PLUS single-wall sweep's
  488 x 356 frames and on 640 x 480 simulated B-mode frames (:mod:`planecal.simulate.tracked`);
  the sustained frame rate one core keeps up with is 1 / (median CPU time per frame);
- per recalibration, CPU and wall time at 20, 50 and 100 frames (plane unknown, the sweep) and
  20 / 30 frames (plane known, the simulated session), with the guidance on the result.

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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m planecal.live.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=30, help="simulated 640 x 480 frames (default 30)")
    a = p.parse_args(argv)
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
