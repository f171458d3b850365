"""Solver and estimator benchmark, PoseLib style: ``python -m planecal.bench``.

For each solver, on random noise-free instances (:func:`planecal.simulate.instances.random_instance`):
solutions per instance, % of instances with at least one solution ("valid"), % in which
the ground truth is among the solutions (relative matrix error < 1e-6), the median and
99th percentile of log10 of the best solution's relative error, and the time per solve (per
hypothesis for the batch solver). Then the median wall time of a complete robust
calibration (``ransac`` + ``refine``) on 60 candidates from 40 frames, 40 % of them wrong.
All timings are single-threaded (BLAS threads pinned to 1).

Then the success rates that the test suite checks on a few hundred instances, here on many
(``--check-instances``): ground truth among the solutions and every returned solution a valid
one (orthonormal rotation, positive scales, end points on their planes), for
``solve_minimal`` on random and realistic instances and ``solve_known_scale``; the batch
solver agreeing with ``solve_minimal`` instance by instance; and random inconsistent data
(random planes, random segments) never returning a non-solution.
"""

from __future__ import annotations

import argparse
import os
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from planecal.simulate.instances import random_instance, realistic_instance  # noqa: E402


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


def bench_robust(runs: int, seed: int, competing: bool = False):
    """Median time of ransac + refine on 60 candidates (24 wrong) from 40 frames; with
    ``competing``, the competing-model check (:mod:`planecal.estimation.competing`) runs between them,
    as in :func:`planecal.estimation.procedure.calibrate_sequence`."""
    from planecal.estimation.competing import check_competing
    from planecal.geometry import rotation_angle_deg
    from planecal.measurements.plane_lines import MeasurementArrays
    from planecal.refine import refine
    from planecal.robust import ransac

    rng = np.random.default_rng(seed)
    times, rot, trans, right = [], [], [], []
    for r in range(runs):
        inst = realistic_instance(rng, n_frames=40, noise_px=0.5, wrong_candidates=24, missing_true=4)
        pts_all = [s[0] + np.linspace(0, 1, 20)[:, None] * (s[1] - s[0]) for s in inst.segments]
        t0 = time.perf_counter()
        res = ransac(inst.planes, inst.segments, threshold_px=3.0, seed=r, frames=inst.frames)
        cal, inliers = res.calibration, res.inliers
        if competing:
            n = len(inst.planes)
            arr = MeasurementArrays(inst.planes, inst.segments, inst.frames, np.arange(n), np.zeros(n, int), pts_all,
                                    np.ones(n, bool))
            comp = check_competing(arr, cal, inliers, threshold_px=3.0, seed=r, min_iterations=20)
            cal, inliers = comp.calibration, comp.inliers
        keep = np.flatnonzero(inliers)
        ref = refine(cal, inst.planes[keep], [pts_all[k] for k in keep])
        times.append(time.perf_counter() - t0)
        rot.append(rotation_angle_deg(ref.calibration.rotation, inst.truth.rotation))
        trans.append(np.linalg.norm(ref.calibration.translation - inst.truth.translation))
        right.append(np.array_equal(inliers, inst.inlier))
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


def _valid_solution(cal, planes, segments) -> bool:
    """Orthonormal right-handed rotation, positive scales, mapped end points on their planes
    (within 1e-7 of the mapped points' size)."""
    R = cal.rotation
    if np.abs(R.T @ R - np.eye(3)).max() >= 1e-9 or np.linalg.det(R) <= 0 or not np.all(cal.scale > 0):
        return False
    X = cal.image_to_marker(segments)
    n = planes[:, None, :3] / np.linalg.norm(planes[:, None, :3], axis=-1, keepdims=True)
    d = planes[:, None, 3] / np.linalg.norm(planes[:, :3], axis=-1)[:, None]
    size = np.abs(X).max() + 1.0
    return float(np.abs((X * n).sum(-1) + d).max()) < 1e-7 * size


def success_rates(n: int, seed: int) -> list[dict]:
    """The test suite's success criteria on ``n`` instances per check (realistic: n / 5)."""
    from planecal.simulate.instances import random_segment
    from planecal.solvers import solve_known_scale, solve_minimal, solve_minimal_batch

    rng = np.random.default_rng(seed)
    rows = []

    def solver_check(name, insts, solve):
        found = all_valid = 0
        max_sols = 0
        for inst in insts:
            sols = solve(inst)
            max_sols = max(max_sols, len(sols))
            all_valid += all(_valid_solution(c, inst.planes, inst.segments) for c in sols)
            found += any(_rel_error(c.matrix, inst.truth.matrix) < 1e-6 for c in sols)
        rows.append({"check": name, "instances": len(insts), "GT found %": 100.0 * found / len(insts),
                     "all valid %": 100.0 * all_valid / len(insts), "max sols": max_sols})

    solver_check("solve_minimal, random", [random_instance(rng) for _ in range(n)],
                 lambda i: solve_minimal(i.planes, i.segments))
    solver_check("solve_minimal, realistic", [realistic_instance(rng, n_frames=4) for _ in range(max(n // 5, 1))],
                 lambda i: solve_minimal(i.planes, i.segments))
    solver_check("solve_known_scale, random", [random_instance(rng, n=3) for _ in range(n)],
                 lambda i: solve_known_scale(i.planes, i.segments, i.truth.scale))
    insts = [random_instance(rng, noise_px=rng.choice([0.0, 0.5])) for _ in range(n)]
    batch = solve_minimal_batch(np.array([i.planes for i in insts]), np.array([i.segments for i in insts]))
    agree = 0
    for k, inst in enumerate(insts):
        ref, got = solve_minimal(inst.planes, inst.segments), batch.calibrations(k)
        agree += len(got) == len(ref) and all(min(_rel_error(g.matrix, r.matrix) for g in got) < 1e-9 for r in ref)
    rows.append({"check": "solve_minimal_batch == solve_minimal (noise 0 or 0.5 px)", "instances": n,
                 "agree %": 100.0 * agree / n})
    returned = all_valid = 0
    for _ in range(n):
        nrm = rng.normal(size=(4, 3))
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        planes = np.concatenate([nrm, rng.uniform(-200, 200, (4, 1))], axis=1)
        segs = np.array([random_segment(rng) for _ in range(4)])
        sols = solve_minimal(planes, segs) + solve_minimal_batch(planes[None], segs[None]).calibrations(0)
        returned += len(sols)
        all_valid += all(_valid_solution(c, planes, segs) for c in sols)
    rows.append({"check": "random inconsistent data: every returned solution valid", "instances": n,
                 "all valid %": 100.0 * all_valid / n, "solutions returned": returned})
    return rows


def format_checks(rows) -> str:
    out = ["| check | instances | result |", "|---|---|---|"]
    for r in rows:
        res = ", ".join(f"{k} {v:.2f}" if isinstance(v, float) else f"{k} {v}" for k, v in r.items() if k not in ("check", "instances"))
        out.append(f"| {r['check']} | {r['instances']} | {res} |")
    return "\n".join(out)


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
    p.add_argument("--check-instances", type=int, default=10_000, help="instances per success-rate check (0: skip)")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    rows = [
        bench_minimal(a.instances, a.seed),
        bench_batch(a.instances, a.seed),
        bench_known_scale(a.known_scale_instances, a.seed),
        bench_known_scale_batch(a.known_scale_instances, a.seed),
    ]
    print(format_table(rows))
    print()
    for competing, what in ((False, "ransac + refine"), (True, "ransac + competing-model check + refine")):
        rb = bench_robust(a.robust_runs, a.seed, competing=competing)
        print(
            f"robust calibration ({what}), {rb['candidates']} candidates ({rb['wrong']} wrong) from 40 frames, "
            f"{rb['runs']} runs: median {rb['median ms']:.1f} ms, p90 {rb['p90 ms']:.1f} ms; "
            f"right inlier set in {rb['right inliers %']:.0f} % of runs; median error {rb['median rot err deg']:.3f} deg, "
            f"{rb['median trans err mm']:.3f} mm"
        )
    if a.check_instances > 0:
        print()
        print(format_checks(success_rates(a.check_instances, a.seed)))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
