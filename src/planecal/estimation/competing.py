"""The competing-model check: is there a second consistent calibration in the candidates?

A plate's back face, or a reverberation, is a line parallel to the surface in every frame
where it shows; its lines form a second, fully consistent 8-DOF model, shifted along the
probe's axial axis, that RANSAC may prefer (its MSAC cost can be lower than the surface's).
After RANSAC, this check runs a second RANSAC on the candidates the first model did not use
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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import CalibrationFailedError, DegenerateConfigurationError, InsufficientMeasurementsError
from planecal.estimation.options import CompetingOptions, RansacOptions
from planecal.estimation.ransac import SAMPLE_SIZE, assign_inliers, ransac, required_iterations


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
    gaps = []
    t = np.linspace(0, 1, 9)[:, None]
    for f in sorted(set(fa) & set(fb)):
        sa = arr.segments[fa[f]]
        lat, rho_a = geo.scan_coordinates(sa[0] + t * (sa[1] - sa[0]))
        rho_b = geo.range_on_line(arr.segments[fb[f]], lat)
        ok = np.isfinite(rho_b)
        if ok.any():
            gaps.append(float(np.median(rho_b[ok] - rho_a[ok])))
    return float(np.median(gaps)) if gaps else float("nan")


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


def check_competing(arr, calibration: Calibration, inliers: np.ndarray, *, ransac_options: RansacOptions,
                    geometry=None, params: CompetingOptions | None = None, solver=None,
                    sample_size: int = SAMPLE_SIZE) -> CompetingResult:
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

    Returns
    -------
    CompetingResult
    """
    p = params or CompetingOptions()
    ro = ransac_options
    threshold_px, confidence = ro.threshold_px, ro.confidence
    kw = dict(frames=arr.frames, line_ids=arr.line_ids, plane_ids=arr.plane_ids)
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
    idx = np.flatnonzero(free)
    try:
        res2 = ransac(arr.planes[idx], arr.segments[idx], seed=ro.seed + 1,
                      frames=arr.frames[idx], line_ids=arr.line_ids[idx], plane_ids=arr.plane_ids[idx],
                      options=ro.replace(min_iterations=min(ro.min_iterations, budget), max_iterations=max(budget, 1)),
                      min_support=need, solver=solver, sample_size=sample_size)
    except (CalibrationFailedError, InsufficientMeasurementsError, DegenerateConfigurationError):
        return keep
    if len(res2.inlier_frames) < need:
        return keep
    inl_a, cost_a = assign_inliers(calibration, arr.planes, arr.segments, threshold_px, **kw)
    inl_b, cost_b = assign_inliers(res2.calibration, arr.planes, arr.segments, threshold_px, **kw)
    ends = np.concatenate([arr.segments[inl_a].reshape(-1, 2), arr.segments[inl_b].reshape(-1, 2)])
    offset = float(np.sqrt(np.mean(np.sum((calibration.image_to_marker(ends) - res2.calibration.image_to_marker(ends)) ** 2, axis=1))))
    if offset < p.min_offset_mm:
        return keep
    depth = _depth_offset(arr, inl_a, inl_b, geometry)  # > 0: the competitor is deeper
    swap = np.isfinite(depth) and depth < 0
    first = _model_record(calibration, inl_a, cost_a, arr, "ransac")
    second = _model_record(res2.calibration, inl_b, cost_b, arr, "competitor")
    first["kept"], second["kept"] = not swap, bool(swap)
    unit = "mm" if geometry is not None else "px"
    record.update(found=True, models=[first, second], offset_mm=offset,
                  depth_offset=abs(depth) if np.isfinite(depth) else None, depth_unit=unit)
    if swap:
        return CompetingResult(res2.calibration, inl_b, record)
    return CompetingResult(calibration, inliers, record)
