"""One LO-RANSAC loop over a small estimator interface (PoseLib's generator / scorer / refiner split).

Every robust search of planecal runs :func:`run_ransac`: the known-plane calibration
(:func:`planecal.robust.ransac`, estimator :class:`planecal.estimation.ransac.MinimalSolverEstimator`),
the search for a competing model (:mod:`planecal.estimation.competing`, the same estimator on the
candidates the first model left unused) and the unknown-plane calibration
(:func:`planecal.unknown_plane.robust.ransac_unknown_plane`, estimator
:class:`planecal.unknown_plane.estimator.PlaneSearchEstimator`). The loop owns what they share:

- **sampling** (:class:`FrameSampler`): ``m`` distinct frames drawn uniformly among the frames
  holding a sampleable measurement, then one of that frame's sampleable measurements uniformly;
- **the stopping rule**: the probability that a sample is all-inlier under that sampling is
  exactly ``e_m(q_1..q_F) / C(F, m)`` (:func:`required_iterations`), ``q_f`` the share of frame
  f's sampleable measurements that are inliers of the best model; the loop stops after
  ``max(min_iterations, ceil(log(1 - confidence) / log(1 - P)))`` samples or at ``max_iterations``;
- **local optimisation** (LO-RANSAC, Chum, Matas & Kittler 2003) of every model that beats the
  best, and of at most :data:`PROMISING_LO_BUDGET` *promising* minimal models that do not but
  would explain more measurements than the best at the estimator's wide threshold. A refined
  model is kept only if the sampling could have drawn an all-inlier sample of it (its stopping
  rule is finite);
- **the degenerate bail-out**: after :data:`DEGENERATE_BAIL_OUT` samples without one scored
  hypothesis the loop gives up (the caller raises its own named error).

Demoted candidates are **masks, not weights**: a measurement is sampleable or not; one that is
not (a candidate the physics prior :mod:`planecal.measurements.prior` demoted as a back face or
reverberation) is never drawn into a minimal sample but still scored, so it can support a model
it did not seed. Each caller decides what is sampleable (the known-plane path: the prior; the
unknown-plane path: see its module). Why masks and not weights, and why a refined model must be
one the sampling could confirm, measured: docs/robust_estimation.md (``python
tools/robust_estimation.py mask-vs-weights``).

The interface an estimator implements (duck-typed, see :class:`Estimator`)::

    sample_size: int                         # measurements per minimal sample
    generate(samples (B, m) int) -> hyps     # the hypotheses of B samples (any container)
    score(hyps) -> cost (B, J), wide (B, J), n_scored
    hypothesis(hyps, k, j) -> model          # hypothesis j of sample k
    evaluate(model) -> inliers (N,) bool, cost
    refine(model, inliers, cost, best_inliers=None) -> model, inliers, cost   # local optimisation

``cost`` is the MSAC cost (inf for an invalid or bailed-out hypothesis), ``wide`` the number of
measurements it explains at the estimator's wide threshold, ``inliers`` a mask over the N
measurements the sampler draws from. For a promising model the loop passes the best model's
inliers as ``best_inliers``: a refinement that lands on them may stop early (it is turning the
model into the best one again; in the competing-model search of the default session that was
most local optimisations).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import ceil, comb
from typing import Any, Protocol

import numpy as np

# At most this many local optimisations of models that are not better than the best but would
# explain more measurements at the wide threshold (a noisy minimal model near the truth often
# scores worse than a wrong model until refined).
PROMISING_LO_BUDGET = 12
# When this many minimal samples in a row were all degenerate, refuse instead of drawing up to
# max_iterations: had even 0.1 % of the samples been usable, 5000 degenerate draws in a row
# would happen with probability 0.7 %, and data that poor is degenerate for practical purposes.
DEGENERATE_BAIL_OUT = 5000


def required_iterations(inlier_fraction_per_frame, confidence: float, sample_size: int = 4) -> float:
    """Samples needed to draw one all-inlier sample with probability ``confidence``.

    Parameters
    ----------
    inlier_fraction_per_frame : array_like, shape (F,)
        ``q_f``: the fraction of frame f's (sampleable) measurements that are inliers.
    confidence : float in (0, 1)
    sample_size : int
        Distinct frames per sample.

    Returns
    -------
    float
        ``ceil(log(1 - confidence) / log(1 - P))`` with ``P = e_m(q) / C(F, m)``; ``inf``
        when ``P = 0``, 1 when ``P = 1``.
    """
    q = np.asarray(inlier_fraction_per_frame, dtype=float)
    F = len(q)
    if F < sample_size:
        return np.inf
    e = [1.0] + [0.0] * sample_size  # elementary symmetric polynomials of q, e[k] over k frames
    for qf in q.tolist():  # Python floats: the same operations as numpy's, without its per-call cost
        for k in range(sample_size, 0, -1):
            e[k] = e[k] + e[k - 1] * qf
    P = e[sample_size] / comb(F, sample_size)
    if P <= 0:
        return np.inf
    if P >= 1:
        return 1.0
    return float(np.ceil(np.log(1.0 - confidence) / np.log1p(-P)))


class Estimator(Protocol):
    """What :func:`run_ransac` asks of an estimator (see the module docstring)."""

    sample_size: int

    def generate(self, samples: np.ndarray) -> Any: ...

    def score(self, hypotheses) -> tuple[np.ndarray, np.ndarray, int]: ...

    def hypothesis(self, hypotheses, k: int, j: int) -> Any: ...

    def evaluate(self, model) -> tuple[np.ndarray, float]: ...

    def refine(self, model, inliers: np.ndarray, cost: float, *,
               best_inliers: np.ndarray | None = None) -> tuple[Any, np.ndarray, float]: ...


class FrameSampler:
    """Minimal samples: ``sample_size`` distinct frames uniformly among the frames holding a
    sampleable measurement, then one of that frame's sampleable measurements uniformly.

    Parameters
    ----------
    frame_idx : ndarray of int, shape (N,)
        Dense frame id (0..F-1) of each measurement.
    sampleable : ndarray of bool, shape (N,)
        Measurements samples may draw.
    sample_size : int
    rng : numpy.random.Generator
    """

    def __init__(self, frame_idx, sampleable, sample_size: int, rng: np.random.Generator):
        frame_idx = np.asarray(frame_idx)
        n_all = int(frame_idx.max()) + 1 if len(frame_idx) else 0
        pool = np.flatnonzero(sampleable)
        fvals, fidx = np.unique(frame_idx[pool], return_inverse=True)
        self.frame_idx = frame_idx
        self.frame_of = np.full(n_all, -1)
        self.frame_of[fvals] = np.arange(len(fvals))
        self.n_frames = len(fvals)
        self.order = pool[np.argsort(fidx, kind="stable")]
        self.counts = np.bincount(fidx, minlength=self.n_frames)
        self.starts = np.concatenate([[0], np.cumsum(self.counts)[:-1]])
        self.m = int(sample_size)
        self.rng = rng

    def draw(self, B: int) -> np.ndarray:
        """(B, m) measurement indices."""
        keys = self.rng.random((B, self.n_frames))
        chosen = np.argpartition(keys, self.m - 1, axis=1)[:, :self.m]
        within = np.floor(self.rng.random((B, self.m)) * self.counts[chosen]).astype(int)
        return self.order[self.starts[chosen] + within]

    def inlier_fractions(self, inliers: np.ndarray) -> np.ndarray:
        """``q_f`` (F,): the share of each sampled frame's sampleable measurements in ``inliers``."""
        fi = self.frame_idx
        hit = inliers & (self.frame_of[fi] >= 0)
        hit = hit[self.order]
        return np.bincount(self.frame_of[fi[self.order]][hit], minlength=self.n_frames) / self.counts

    def required(self, inliers: np.ndarray, confidence: float) -> float:
        """Samples needed for the inlier set ``inliers`` (N,) under this sampling."""
        return required_iterations(self.inlier_fractions(inliers), confidence, self.m)


@dataclass(frozen=True)
class LoopResult:
    """Outcome of :func:`run_ransac`.

    Attributes
    ----------
    model : object or None
        The best model after local optimisation (None when no hypothesis was scored).
    inliers : ndarray (N,) bool or None
    cost : float
    iterations : int
        Minimal samples drawn.
    hypotheses : int
        Hypotheses scored.
    reached : bool
        The stopping rule's confidence was reached (``max_iterations`` did not end the loop first).
    refinements : int
        Local optimisations run.
    """

    model: Any
    inliers: np.ndarray | None
    cost: float
    iterations: int
    hypotheses: int
    reached: bool
    refinements: int


def run_ransac(estimator, sampler: FrameSampler, *, confidence: float, min_iterations: int, max_iterations: int,
               batch_size: int = 32, local_optimization: bool = True, initial=None) -> LoopResult:
    """The LO-RANSAC loop.

    Parameters
    ----------
    estimator : Estimator
    sampler : FrameSampler
        Or any object with ``draw(B) -> (B, m)`` and ``required(inliers, confidence)``.
    confidence : float in (0, 1)
    min_iterations, max_iterations : int
        Bounds on the samples drawn.
    batch_size : int
        Samples generated and scored together, at least (while the stopping rule asks for many
        more, up to 16 x this). It changes which random samples are drawn (the generator is
        consumed batch by batch), not their number or distribution, and the work done after the
        stopping sample.
    local_optimization : bool
        Refine improving and promising models with ``estimator.refine``.
    initial : (model, inliers, cost), optional
        A model to start from (the best so far, its stopping rule applied).

    Returns
    -------
    LoopResult
    """
    best, best_inl, best_cost = (None, None, np.inf) if initial is None else initial
    k_required = np.inf if best is None else sampler.required(best_inl, confidence)
    best_support = 0 if best is None else int(best_inl.sum())
    promising_left = PROMISING_LO_BUDGET
    iterations = hypotheses = refinements = 0
    while iterations < max_iterations:
        # larger batches once many samples are known to be needed: less per-batch overhead
        remaining = max(min_iterations, k_required) - iterations
        B = batch_size if not np.isfinite(remaining) else int(np.clip(remaining, batch_size, 16 * batch_size))
        B = int(min(B, max_iterations - iterations))
        hyps = estimator.generate(sampler.draw(B))
        hyp_cost, hyp_wide, n_scored = estimator.score(hyps)
        hypotheses += n_scored
        stop = False
        rows = np.arange(B)
        j_min, j_wide = np.argmin(hyp_cost, axis=1), np.argmax(hyp_wide, axis=1)
        c_min, w_max = hyp_cost[rows, j_min], hyp_wide[rows, j_wide]
        k = 0
        while k < B:
            # the samples before the next one that improves on the best model or is promising
            # only count: skip them at once (the same iterations, decisions and stop as one by one)
            act = c_min[k:] < best_cost
            if local_optimization and promising_left > 0:
                act |= w_max[k:] > best_support
            nxt = np.flatnonzero(act)
            k_act = k + int(nxt[0]) if len(nxt) else B
            target = max(min_iterations, k_required)
            if np.isfinite(target) and iterations + (k_act - k) >= target:
                iterations = max(iterations + 1, int(ceil(target)))
                stop = True
                break
            iterations += k_act - k
            if k_act == B:
                break
            k = k_act
            iterations += 1
            j, jw = int(j_min[k]), int(j_wide[k])
            # a minimal model is noisy: one that would explain more than the best model at the
            # wide threshold deserves local optimisation even if its own MSAC cost is worse
            # (else RANSAC can settle in a basin that drops a few frames)
            promising = local_optimization and hyp_wide[k, jw] > best_support and promising_left > 0
            if hyp_cost[k, j] < best_cost or promising:
                seen = None
                if not hyp_cost[k, j] < best_cost:
                    j, seen = jw, best_inl
                    promising_left -= 1
                model = estimator.hypothesis(hyps, k, j)
                inl, cost = estimator.evaluate(model)
                if local_optimization:
                    refined = estimator.refine(model, inl, cost, best_inliers=seen)
                    refinements += 1
                    # a refinement can walk to a model the sampling could never draw (all its
                    # inliers unsampleable: a surface model pulled onto the demoted back face);
                    # its stopping rule would never end, and the mask exists to keep it out
                    if refined[2] < cost and np.isfinite(sampler.required(refined[1], confidence)):
                        model, inl, cost = refined
                if cost < best_cost:
                    best_cost, best, best_inl = cost, model, inl
                    best_support = int(inl.sum())
                    k_required = sampler.required(inl, confidence)
            if iterations >= max(min_iterations, k_required):
                stop = True
                break
            k += 1
        if stop or (hypotheses == 0 and iterations >= DEGENERATE_BAIL_OUT):
            break
    reached = bool(iterations >= max(min_iterations, k_required))
    return LoopResult(best, best_inl, float(best_cost), iterations, hypotheses, reached, refinements)
