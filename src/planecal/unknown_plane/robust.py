"""RANSAC over all line candidates for the unknown-plane calibration.

A hypothesis comes from :func:`planecal.unknown_plane.normal_search.search_normal` on the end
points of one candidate in each of ``sample_frames`` distinct frames (the candidate of a frame
drawn with probability proportional to ``rank_decay ** rank``, the detector's ranking: its
first candidate is usually the plane). Scoring is MSAC over frames: each frame costs the
smallest sum of squared end-point distances of its candidates to the hypothesis' image line,
capped at ``2 threshold^2``; a candidate is an inlier when both end points lie within
``threshold_px`` and it is its frame's best. Whenever the best score improves, the model is
refined by Levenberg-Marquardt on the end points of its inliers at a threshold shrinking from
3 T to T (LO-RANSAC, Chum et al. 2003), and kept if its score improves.

Stopping: a sample is all-inlier with probability about ``q^S`` (``q`` the mean over frames of
the probability of drawing the frame's inlier candidate, 0 for frames without one); RANSAC
stops after ``max(min_iterations, log(1 - confidence) / log(1 - q^S))`` samples or at
``max_iterations``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import CalibrationFailedError, InsufficientMeasurementsError
from planecal.unknown_plane.model import image_lines
from planecal.unknown_plane.normal_search import MIN_FRAMES, search_normal
from planecal.unknown_plane.refine import refine_unknown_plane

LO_SCHEDULE = (3.0, 2.0, 1.5, 1.0, 1.0)


@dataclass(frozen=True)
class PlaneRansacResult:
    """Outcome of :func:`ransac_unknown_plane`.

    Attributes
    ----------
    calibration : Calibration
    plane : ndarray (4,)
    choice : ndarray (F,), int
        Per frame (input order) the index of its inlier candidate, -1 if none.
    errors_px : ndarray (F,)
        Per frame the largest end-point distance of its best candidate, px.
    iterations : int
    confident : bool
    score : float
    """

    calibration: Calibration
    plane: np.ndarray
    choice: np.ndarray
    errors_px: np.ndarray
    iterations: int
    confident: bool
    score: float


def _flat(frames):
    owner, rank, ends = [], [], []
    for f_idx, fr in enumerate(frames):
        for c, seg in enumerate(np.asarray(fr.segments, float).reshape(-1, 2, 2)):
            owner.append(f_idx)
            rank.append(c)
            ends.append(seg)
    return np.asarray(owner, int), np.asarray(rank, int), np.asarray(ends, float).reshape(-1, 2, 2)


def score_model(calibration, plane, poses, owner, ends, n_frames, threshold_px):
    """MSAC cost, per-frame choice (-1 = none), per-frame error of the best candidate."""
    lines = image_lines(calibration, plane, poses)[owner]  # (M, 3)
    d = np.abs(np.einsum("mi,mki->mk", lines[:, :2], ends) + lines[:, 2:3])
    d = np.where(np.isfinite(d), d, np.inf)
    cost_m = np.minimum((d * d).sum(axis=1), 2 * threshold_px**2)
    err_m = d.max(axis=1)
    cost = np.full(n_frames, 2 * threshold_px**2)
    err = np.full(n_frames, np.inf)
    choice = np.full(n_frames, -1)
    order = np.lexsort((cost_m, owner))  # per frame, best candidate first
    first = np.ones(len(order), bool)
    first[1:] = owner[order][1:] != owner[order][:-1]
    best = order[first]
    cost[owner[best]] = cost_m[best]
    err[owner[best]] = err_m[best]
    ok = err_m[best] <= threshold_px
    choice[owner[best][ok]] = best[ok]
    return float(cost.sum()), choice, err


def ransac_unknown_plane(frames, *, threshold_px: float = 4.0, sample_frames: int = 10, n_dirs: int = 200,
                         rank_decay: float = 0.2, confidence: float = 0.999, min_iterations: int = 30,
                         max_iterations: int = 3000, seed: int = 0) -> PlaneRansacResult:
    """Robust calibration and plane from all candidates of ``frames`` (PoseFrame list).

    Raises
    ------
    InsufficientMeasurementsError
        Fewer than ``max(sample_frames, 6)`` frames with a candidate.
    CalibrationFailedError
        No hypothesis explains at least ``sample_frames`` frames.
    """
    usable = [f for f in frames if len(f.segments)]
    S = max(int(sample_frames), MIN_FRAMES)
    if len(usable) < S:
        raise InsufficientMeasurementsError(
            f"unknown-plane RANSAC: {len(usable)} frames with a line candidate; at least {S} are needed "
            "(the plane and the calibration have 11 unknowns)")
    F = len(usable)
    poses = np.asarray([f.reference_from_marker for f in usable], float)
    owner, rank, ends = _flat(usable)
    w = rank_decay ** rank.astype(float)
    per_frame_w = np.bincount(owner, weights=w, minlength=F)
    prob = w / per_frame_w[owner]
    starts = np.searchsorted(owner, np.arange(F))
    counts = np.bincount(owner, minlength=F)
    rng = np.random.default_rng(seed)
    best = None
    solvable = 0
    it, needed = 0, max_iterations
    while it < max(min_iterations, min(needed, max_iterations)) and it < max_iterations:
        it += 1
        fs = rng.choice(F, S, replace=False)
        pick = np.empty(S, int)
        for j, f in enumerate(fs):
            sl = slice(starts[f], starts[f] + counts[f])
            pick[j] = starts[f] + rng.choice(counts[f], p=prob[sl])
        hyp = search_normal(np.repeat(poses[owner[pick]], 2, axis=0), ends[pick].reshape(-1, 2), n_dirs=n_dirs,
                            polish_levels=1)
        if hyp is None:
            continue
        solvable += 1
        cal, plane, _ = hyp
        cost, choice, err = score_model(cal, plane, poses, owner, ends, F, threshold_px)
        if best is not None and cost >= best[0]:
            continue
        # local optimisation on the end points of the inliers, threshold shrinking to T
        for factor in LO_SCHEDULE:
            _, ch, _ = score_model(cal, plane, poses, owner, ends, F, factor * threshold_px)
            keep = ch[ch >= 0]
            if len(keep) < S:
                break
            try:
                ref = refine_unknown_plane(cal, plane, poses[owner[keep]], list(ends[keep]), max_iterations=15,
                                           tolerance=1e-6)
            except Exception:  # noqa: BLE001 - a failed local step keeps the sampled model
                break
            c2, ch2, e2 = score_model(ref.calibration, ref.plane, poses, owner, ends, F, threshold_px)
            if c2 <= cost:
                cal, plane, cost, choice, err = ref.calibration, ref.plane, c2, ch2, e2
        best = (cost, cal, plane, choice, err)
        chosen = best[3]
        q = np.zeros(F)
        has = chosen >= 0
        q[owner[chosen[has]]] = prob[chosen[has]]
        p_all = float(np.mean(q)) ** S
        if p_all >= 1.0:
            needed = 0
        elif p_all > 0:
            needed = int(np.ceil(np.log(1 - confidence) / np.log1p(-p_all)))
    if solvable == 0:
        from planecal.errors import DegenerateConfigurationError
        from planecal.unknown_plane.observability import ADVICE

        raise DegenerateConfigurationError(
            f"unknown-plane RANSAC: none of {it} samples of {S} frames determines a calibration for any plane "
            f"normal: the motion is degenerate (e.g. rotations that never change the plane's direction in the "
            f"probe's frame); {ADVICE}")
    if best is None or (best[3] >= 0).sum() < S:
        raise CalibrationFailedError(
            f"unknown-plane RANSAC: no model explains {S} frames within {threshold_px} px after {it} samples; "
            "check that the frames image one flat plane and that the line candidates find it")
    cost, cal, plane, choice, err = best
    # map candidate indices back to per-frame candidate ranks, in the caller's frame order
    idx = {id(f): k for k, f in enumerate(usable)}
    out_choice = np.full(len(frames), -1)
    out_err = np.full(len(frames), np.inf)
    for j, f in enumerate(frames):
        k = idx.get(id(f))
        if k is not None:
            out_choice[j] = rank[choice[k]] if choice[k] >= 0 else -1
            out_err[j] = err[k]
    return PlaneRansacResult(cal, plane, out_choice, out_err, it, it < max_iterations or needed <= it, cost)
