"""RANSAC over all line candidates for the unknown-plane calibration.

The search is the shared LO-RANSAC loop (:func:`planecal.estimation.robust_loop.run_ransac`)
with the estimator :class:`planecal.unknown_plane.estimator.PlaneSearchEstimator`: a hypothesis
is the normal search on one candidate in each of ``sample_frames`` distinct frames, scored by
MSAC over frames, refined on its inliers (see that module). Sampling, the exact stopping rule
``e_S(q) / C(F, S)`` and the degenerate bail-out are the known-plane calibration's.

Which candidates seed hypotheses: by default **the detector's first candidate of each frame**
(a mask, as the known-plane path's physics prior; the other candidates are never drawn but
still scored, so a frame whose first candidate misses the plane still counts as an inlier
through its right one). The caller may pass its own mask (``sampleable``). Measured on the
default simulated session's detections taken as an unknown-plane sweep (30 frames, 2-4
candidates each, the plane's line first in 26; ``tools/robust_estimation.py mask-vs-weights``,
``docs/robust_estimation.md``), the samples the exact stopping rule asks for at the true
inliers (S = 10, confidence 0.999): 36 with this mask, 189 with the former ``0.2 ** rank``
weights, 56 488 with every candidate drawn uniformly (11 with the physics prior's mask, which
the unknown-plane frames do not carry); on ``unknown_plane_session`` (spurious candidates in a
quarter of the frames, ranked first half the time) 24, 24 and 28. A detector whose first
candidate is wrong in many frames makes this mask (like the weights) slow: each such frame
can seed no all-inlier sample, and the stopping rule counts that honestly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import CalibrationFailedError, DegenerateConfigurationError, InsufficientMeasurementsError
from planecal.estimation.robust_loop import FrameSampler, run_ransac
from planecal.unknown_plane.estimator import PlaneSearchEstimator, flatten_candidates
from planecal.unknown_plane.normal_search import MIN_FRAMES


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
        Samples drawn (each one normal search).
    confident : bool
        The stopping rule's confidence was reached before ``max_iterations``.
    score : float
        MSAC cost of the model, px^2.
    """

    calibration: Calibration
    plane: np.ndarray
    choice: np.ndarray
    errors_px: np.ndarray
    iterations: int
    confident: bool
    score: float


def ransac_unknown_plane(frames, *, threshold_px: float = 4.0, sample_frames: int = 10, n_dirs: int = 200,
                         confidence: float = 0.999, min_iterations: int = 30, max_iterations: int = 3000,
                         seed: int = 0, sampleable=None, local_optimization: bool = True) -> PlaneRansacResult:
    """Robust calibration and plane from all candidates of ``frames`` (PoseFrame list).

    Parameters
    ----------
    frames : sequence of PoseFrame
    threshold_px : float
        Largest end-point distance (px) of an inlier to the model's line.
    sample_frames : int
        Frames per hypothesis (at least 6).
    n_dirs : int
        Hemisphere normals of each hypothesis' normal search.
    confidence : float
    min_iterations, max_iterations : int
    seed : int
    sampleable : sequence of bool arrays, optional
        Per frame (input order), which of its candidates may seed hypotheses (default: the
        first of each frame). The others are still scored.
    local_optimization : bool

    Raises
    ------
    InsufficientMeasurementsError
        Fewer than ``max(sample_frames, 6)`` frames with a (sampleable) candidate.
    DegenerateConfigurationError
        No sample determined a calibration for any normal.
    CalibrationFailedError
        No hypothesis explains at least ``sample_frames`` frames.
    """
    keep = [k for k, f in enumerate(frames) if len(f.segments)]
    usable = [frames[k] for k in keep]
    S = max(int(sample_frames), MIN_FRAMES)
    if len(usable) < S:
        raise InsufficientMeasurementsError(
            f"unknown-plane RANSAC: {len(usable)} frames with a line candidate; at least {S} are needed "
            "(the plane and the calibration have 11 unknowns)")
    poses = np.asarray([f.reference_from_marker for f in usable], float)
    owner, rank, ends = flatten_candidates(usable)
    if sampleable is None:
        mask = rank == 0
    else:
        mask = np.concatenate([np.asarray(sampleable[k], bool).reshape(-1) for k in keep])
        if mask.shape != owner.shape:
            raise ValueError(f"unknown-plane RANSAC: sampleable must give one flag per candidate "
                             f"({len(owner)} candidates), got {mask.shape[0]}")
    rng = np.random.default_rng(seed)
    est = PlaneSearchEstimator(poses, owner, ends, threshold_px, S, n_dirs=n_dirs)
    sampler = FrameSampler(owner, mask, S, rng)
    if sampler.n_frames < S:
        raise InsufficientMeasurementsError(
            f"unknown-plane RANSAC: {sampler.n_frames} frames have a sampleable line candidate; at least {S} are needed")
    run = run_ransac(est, sampler, confidence=confidence, min_iterations=min_iterations,
                     max_iterations=max_iterations, batch_size=1, local_optimization=local_optimization)
    if run.hypotheses == 0:
        from planecal.unknown_plane.observability import ADVICE

        raise DegenerateConfigurationError(
            f"unknown-plane RANSAC: none of {run.iterations} samples of {S} frames determines a calibration for any "
            f"plane normal: the motion is degenerate (e.g. rotations that never change the plane's direction in the "
            f"probe's frame); {ADVICE}")
    cost, choice, err = (np.inf, None, None) if run.model is None else est.assign(run.model)
    if choice is None or (choice >= 0).sum() < S:
        raise CalibrationFailedError(
            f"unknown-plane RANSAC: no model explains {S} frames within {threshold_px} px after {run.iterations} "
            "samples; check that the frames image one flat plane and that the line candidates find it")
    cal, plane = run.model
    # map candidate indices back to per-frame candidate ranks, in the caller's frame order
    out_choice = np.full(len(frames), -1)
    out_err = np.full(len(frames), np.inf)
    for j, k in enumerate(keep):
        out_choice[k] = rank[choice[j]] if choice[j] >= 0 else -1
        out_err[k] = err[j]
    return PlaneRansacResult(cal, plane, out_choice, out_err, run.iterations, run.reached, cost)
