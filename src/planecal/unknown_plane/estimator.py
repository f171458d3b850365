"""The unknown-plane estimator of the shared LO-RANSAC loop (:mod:`planecal.estimation.robust_loop`).

Measurements are the line candidates of all frames, flattened (``owner``: the frame of each).
A model is a calibration with a plane in the reference frame.

- **generate**: :func:`planecal.unknown_plane.normal_search.search_normal` (a 200-normal grid,
  three finer cones: :data:`POLISH_LEVELS`) on the end points of
  one candidate in each of ``sample_size`` distinct frames (at least 6: 12 rows for the 10
  linear unknowns and the normal's 2);
- **score**: MSAC over frames: each frame costs the smallest sum of squared end-point distances
  of its candidates to the model's image line, capped at ``2 T^2``; a candidate is an inlier when
  both end points lie within ``T`` and it is its frame's best. ``wide`` counts the frames so
  explained at ``3 T``;
- **refine**: Levenberg-Marquardt on calibration and plane
  (:func:`planecal.unknown_plane.refine.refine_unknown_plane`) over the end points of the
  inliers at a threshold shrinking from 3 T to T, kept when the MSAC cost falls.
"""

from __future__ import annotations

import numpy as np

from planecal.errors import DegenerateConfigurationError, InsufficientMeasurementsError
from planecal.unknown_plane.model import image_lines
from planecal.unknown_plane.normal_search import MIN_FRAMES, search_normal
from planecal.unknown_plane.refine import refine_unknown_plane

LO_SCHEDULE = (3.0, 2.0, 1.5, 1.0, 1.0)
# Finer cones around the best grid normal of each hypothesis' search. With one (the former
# setting) 37-39 of 60 all-inlier samples of unknown_plane_session seeds 1-3 gave a model that
# local optimisation brings to the plane; with three, 60 of 60, for 1.6 x the time per
# hypothesis: less time per usable hypothesis, and the stopping rule's premise (an all-inlier
# sample finds the model) holds.
POLISH_LEVELS = 3
# LM iterations and tolerance of each LO pass (the procedure's final refinement converges fully).
LO_ITERATIONS = 15
LO_TOLERANCE = 1e-6


def flatten_candidates(frames):
    """``owner`` (M,), ``rank`` (M,) and end points ``ends`` (M, 2, 2) of every candidate of
    ``frames`` (PoseFrame list), frame by frame, each frame's candidates in its order."""
    owner, rank, ends = [], [], []
    for f_idx, fr in enumerate(frames):
        for c, seg in enumerate(np.asarray(fr.segments, float).reshape(-1, 2, 2)):
            owner.append(f_idx)
            rank.append(c)
            ends.append(seg)
    return np.asarray(owner, int), np.asarray(rank, int), np.asarray(ends, float).reshape(-1, 2, 2)


def frame_assignment(d, owner, n_frames: int, threshold_px: float):
    """Each frame's best candidate under MSAC at ``threshold_px``.

    Parameters
    ----------
    d : ndarray (M, 2)
        Distances (px) of each candidate's end points to its frame's model line (inf if none).
    owner : ndarray (M,)
    n_frames : int
    threshold_px : float

    Returns
    -------
    cost : float
        MSAC cost, px^2.
    choice : ndarray (F,), int
        Per frame the index (into the M candidates) of its inlier, -1 if none.
    err : ndarray (F,)
        Per frame the largest end-point distance of its best candidate, px.
    """
    cap = 2 * threshold_px**2
    cost_m = np.minimum((d * d).sum(axis=1), cap)
    err_m = d.max(axis=1)
    cost = np.full(n_frames, cap)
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


class PlaneSearchEstimator:
    """Calibration and plane from candidates of tracked frames (see the module docstring).

    Parameters
    ----------
    poses : ndarray (F, 4, 4)
        ``reference_from_marker`` of each frame.
    owner : ndarray (M,), int
        Frame (0..F-1) of each candidate.
    ends : ndarray (M, 2, 2)
        Candidate end points, px.
    threshold_px : float
    sample_size : int
        Frames per hypothesis (at least :data:`MIN_FRAMES`).
    n_dirs : int
        Normals of the hemisphere grid of each normal search.
    """

    def __init__(self, poses, owner, ends, threshold_px: float, sample_size: int, n_dirs: int = 200):
        self.poses = np.asarray(poses, float)
        self.owner = np.asarray(owner, int)
        self.ends = np.asarray(ends, float)
        self.T = float(threshold_px)
        self.sample_size = max(int(sample_size), MIN_FRAMES)
        self.n_dirs = int(n_dirs)
        self.n_frames = len(self.poses)

    def distances(self, model):
        """End-point distances (M, 2) of every candidate to its frame's line of ``model``."""
        cal, plane = model
        lines = image_lines(cal, plane, self.poses)[self.owner]  # (M, 3)
        d = np.abs(np.einsum("mi,mki->mk", lines[:, :2], self.ends) + lines[:, 2:3])
        return np.where(np.isfinite(d), d, np.inf)

    def assign(self, model, T=None):
        """``(cost, choice (F,), err (F,))`` of :func:`frame_assignment` at T (default: own)."""
        return frame_assignment(self.distances(model), self.owner, self.n_frames, self.T if T is None else T)

    def generate(self, samples: np.ndarray) -> list:
        """One ``(Calibration, plane)`` or None per sample (B, S)."""
        out = []
        for pick in samples:
            hyp = search_normal(np.repeat(self.poses[self.owner[pick]], 2, axis=0), self.ends[pick].reshape(-1, 2),
                                n_dirs=self.n_dirs, polish_levels=POLISH_LEVELS)
            out.append(None if hyp is None else hyp[:2])
        return out

    def score(self, hyps):
        """MSAC cost (B, 1) (inf where the search failed), frames explained at 3 T (B, 1), and
        the number of hypotheses scored."""
        cost = np.full((len(hyps), 1), np.inf)
        wide = np.zeros((len(hyps), 1), int)
        n = 0
        for k, h in enumerate(hyps):
            if h is None:
                continue
            d = self.distances(h)
            cost[k, 0] = frame_assignment(d, self.owner, self.n_frames, self.T)[0]
            wide[k, 0] = int((frame_assignment(d, self.owner, self.n_frames, LO_SCHEDULE[0] * self.T)[1] >= 0).sum())
            n += 1
        return cost, wide, n

    def hypothesis(self, hyps, k: int, j: int):
        return hyps[k]

    def inliers(self, choice) -> np.ndarray:
        """Candidate mask (M,) of a per-frame choice."""
        inl = np.zeros(len(self.owner), bool)
        inl[choice[choice >= 0]] = True
        return inl

    def evaluate(self, model):
        """Inlier mask (M,) and MSAC cost of ``model`` at T."""
        cost, choice, _ = self.assign(model)
        return self.inliers(choice), cost

    def refine(self, model, inl, cost, *, best_inliers=None):
        """Local optimisation: bounded LM on the inliers' end points, threshold 3 T down to T;
        stopped after the first pass when that lands on ``best_inliers`` (a promising model
        becoming the best one again)."""
        best = (model, inl, cost)
        cur = model
        for factor in LO_SCHEDULE:
            _, ch, _ = self.assign(cur, factor * self.T)
            keep = ch[ch >= 0]
            if len(keep) < self.sample_size:
                break
            try:
                ref = refine_unknown_plane(cur[0], cur[1], self.poses[self.owner[keep]], list(self.ends[keep]),
                                           max_iterations=LO_ITERATIONS, tolerance=LO_TOLERANCE)
            except (InsufficientMeasurementsError, DegenerateConfigurationError, np.linalg.LinAlgError, ValueError):
                # too few points, a singular offset fit, or a diverged step (Calibration refuses
                # non-finite values with ValueError): the sampled model stays
                break
            cur = (ref.calibration, ref.plane)
            new_inl, new_cost = self.evaluate(cur)
            if new_cost <= best[2]:
                best = (cur, new_inl, new_cost)
            if best_inliers is not None and np.array_equal(new_inl, best_inliers):
                break
            best_inliers = None
        return best
