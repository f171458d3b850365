"""Solver and estimator benchmark, PoseLib style: ``python -m planecal.bench``.

For each solver, on random noise-free instances (:func:`planecal.bench.problems.random_instance`):
solutions per instance, % of instances with at least one solution ("valid"), % in which
the ground truth is among the solutions (relative matrix error < 1e-6), the median and
99th percentile of log10 of the best solution's relative error, and the time per solve (per
hypothesis for the batch solver). Then the median wall time of a complete robust
calibration (``ransac`` + ``refine``) on 60 candidates from 40 frames, 40 % of them wrong.
All timings are single-threaded (BLAS threads pinned to 1).
"""

from __future__ import annotations

import argparse
import os
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from planecal.bench.problems import random_instance, realistic_instance  # noqa: E402


def _rel_error(sol_matrix: np.ndarray, truth_matrix: np.ndarray) -> float:
    return float(np.abs(sol_matrix - truth_matrix).max() / np.abs(truth_matrix).max())


def _summarise(name, n_sols, best_err, seconds, unit):
    n_sols = np.asarray(n_sols)
    best_err = np.asarray(best_err)
    found = best_err < 1e-6
    logs = np.log10(np.maximum(best_err[np.isfinite(best_err)], 1e-17))
    return {
        "solver": name,
        "instances": len(n_sols),
        "sols/inst": float(n_sols.mean()),
        "valid %": 100.0 * float(np.mean(n_sols > 0)),
        "GT found %": 100.0 * float(found.mean()),
        "median log10 err": float(np.median(logs)) if len(logs) else float("nan"),
        "p99 log10 err": float(np.percentile(logs, 99)) if len(logs) else float("nan"),
        "time": seconds,
        "unit": unit,
    }


def bench_minimal(n: int, seed: int):
    from planecal.solvers import solve_minimal

    rng = np.random.default_rng(seed)
    insts = [random_instance(rng) for _ in range(n)]
    n_sols, best = [], []
    t0 = time.perf_counter()
    results = [solve_minimal(i.planes, i.segments) for i in insts]
    dt = time.perf_counter() - t0
    for inst, sols in zip(insts, results):
        n_sols.append(len(sols))
        best.append(min((_rel_error(s.matrix, inst.truth.matrix) for s in sols), default=np.inf))
    return _summarise("solve_minimal", n_sols, best, dt / n, "per solve")


def bench_batch(n: int, seed: int):
    from planecal.solvers import solve_minimal_batch

    rng = np.random.default_rng(seed)
    insts = [random_instance(rng) for _ in range(n)]
    P = np.array([i.planes for i in insts])
    S = np.array([i.segments for i in insts])
    solve_minimal_batch(P[:100], S[:100])  # warm-up
    t0 = time.perf_counter()
    sols = solve_minimal_batch(P, S)
    dt = time.perf_counter() - t0
    M = np.zeros(sols.rotation.shape[:2] + (4, 4))
    M[..., :3, :2] = sols.h
    M[..., :3, 2] = sols.rotation[..., :, 2]
    M[..., :3, 3] = sols.translation
    M[..., 3, 3] = 1
    T = np.array([i.truth.matrix for i in insts])
    err = np.abs(M - T[:, None]).max(axis=(-1, -2)) / np.abs(T).max(axis=(-1, -2))[:, None]
    err = np.where(sols.valid, err, np.inf)
    n_hyp = int(sols.valid.sum())
    row = _summarise("solve_minimal_batch", sols.valid.sum(1), err.min(1), dt / max(n_hyp, 1), "per hypothesis")
    row["hyp/s"] = n_hyp / dt
    return row


def bench_known_scale(n: int, seed: int):
    from planecal.solvers import solve_known_scale

    rng = np.random.default_rng(seed)
    insts = [random_instance(rng, n=3) for _ in range(n)]
    t0 = time.perf_counter()
    results = [solve_known_scale(i.planes, i.segments, i.truth.scale) for i in insts]
    dt = time.perf_counter() - t0
    n_sols = [len(s) for s in results]
    best = [min((_rel_error(s.matrix, i.truth.matrix) for s in sols), default=np.inf) for i, sols in zip(insts, results)]
    return _summarise("solve_known_scale", n_sols, best, dt / n, "per solve")


def bench_known_scale_batch(n: int, seed: int):
    """The vectorised Algorithm 1 (for RANSAC) on the same instances as bench_known_scale;
    one call per distinct scale (random instances each have their own)."""
    from planecal.solvers.known_scale import solve_known_scale_batch

    rng = np.random.default_rng(seed)
    insts = [random_instance(rng, n=3) for _ in range(n)]
    results = [solve_known_scale_batch(i.planes[None], i.segments[None], i.truth.scale).calibrations(0) for i in insts]
    # timed on one batch (RANSAC's case: one known scale for all samples)
    ri = [realistic_instance(rng, n_frames=3) for _ in range(min(n, 2000))]
    t1 = time.perf_counter()
    solve_known_scale_batch(np.array([i.planes for i in ri]), np.array([i.segments for i in ri]), ri[0].truth.scale)
    dt_batch = (time.perf_counter() - t1) / len(ri)
    n_sols = [len(s) for s in results]
    best = [min((_rel_error(s.matrix, i.truth.matrix) for s in sols), default=np.inf) for i, sols in zip(insts, results)]
    return _summarise("solve_known_scale_batch", n_sols, best, dt_batch, "per sample in a batch")


def bench_robust(runs: int, seed: int):
    """Median time of ransac + refine on 60 candidates (24 wrong) from 40 frames."""
    from planecal.geometry import rotation_angle_deg
    from planecal.refine import refine
    from planecal.robust import ransac

    rng = np.random.default_rng(seed)
    times, rot, trans, right = [], [], [], []
    for r in range(runs):
        inst = realistic_instance(rng, n_frames=40, noise_px=0.5, wrong_candidates=24, missing_true=4)
        pts_all = [s[0] + np.linspace(0, 1, 20)[:, None] * (s[1] - s[0]) for s in inst.segments]
        t0 = time.perf_counter()
        res = ransac(inst.planes, inst.segments, threshold_px=3.0, seed=r, frames=inst.frames)
        keep = np.flatnonzero(res.inliers)
        ref = refine(res.calibration, inst.planes[keep], [pts_all[k] for k in keep])
        times.append(time.perf_counter() - t0)
        rot.append(rotation_angle_deg(ref.calibration.rotation, inst.truth.rotation))
        trans.append(np.linalg.norm(ref.calibration.translation - inst.truth.translation))
        right.append(np.array_equal(res.inliers, inst.inlier))
    return {
        "runs": runs,
        "candidates": len(inst.planes),
        "wrong": int((~inst.inlier).sum()),
        "median ms": 1e3 * float(np.median(times)),
        "p90 ms": 1e3 * float(np.percentile(times, 90)),
        "right inliers %": 100.0 * float(np.mean(right)),
        "median rot err deg": float(np.median(rot)),
        "median trans err mm": float(np.median(trans)),
    }


def format_table(rows) -> str:
    head = "| solver | instances | sols/inst | valid % | GT found % | median log10 err | p99 log10 err | time |"
    out = [head, "|" + "---|" * 8]
    for r in rows:
        t = r["time"]
        tstr = f"{t * 1e6:.2f} us {r['unit']}"
        if "hyp/s" in r:
            tstr += f" ({r['hyp/s'] / 1e3:.0f} k hyp/s)"
        out.append(
            f"| {r['solver']} | {r['instances']} | {r['sols/inst']:.3f} | {r['valid %']:.2f} | {r['GT found %']:.2f} "
            f"| {r['median log10 err']:.1f} | {r['p99 log10 err']:.1f} | {tstr} |"
        )
    return "\n".join(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m planecal.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--instances", type=int, default=100_000, help="instances for the Algorithm 2 solvers")
    p.add_argument("--known-scale-instances", type=int, default=10_000, help="instances for Algorithm 1")
    p.add_argument("--robust-runs", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    rows = [
        bench_minimal(a.instances, a.seed),
        bench_batch(a.instances, a.seed),
        bench_known_scale(a.known_scale_instances, a.seed),
        bench_known_scale_batch(a.known_scale_instances, a.seed),
    ]
    print(format_table(rows))
    rb = bench_robust(a.robust_runs, a.seed)
    print()
    print(
        f"robust calibration (ransac + refine), {rb['candidates']} candidates ({rb['wrong']} wrong) from 40 frames, "
        f"{rb['runs']} runs: median {rb['median ms']:.1f} ms, p90 {rb['p90 ms']:.1f} ms; "
        f"right inlier set in {rb['right inliers %']:.0f} % of runs; median error {rb['median rot err deg']:.3f} deg, "
        f"{rb['median trans err mm']:.3f} mm"
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
