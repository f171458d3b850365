"""Solver and estimator benchmark, PoseLib style: ``python -m planecal.bench``.

Sections (``--sections``, default all): ``solvers``, ``batch_svd``, ``robust``, ``calibration``,
``growth``, ``checks``, ``segmentation``, ``unknown_plane``, ``tracking``, ``live``.

For each solver, on random noise-free instances (:func:`planecal.simulate.instances.random_instance`):
solutions per instance, % of instances with at least one solution ("valid"), % in which
the ground truth is among the solutions (relative matrix error < 1e-6), the median and
99th percentile of log10 of the best solution's relative error, and the time per solve (per
hypothesis for the batch solver). Then the median wall time of a complete robust
calibration (``ransac`` + ``refine``) on 60 candidates from 40 frames, 40 % of them wrong.
All timings are single-threaded (BLAS threads pinned to 1).

``batch_svd``: the batch minimal solver against numpy's batched SVD of the same samples' 8x9
linear systems (the step an SVD-based solver starts with; the systems are built beforehand and
only the SVD is timed, so the comparison favours the SVD), on one large batch and on RANSAC's
batches of 32, for the array code and, with numba installed, the compiled kernel.
``calibration``: the median complete calibration with its diagnostics
(:func:`planecal.estimation.procedure.calibrate_sequence`, default options, jackknife on) at N = 20
frames of the default session (the trials study's draws), split into its stages
(:mod:`planecal.bench.calibration`). ``growth``: the same on synthetic sessions against the number of
frames (5-200, one candidate each) and of candidates per frame (1-20, 20 frames). ``segmentation``:
CPU ms per frame of the plane-echo detector and its agreement with PLUS's own baseline
(:mod:`planecal.bench.segmentation`); ``unknown_plane``: the water-tank path on a held-out
simulated 230-frame freehand sweep, with and without the firing-time document
(:mod:`planecal.bench.unknown_plane`); ``tracking``: the checkerboard detection's CPU time and its
corners against the truth, with and without the half-size search (:mod:`planecal.bench.tracking`). ``live``: ``planecal
live`` on PlusServer-like streams at 30 and 80 Hz (``--live-rates``): the share of the frames
processed and the latency from an image's receipt to its status (:func:`planecal.live.bench.stream_bench`;
run on every core, as live runs, not pinned to one).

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

import numpy as np

from planecal.simulate.instances import random_instance, realistic_instance

#: Environment of a single-threaded run (read by the BLAS libraries when numpy loads:
#: :func:`main` re-executes the process when they are not set).
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

SECTIONS = ("solvers", "batch_svd", "robust", "calibration", "growth", "checks", "segmentation", "unknown_plane", "tracking",
            "live")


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


def endpoint_systems(planes, segments) -> np.ndarray:
    """The 8x9 systems ``A`` of :func:`planecal.solvers.minimal.endpoint_system` for K samples
    at once, (K, 8, 9) (unit normals, normalised end points)."""
    from planecal.solvers.common import image_normalisation

    P = planes / np.linalg.norm(planes[..., :3], axis=-1, keepdims=True)
    centre, scale = image_normalisation(segments)
    pts = (segments.reshape(len(P), 8, 2) - centre[:, None, :]) / scale[:, None, None]
    n = np.repeat(P[..., :3], 2, axis=1)
    return np.concatenate([pts[..., :1] * n, pts[..., 1:] * n, n], axis=-1)


def bench_batch_vs_svd(n: int, seed: int, small: int = 32, repeats: int = 3) -> list[dict]:
    """Time per sample of ``solve_minimal_batch`` (array code; compiled kernel when numba is
    installed) against ``numpy.linalg.svd`` of the same samples' 8x9 systems, on one batch of
    ``n`` samples and on batches of ``small``; CPU time, the best of ``repeats`` runs each."""
    from planecal.solvers import batch_kernel, solve_minimal_batch

    rng = np.random.default_rng(seed)
    insts = [random_instance(rng) for _ in range(n)]
    P = np.array([i.planes for i in insts])
    S = np.array([i.segments for i in insts])
    A = endpoint_systems(P, S)
    n_small = min(n // small, 300) * small

    def per_sample(fn, K, total):
        best = np.inf
        for _ in range(repeats):
            t0 = time.process_time()
            for i in range(0, total, K):
                fn(i, i + K)
            best = min(best, time.process_time() - t0)
        return best / total

    paths = [("array code", False)] + ([("compiled (numba)", True)] if batch_kernel.AVAILABLE else [])
    rows = []
    for K, total in ((n, n), (small, n_small)):
        svd = per_sample(lambda a, b: np.linalg.svd(A[a:b]), K, total)
        for name, compiled in paths:
            solver = per_sample(lambda a, b, c=compiled: solve_minimal_batch(P[a:b], S[a:b], compiled=c), K, total)
            rows.append({"batch": K, "path": name, "solver_us": 1e6 * solver, "svd_us": 1e6 * svd, "speedup": svd / solver})
    return rows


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
    from planecal.estimation.options import RansacOptions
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
            ro = RansacOptions().replace(threshold_px=3.0, seed=r, min_iterations=20)
            comp = check_competing(arr, cal, inliers, ransac_options=ro)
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


def single_core() -> str:
    """Pin this process to one CPU; returns a description."""
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"one core (CPU {cpu})"
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return "one core not enforced (no sched_setaffinity)"


def machine_reference(repeats: int = 3) -> str:
    """Two fixed workloads, to compare figures taken at different times: a shared (virtual)
    machine's speed can change by 2x within an hour with nothing else running on it. Best of
    ``repeats``: 3 M Python multiply-adds, 10 SVDs of a 400 x 400 matrix."""
    import time

    x = np.random.default_rng(0).normal(size=(400, 400))
    py, la = [], []
    for _ in range(repeats):
        t0, acc = time.perf_counter(), 0
        for i in range(3_000_000):
            acc += i * i
        t1 = time.perf_counter()
        for _ in range(10):
            np.linalg.svd(x)
        py.append(t1 - t0)
        la.append(time.perf_counter() - t1)
    return f"machine reference: Python loop {min(py):.2f} s, numpy SVDs {min(la):.2f} s (lower is faster)"


def reexec_single_threaded(argv) -> None:
    """Re-execute with the BLAS thread variables at 1 when they are not: numpy is already loaded
    when ``python -m planecal.bench`` runs this module (``planecal`` imports it), too late to set them."""
    import sys

    if all(os.environ.get(v) == "1" for v in THREAD_VARS) or os.environ.get("PLANECAL_BENCH_CHILD"):
        return
    env = dict(os.environ, PLANECAL_BENCH_CHILD="1", **{v: "1" for v in THREAD_VARS})
    os.execve(sys.executable, [sys.executable, "-m", "planecal.bench", *argv], env)


def print_calibration(a) -> None:
    from planecal.bench.calibration import format_stages, time_calibrations, trial_frame_sets
    from planecal.bench.sessions import default_session

    meas, where = default_session(a.session_cache)
    m = meas["single_plane"]
    print(f"default session: {where}")
    for n in (20,) + tuple(x for x in a.calibration_frames if x != 20):
        r = time_calibrations(m, trial_frame_sets(m, n, a.calibration_runs))
        print(f"complete calibration with diagnostics (calibrate_sequence, default options, jackknife on), N = {n} of the "
              f"default session's {len(m.frames)} single-plane frames, {r['runs']} trials' draws ({r['failed']} failed): "
              f"median {r['total_ms']:.1f} ms CPU, p90 {r['p90_ms']:.1f} ms; median per stage (ms): {format_stages(r['stages_ms'])}; "
              f"jackknife replicates refitted by LM: {100 * r['refit_share']:.0f} %")


def print_growth(a) -> None:
    from planecal.bench.calibration import format_growth, growth

    print("cost per calibration (CPU ms, median of "
          f"{a.growth_runs} synthetic sessions, all frames, 400 echo points per line) against frames, one candidate each:")
    print(format_growth(growth(a.growth_frames, runs=a.growth_runs, seed=a.seed), "frames"))
    print()
    print("against candidates per frame (20 frames; one true, the others wrong lines):")
    print(format_growth(growth(a.growth_candidates, frames=20, runs=a.growth_runs, seed=a.seed), "candidates_per_frame"))


def print_batch_svd(a) -> None:
    rows = bench_batch_vs_svd(a.batch_svd_instances, a.seed)
    print("| batch | path | solver us/sample | batched SVD us/sample | SVD time / solver time |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['batch']} | {r['path']} | {r['solver_us']:.2f} | {r['svd_us']:.2f} | {r['speedup']:.1f}x |")


def main(argv=None) -> int:
    import sys

    argv = sys.argv[1:] if argv is None else list(argv)
    reexec_single_threaded(argv)
    p = argparse.ArgumentParser(prog="python -m planecal.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--sections", default=",".join(SECTIONS), help=f"comma-separated, of {', '.join(SECTIONS)}")
    p.add_argument("--instances", type=int, default=100_000, help="instances for the Algorithm 2 solvers")
    p.add_argument("--known-scale-instances", type=int, default=10_000, help="instances for Algorithm 1")
    p.add_argument("--batch-svd-instances", type=int, default=100_000, help="samples of the batch solver against SVD")
    p.add_argument("--robust-runs", type=int, default=50)
    p.add_argument("--calibration-runs", type=int, default=50, help="trials' draws timed per N on the default session")
    p.add_argument("--calibration-frames", type=lambda s: [int(x) for x in s.split(",")], default=[20],
                   help="N of the default-session calibrations (20 always)")
    p.add_argument("--session-cache", default="benchmarks/bench_session",
                   help="where the default session is built when results/sim_default/measurements.json is absent")
    p.add_argument("--growth-frames", type=lambda s: [int(x) for x in s.split(",")], default=[5, 10, 20, 50, 100, 200])
    p.add_argument("--growth-candidates", type=lambda s: [int(x) for x in s.split(",")], default=[1, 2, 5, 10, 20])
    p.add_argument("--growth-runs", type=int, default=3)
    p.add_argument("--check-instances", type=int, default=10_000, help="instances per success-rate check (0: skip)")
    p.add_argument("--sweep-cache", default="benchmarks", help="where the held-out sweep is simulated (once)")
    p.add_argument("--sweep-seed", type=int, default=11, help="seed of the held-out sweep (streams seeds 0-3 are the tests')")
    p.add_argument("--sweep-runs", type=int, default=3, help="calibrations of the sweep timed per case")
    p.add_argument("--tracking-seeds", type=lambda s: [int(x) for x in s.split(",")], default=[5, 11],
                   help="tracking: seeds of the held-out sessions (simulated once into --sweep-cache)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--live-rates", type=lambda s: [float(x) for x in s.split(",")], default=[30.0, 80.0],
                   help="live: stream rates, Hz")
    p.add_argument("--live-seconds", type=float, default=6.0, help="live: seconds of stream per rate")
    a = p.parse_args(argv)
    sections = [x.strip() for x in a.sections.split(",") if x.strip()]
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        p.error(f"unknown sections {unknown}; choose from {', '.join(SECTIONS)}")
    from planecal.solvers import batch

    all_cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    print(f"{single_core()}, BLAS threads {os.environ.get('OPENBLAS_NUM_THREADS')}; batch solver: "
          f"{'compiled (numba)' if batch.COMPILED else 'array code'} by default")
    print(machine_reference())
    if "solvers" in sections:
        rows = [
            bench_minimal(a.instances, a.seed),
            bench_batch(a.instances, a.seed),
            bench_known_scale(a.known_scale_instances, a.seed),
            bench_known_scale_batch(a.known_scale_instances, a.seed),
        ]
        print(format_table(rows))
        print()
    if "batch_svd" in sections:
        print_batch_svd(a)
        print()
    if "robust" in sections:
        for competing, what in ((False, "ransac + refine"), (True, "ransac + competing-model check + refine")):
            rb = bench_robust(a.robust_runs, a.seed, competing=competing)
            print(
                f"robust calibration ({what}), {rb['candidates']} candidates ({rb['wrong']} wrong) from 40 frames, "
                f"{rb['runs']} runs: median {rb['median ms']:.1f} ms, p90 {rb['p90 ms']:.1f} ms; "
                f"right inlier set in {rb['right inliers %']:.0f} % of runs; median error {rb['median rot err deg']:.3f} deg, "
                f"{rb['median trans err mm']:.3f} mm"
            )
        print()
    if "calibration" in sections:
        print_calibration(a)
        print()
    if "growth" in sections:
        print_growth(a)
        print()
    if "checks" in sections and a.check_instances > 0:
        print(format_checks(success_rates(a.check_instances, a.seed)))
        print()
    if "segmentation" in sections:
        from planecal.bench.segmentation import print_segmentation

        print_segmentation(a)
        print()
    if "unknown_plane" in sections:
        from planecal.bench.unknown_plane import print_unknown_plane

        print_unknown_plane(a)
        print()
    if "tracking" in sections:
        from planecal.bench.tracking import print_tracking

        print_tracking(a)
        print()
    if "live" in sections:
        print_live(a, all_cpus)
    return 0


def print_live(a, cpus) -> None:
    from planecal.live.bench import format_stream, stream_bench

    if cpus:
        os.sched_setaffinity(0, cpus)  # live runs its foreground and its recalibration on two cores
    print(f"live (on {len(cpus) if cpus else '?'} cores):")
    for hz in a.live_rates:
        print(format_stream(stream_bench(hz, a.live_seconds, seed=a.seed)), flush=True)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
