"""The water-tank path before and after a change: processes of the two codes alternated.

Usage::

    git archive d00d972 src | tar -x -C /tmp/before        # the code before, beside this one
    python tools/water_tank_ab.py --before /tmp/before/src [--rounds 2] [--seed 11]

On the held-out simulated freehand sweep of ``python -m planecal.bench --sections unknown_plane``
(built into ``--sweep-cache`` by the current code when absent), each round runs one process of
the current code and one of the code before (``PYTHONPATH``), each pinned to one core: the
detector's CPU ms per frame on the sweep's 230 frames and on the vendored PLUS recordings, and
the CPU seconds of the calibration as ``planecal calibrate RECORDING.mha [--lag lag.json]`` runs
it, with and without the firing-time document, from the segmented frames. Then the calibrations'
differences (RMS over a 9 x 7 grid of the image of the mapped points' distance, mm) and the
unmodelled-motion check's bias bounds of the two codes. Only functions both codes have are
called. On a shared machine alternate several rounds and read the spread (the first lines give a
machine reference).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

RECORDINGS = ("data/plus-water-tank/WaterTankBottomTranslationVideoBuffer.igs.mha",
              "data/plus-single-wall/SingleWallCalibrationTest.mha")


def child(sweep: Path, out: Path) -> None:
    import planecal.tracking.interpolate  # noqa: F401  (imported before the timed calls, in both codes)
    from planecal.io.plus import read_sequence
    from planecal.io.plus_transforms import resolve_transform
    from planecal.measurements.moving_frames import frame_twists, read_lag_document
    from planecal.segmentation import detect_segments
    from planecal.unknown_plane import calibrate_unknown_plane
    from planecal.unknown_plane.moving import calibrate_moving_pose_frames
    from planecal.unknown_plane.plus_recording import frames_from_plus

    res = {"segmentation_ms": {}}
    for path in (sweep / "recording.igs.mha", *map(Path, RECORDINGS)):
        seq = read_sequence(path)
        detect_segments(seq.images[0])
        t = []
        for img in seq.images:
            t0 = time.process_time()
            detect_segments(img)
            t.append(1e3 * (time.process_time() - t0))
        res["segmentation_ms"][path.name] = [float(np.median(t)), float(np.mean(t))]
    for case, rec, lag in (("with", "recording.igs.mha", read_lag_document(sweep / "lag.json")),
                           ("without", "recording_lagged.igs.mha", None)):
        seq = read_sequence(sweep / rec)
        shift = lag.tracker_lag_s if lag else 0.0
        frames, dropped, _ = frames_from_plus(seq, tracker_lag_s=shift)
        poses, valid, _, _ = resolve_transform(seq, "ProbeToReference")
        kw = dict(dropped=dropped, image_size=(seq.images.shape[2], seq.images.shape[1]), name=rec)
        times = {f.id: float(seq.timestamps[f.id]) + shift for f in frames}
        t0 = time.process_time()
        up = calibrate_moving_pose_frames(
            frames, lambda fr, kw=kw: calibrate_unknown_plane(fr, jackknife=False, **kw),
            final=lambda fr, kw=kw: calibrate_unknown_plane(fr, **kw),
            twists=frame_twists(seq.timestamps[valid], poses[valid], times), frame_times=list(times.values()),
            images=seq.images, lag=lag, lag_applied_s=shift if lag else None, lag_source="lag document" if lag else "none")
        cpu = time.process_time() - t0
        um = (up.line_timing or {}).get("unmodelled_motion") or {}
        res[case] = {"cpu_s": cpu, "matrix": np.asarray(up.calibration.matrix).tolist(),
                     "bias_bound_mm": um.get("bias_bound_mm"), "judgement": um.get("judgement"),
                     "warnings": list(up.outcome.warnings), "inliers": [list(x) for x in up.outcome.inliers]}
    out.write_text(json.dumps(res))


def grid_rms(a, b, size=(640, 480)) -> float:
    g = np.stack(np.meshgrid(np.linspace(0, size[0] - 1, 9), np.linspace(0, size[1] - 1, 7)), -1).reshape(-1, 2)
    G = np.c_[g, np.zeros(len(g)), np.ones(len(g))]
    d = (G @ (np.asarray(a) - np.asarray(b)).T)[:, :3]
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", help="the src folder of the code before (PYTHONPATH of its processes)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--sweep-cache", default="benchmarks")
    ap.add_argument("--child", nargs=2, metavar=("SWEEP", "OUT"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        child(Path(a.child[0]), Path(a.child[1]))
        return 0
    if not a.before:
        ap.error("--before SRC is required")
    from planecal.bench.run import machine_reference
    from planecal.bench.unknown_plane import held_out_sweep

    sweep = held_out_sweep(a.sweep_cache, a.seed)
    folder = sweep.raw.parent
    print(machine_reference())
    runs = {"after": [], "before": []}
    for r in range(a.rounds):
        for name, path in (("after", ""), ("before", str(Path(a.before).resolve()))):
            out = folder / f"ab_{name}_{r}.json"
            env = dict(os.environ, PYTHONPATH=path, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
            cmd = ["taskset", "-c", "0", sys.executable, __file__, "--child", str(folder), str(out)]
            subprocess.run(cmd if _has_taskset() else cmd[3:], env=env, check=True)
            res = json.loads(out.read_text())
            runs[name].append(res)
            seg = "; ".join(f"{k} {v[0]:.1f} ms (mean {v[1]:.1f})" for k, v in res["segmentation_ms"].items())
            print(f"round {r + 1}, {name}: calibration with the document {res['with']['cpu_s']:.2f} s, without "
                  f"{res['without']['cpu_s']:.2f} s; segmentation per frame (median): {seg}")
    print(machine_reference())
    b, c = runs["before"][-1], runs["after"][-1]
    for case in ("with", "without"):
        print(f"{case} the document: calibrations {grid_rms(b[case]['matrix'], c[case]['matrix']):.2e} mm apart; "
              f"the same inliers: {b[case]['inliers'] == c[case]['inliers']}; bias bound before "
              f"{b[case]['bias_bound_mm']}, after {c[case]['bias_bound_mm']}")
    return 0


def _has_taskset() -> bool:
    from shutil import which

    return which("taskset") is not None


if __name__ == "__main__":
    sys.exit(main())
