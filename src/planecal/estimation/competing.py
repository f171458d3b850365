"""The competing-model check: is there a second consistent calibration in the candidates?

A plate's back face, or a reverberation, is a line parallel to the surface in every frame
where it shows; its lines form a second, fully consistent 8-DOF model, shifted along the
probe's axial axis, that RANSAC may prefer (its MSAC cost can be lower than the surface's).
After RANSAC, this check runs a second search on the candidates the first model did not use
(all of them, including those the physics prior demoted). When the second model explains
at least ``min_frame_fraction`` of the frames and maps the image at least ``min_offset_mm``
away from the first, the data hold two surfaces: the one the physics favours is kept (the
shallower along the scan lines: the phantom's surface is the first echo) and both are
recorded. Whether that choice is the physics' or a guess (a note or a warning) is judged by
:mod:`planecal.trust.competing`.

The second search is bounded: its sample budget is what the stopping rule asks to find, with
the configured confidence, a model with one inlier in each of ``min_frame_fraction`` of the
frames (spread evenly, one of the ``c_f`` candidate-plane pairs of frame f right). A competitor explaining
fewer frames is not what this check is for.

The second search reuses what the first has (:func:`search_competitor`): its measurement set
(no inputs re-checked, no ids rebuilt; both models' inliers from its scorer) and its scored
hypotheses: the best of them on the unused candidates seeds the search when it explains enough
frames there. It still samples: with the physics prior the competitor is made of demoted lines,
which the first search never draws (on the default session's trials none of the competitor's
inliers was sampleable), so no first-search hypothesis can be it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration
from planecal.estimation.options import CompetingOptions, RansacOptions
from planecal.estimation.ransac import SAMPLE_SIZE, MinimalSolverEstimator, default_solver, required_iterations
from planecal.estimation.robust_loop import FrameSampler, run_ransac
from planecal.estimation.scoring import Scorer, check_inputs


@dataclass(frozen=True)
class CompetingResult:
    """Outcome of :func:`check_competing`.

    ``calibration`` and ``inliers`` (over the measurement arrays) are the model to refine:
    RANSAC's, or the competitor when it is the shallower surface. ``record`` is the JSON-ready
    ``diagnostics["competing_models"]``. ``warning`` is kept for compatibility and is always
    None: the judgement and its texts are :func:`planecal.trust.competing.judge_competitor`'s.
    """

    calibration: Calibration
    inliers: np.ndarray
    record: dict
    warning: str | None = None


def _depth_offset(arr, inl_a, inl_b, geometry) -> float:
    """Median range (mm) by which model b's inlier lines lie behind model a's along the scan
    lines, over the frames where both have one (NaN if none). Without a geometry, image rows
    stand for scan lines (linear probe, nominal 1 px = 1 unit)."""
    from planecal.scan_geometry import ScanGeometry

    geo = geometry if geometry is not None else ScanGeometry("linear", np.ones(2), face_row=0.0)
    fa = {int(arr.frames[k]): k for k in np.flatnonzero(inl_a)}
    fb = {int(arr.frames[k]): k for k in np.flatnonzero(inl_b)}
    both = sorted(set(fa) & set(fb))
    if not both:
        return float("nan")
    sa = arr.segments[[fa[f] for f in both]]  # (F, 2, 2): all shared frames at once
    t = np.linspace(0, 1, 9)[None, :, None]
    lat, rho_a = geo.scan_coordinates(sa[:, :1] + t * (sa[:, 1:] - sa[:, :1]))  # (F, 9)
    gap = geo.range_on_line(arr.segments[[fb[f] for f in both]], lat) - rho_a
    rows = np.isfinite(gap).any(axis=1)
    return float(np.median(np.nanmedian(gap[rows], axis=1))) if rows.any() else float("nan")


def _model_record(cal: Calibration, inl, cost, arr, role: str) -> dict:
    d = cal.to_dict()
    return {
        "role": role,
        "rotation": d["rotation"],
        "translation": d["translation"],
        "scale": d["scale"],
        "inlier_frames": sorted({int(f) for f in arr.frames[inl]}),
        "cost_px2": float(cost),
    }


def search_budget(arr, candidates: np.ndarray, n_frames: int, fraction: float, confidence: float,
                  sample_size: int = SAMPLE_SIZE) -> int:
    """Samples that find, with ``confidence``, a model with one inlier in ``fraction`` of the
    ``n_frames`` frames among the ``candidates`` (mask over the arrays), spread evenly: in
    frame f one of its ``c_f`` measurements (candidate x plane pairs) is right."""
    _, per_frame = np.unique(arr.frames[candidates], return_counts=True)
    share = min(1.0, fraction * n_frames / max(len(per_frame), 1))
    k = required_iterations(share / per_frame, confidence, sample_size)
    return int(min(k, 100000)) if np.isfinite(k) else 0


def _assign(scorer: Scorer, prob, cal: Calibration):
    """Inliers (over the caller's arrays) and MSAC cost of ``cal``: :func:`~planecal.estimation.ransac.assign_inliers`
    on a measurement set already built."""
    inl, cost = scorer.assign_model(cal.rotation, cal.translation, cal.scale)
    out = np.zeros(prob.n_input, bool)
    out[prob.idx] = inl
    return out, cost


def _pool_seed(main: MinimalSolverEstimator, est: MinimalSolverEstimator, need: int, local_optimization: bool):
    """The first search's best kept hypothesis on the free candidates, refined, when it explains
    ``need`` frames there; else None."""
    R, t, s, _ = main.kept_hypotheses()
    if not len(R):
        return None
    r, e = est.scorer.errors(R, t, s)
    k = int(np.argmin(est.scorer.scores(r, e)))
    cal = Calibration(R[k], t[k], s[k])
    inl, cost = est.evaluate(cal)
    if len(np.unique(est.prob.frame_idx[inl])) < need:
        return None
    return est.refine(cal, inl, cost) if local_optimization else (cal, inl, cost)


def search_competitor(prob, free: np.ndarray, need: int, budget: int, ransac_options: RansacOptions, *,
                      solver=None, sample_size: int = SAMPLE_SIZE, main: MinimalSolverEstimator | None = None):
    """The best model among the ``free`` measurements explaining at least ``need`` frames, or None.

    The first search's measurement set ``prob`` (:class:`~planecal.estimation.scoring.Problem`)
    is reused, restricted to ``free`` (a mask over the caller's arrays); every free measurement
    may be drawn, the demoted ones too (a back face is what the search is for). When the first
    search's estimator ``main`` is given, its best kept hypothesis on the free candidates seeds
    the search (with its stopping rule applied from the start). The search is the shared loop
    with the first search's threshold, confidence, batch size and local optimisation, seed
    ``seed + 1``, at most ``budget`` samples (:func:`search_budget`).
    """
    ro = ransac_options
    sub = prob.subset(free[prob.idx])
    if sub.n_frames < max(need, sample_size):
        return None
    rng = np.random.default_rng(ro.seed + 1)
    est = MinimalSolverEstimator(sub, ro.threshold_px, default_solver if solver is None else solver, rng, sample_size)
    sampler = FrameSampler(sub.frame_idx, sub.sampleable, sample_size, rng)
    initial = None if main is None else _pool_seed(main, est, need, ro.local_optimization)
    run = run_ransac(est, sampler, confidence=ro.confidence, min_iterations=min(ro.min_iterations, budget),
                     max_iterations=max(budget, 1), batch_size=ro.batch_size,
                     local_optimization=ro.local_optimization, initial=initial)
    if run.model is None or len(np.unique(sub.frame_idx[run.inliers])) < need:
        return None
    return run.model


def check_competing(arr, calibration: Calibration, inliers: np.ndarray, *, ransac_options: RansacOptions,
                    geometry=None, params: CompetingOptions | None = None, solver=None,
                    sample_size: int = SAMPLE_SIZE, ransac_result=None) -> CompetingResult:
    """Look for a second consistent model among the candidates RANSAC's model left unused.

    Parameters
    ----------
    arr : planecal.measurements.plane_lines.MeasurementArrays
        The measurements given to RANSAC.
    calibration, inliers : Calibration, ndarray (M,) bool
        RANSAC's model and its inliers over ``arr``.
    ransac_options : RansacOptions
        RANSAC's options: the second search uses the same threshold and confidence, ``seed + 1``
        and a sample budget of its own (:func:`search_budget`).
    geometry : planecal.scan_geometry.ScanGeometry, optional
        The scan lines, to tell which model is shallower (default: image rows).
    params : CompetingOptions, optional
    solver, sample_size
        RANSAC's hypothesis generator and sample size, used by the second search too (a
        known-scale RANSAC's competitor is a known-scale model, not a free-scale one).
    ransac_result : planecal.estimation.ransac.RansacResult, optional
        RANSAC's result on ``arr`` with ``ransac_options``: its measurement set and kept
        hypotheses are reused (:func:`search_competitor`) instead of being rebuilt.

    Returns
    -------
    CompetingResult
    """
    p = params or CompetingOptions()
    ro = ransac_options
    threshold_px, confidence = ro.threshold_px, ro.confidence
    n_frames = len(np.unique(arr.frames))
    record = {"searched": False, "found": False, "models": [], "params": p.to_dict()}
    keep = CompetingResult(calibration, inliers, record)
    if not p.enabled:
        return keep
    used = {(int(f), int(c)) for f, c in zip(arr.frames[inliers], arr.line_ids[inliers])}
    free = np.array([(int(f), int(c)) not in used for f, c in zip(arr.frames, arr.line_ids)], bool)
    need = max(sample_size + 1, math.ceil(p.min_frame_fraction * n_frames))
    record["candidates"] = int(len({(int(f), int(c)) for f, c in zip(arr.frames[free], arr.line_ids[free])}))
    if len(np.unique(arr.frames[free])) < need:
        return keep
    budget = search_budget(arr, free, n_frames, p.min_frame_fraction, confidence, sample_size)
    record["searched"] = True
    record["budget"] = budget
    if budget == 0:
        return keep
    main = getattr(ransac_result, "search", None)
    if main is None or main.T != threshold_px or main.prob.n_input != len(arr.planes):
        main = None
        prob = check_inputs(arr.planes, arr.segments, threshold_px, confidence, arr.frames, arr.line_ids,
                            arr.plane_ids, None, 1)
    else:
        prob = main.prob
    cal_b = search_competitor(prob, free, need, budget, ro, solver=solver, sample_size=sample_size, main=main)
    if cal_b is None:
        return keep
    # both models' inliers with RANSAC's slot assignment over all candidates
    scorer = main.scorer if main is not None else Scorer(prob.planes, prob.segments, prob.slot, prob.line, threshold_px)
    (inl_a, cost_a), (inl_b, cost_b) = (_assign(scorer, prob, c) for c in (calibration, cal_b))
    ends = np.concatenate([arr.segments[inl_a].reshape(-1, 2), arr.segments[inl_b].reshape(-1, 2)])
    offset = float(np.sqrt(np.mean(np.sum((calibration.image_to_marker(ends) - cal_b.image_to_marker(ends)) ** 2, axis=1))))
    if offset < p.min_offset_mm:
        return keep
    depth = _depth_offset(arr, inl_a, inl_b, geometry)  # > 0: the competitor is deeper
    swap = np.isfinite(depth) and depth < 0
    first = _model_record(calibration, inl_a, cost_a, arr, "ransac")
    second = _model_record(cal_b, inl_b, cost_b, arr, "competitor")
    first["kept"], second["kept"] = not swap, bool(swap)
    unit = "mm" if geometry is not None else "px"
    record.update(found=True, models=[first, second], offset_mm=offset,
                  depth_offset=abs(depth) if np.isfinite(depth) else None, depth_unit=unit)
    if swap:
        return CompetingResult(cal_b, inl_b, record)
    return CompetingResult(calibration, inliers, record)
