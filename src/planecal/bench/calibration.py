"""Timing of complete calibrations, :func:`planecal.estimation.procedure.calibrate_sequence` with
its diagnostics, split into its stages, and how the cost grows with frames and candidates.

Times are CPU seconds of this process (``time.process_time``); the benchmark pins itself to one
core, so on a quiet machine they equal wall time. The stages are timed by wrapping the functions
:mod:`planecal.estimation.procedure` calls (``ransac``, ``check_competing``, ``refine``,
``assess``) and the jackknife inside :func:`planecal.trust.assess.assess`; a stage a future
procedure no longer calls is reported as absent.
"""

from __future__ import annotations

import importlib
import time
from contextlib import contextmanager

import numpy as np

from planecal.errors import PlanecalError

#: stage name -> (module, function) wrapped for timing.
STAGES = {
    "ransac": ("planecal.estimation.procedure", "ransac"),
    "competing": ("planecal.estimation.procedure", "check_competing"),
    "refine": ("planecal.estimation.procedure", "refine"),
    "assess": ("planecal.estimation.procedure", "assess"),
    "jackknife": ("planecal.trust.assess", "jackknife"),
}


@contextmanager
def stage_timer():
    """Wrap the stages' functions; yields a dict stage -> CPU seconds accumulated (reset it
    between calibrations). Absent stages stay out of the dict."""
    spent, saved = {}, []
    for name, (mod_name, attr) in STAGES.items():
        mod = importlib.import_module(mod_name)
        fn = getattr(mod, attr, None)
        if fn is None:
            continue

        def wrapped(*a, _fn=fn, _name=name, **k):
            t0 = time.process_time()
            try:
                return _fn(*a, **k)
            finally:
                spent[_name] = spent.get(_name, 0.0) + time.process_time() - t0

        saved.append((mod, attr, fn))
        setattr(mod, attr, wrapped)
    try:
        yield spent
    finally:
        for mod, attr, fn in saved:
            setattr(mod, attr, fn)


def time_calibrations(meas, frame_sets, options=None) -> dict:
    """Calibrate ``meas`` on each frame set (None: all frames) with ``options`` (default the
    schema's: RANSAC, competing-model check, LM, diagnostics with the jackknife), RANSAC seeded
    per run as the trials study seeds it.

    Returns
    -------
    dict
        ``runs``, ``failed``, ``total_ms`` (median), ``p90_ms``, ``stages_ms`` (median per stage;
        ``assess`` without the jackknife, which is reported apart), ``refit_share`` (jackknife
        replicates refitted by LM).
    """
    from planecal.estimation.options import CalibrationOptions
    from planecal.estimation.procedure import calibrate_sequence
    from planecal.study.trials import trial_options

    options = options if options is not None else CalibrationOptions()
    totals, stages, failed, refit, reps = [], [], 0, 0, 0
    with stage_timer() as spent:
        for k, frames in enumerate(frame_sets):
            spent.clear()
            t0 = time.process_time()
            try:
                out = calibrate_sequence(meas, frames, options=trial_options(options, k))
            except PlanecalError:
                failed += 1
                continue
            totals.append(time.process_time() - t0)
            s = dict(spent)
            if "assess" in s and "jackknife" in s:
                s["assess"] -= s["jackknife"]
            stages.append(s)
            if out.uncertainty:
                refit += int(out.uncertainty.get("n_refit", 0))
                reps += int(out.uncertainty.get("n_replicates", 0)) + int(out.uncertainty.get("n_failed", 0))
    names = [n for n in STAGES if any(n in s for s in stages)]
    return {
        "runs": len(frame_sets),
        "failed": failed,
        "total_ms": 1e3 * float(np.median(totals)) if totals else float("nan"),
        "p90_ms": 1e3 * float(np.percentile(totals, 90)) if totals else float("nan"),
        "stages_ms": {n: 1e3 * float(np.median([s.get(n, 0.0) for s in stages])) for n in names},
        "refit_share": refit / reps if reps else float("nan"),
    }


def trial_frame_sets(meas, n: int, count: int, seed: int = 2026, dataset: str = "sim_default") -> list:
    """The frames of the trials study's first ``count`` trials of N = ``n`` (the same draws)."""
    from planecal.study.trials import draw_frames, trial_seed

    return [draw_frames(meas.frame_ids, n, trial_seed(seed, dataset, meas.name, n, k)) for k in range(count)]


def growth(sizes, *, candidates_per_frame: int = 1, frames: int | None = None, runs: int = 3, seed: int = 0) -> list:
    """Cost per calibration on synthetic sessions (:func:`planecal.bench.sessions.synthetic_session`),
    all frames used: over ``sizes`` frames (``candidates_per_frame`` each), or, with ``frames``
    given, over ``sizes`` candidates per frame. One row per size."""
    from planecal.bench.sessions import synthetic_session

    rows = []
    for size in sizes:
        n_frames, cands = (size, candidates_per_frame) if frames is None else (frames, size)
        rng = np.random.default_rng([seed, n_frames, cands])
        sessions = [synthetic_session(rng, n_frames, cands) for _ in range(runs)]
        res = [time_calibrations(m, [None]) for m in sessions]
        ok = [r for r in res if r["failed"] == 0]
        row = {"frames": n_frames, "candidates_per_frame": cands, "runs": runs, "failed": runs - len(ok)}
        if ok:
            row["total_ms"] = float(np.median([r["total_ms"] for r in ok]))
            row["stages_ms"] = {k: float(np.median([r["stages_ms"].get(k, 0.0) for r in ok])) for k in ok[0]["stages_ms"]}
        rows.append(row)
    return rows


def format_stages(stages: dict) -> str:
    return ", ".join(f"{k} {v:.1f}" for k, v in stages.items())


def format_growth(rows, key: str) -> str:
    stages = list(STAGES)
    out = [f"| {key} | median ms | " + " | ".join(stages) + " |", "|" + "---|" * (2 + len(stages))]
    for r in rows:
        if "total_ms" not in r:
            out.append(f"| {r[key]} | failed | " + " | ".join("" for _ in stages) + " |")
            continue
        st = r["stages_ms"]
        out.append(f"| {r[key]} | {r['total_ms']:.1f} | " + " | ".join(f"{st[s]:.1f}" if s in st else "-" for s in stages) + " |")
    return "\n".join(out)
