"""RANSAC over plane-line candidates with the 4-frame minimal solver (paper section 5.2).

Every detected candidate line of every frame, right or wrong, is a measurement ``(plane,
segment)``. Hypotheses come from :func:`~planecal.solvers.solve_minimal_batch` on 4
measurements drawn from 4 distinct frames. A hypothesis re-projects each measurement's
plane into the image; the residual of eq. (17) is the sum of the squared orthogonal
distances of the segment's two end points to that line, and a measurement is an inlier
when both distances are at most ``threshold_px``.

Scoring is MSAC over **slots** ``(frame, plane)``: each slot costs the residual of the
measurement assigned to it, or ``2 threshold^2`` if none is. A slot takes at most one line
(several candidates of a frame compete for its plane) and a line at most one plane (in
multi-plane data a line is paired with each plane, but it images only one): each line
first keeps its best plane, then each slot its best remaining line.

Stopping: the probability that a sample is all-inlier is computed exactly for the sampling
actually used (4 distinct frames uniformly, then one measurement uniformly per frame),
``e_4(q_1..q_F) / C(F, 4)`` with ``q_f`` the inlier fraction of frame f and ``e_4`` the
elementary symmetric polynomial. When every frame has one measurement this is the
hypergeometric ``prod_j (I - j) / (N - j)`` of Schoenberger, Larsson & Pollefeys (2025),
not the Fischler-Bolles approximation ``(I / N)^4``, which undersamples small sets. RANSAC
stops after ``max(min_iterations, ceil(log(1 - confidence) / log(1 - P)))`` samples or at
``max_iterations``.

With more than 200 measurements, hypotheses first pass a bail-out test on a fixed random
subset of 48 (at least 2 within 3 T), in the spirit of Matas & Chum's T(d,d) test.

Local optimisation (LO-RANSAC, Chum, Matas & Kittler 2003): whenever the best score
improves (and for a few promising models), the model is refined by one Gauss-Newton step per
pass on the end points of its inliers at a threshold shrinking from 3 T to T, and kept if its
score improves (:meth:`MinimalSolverEstimator.refine`).

The module holds the known-plane estimator (:class:`MinimalSolverEstimator`: generate
hypotheses with the solver, score them, refine the best) and :func:`ransac`, which runs it in
the shared loop :func:`planecal.estimation.robust_loop.run_ransac` (sampling, the stopping
rule, when to refine, the degenerate bail-out). The solver and the sample size are arguments,
so that Algorithm 1 (known scale, 3 frames) runs in the same loop; ``sample_mask`` keeps
demoted candidates (:mod:`planecal.measurements.prior`) out of the samples but not out of the
score (why a mask and not sampling weights: :mod:`planecal.estimation.robust_loop`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import CalibrationFailedError, DegenerateConfigurationError, InsufficientMeasurementsError
from planecal.estimation import gauss_newton_kernel
from planecal.estimation.options import RansacOptions
from planecal.estimation.refine import apply_step, residuals_and_jacobian
from planecal.estimation.robust_loop import (
    DEGENERATE_BAIL_OUT,
    FrameSampler,
    required_iterations,
    run_ransac,
)
from planecal.estimation.scoring import Problem, Scorer, cal_arrays, check_inputs
from planecal.solvers import solve_minimal_batch
from planecal.solvers.batch import COMPILED as _SOLVER_COMPILED
from planecal.solvers.batch_kernel import load_deferred, load_or_defer

__all__ = ["DEGENERATE_BAIL_OUT", "MinimalSolverEstimator", "RansacResult", "assign_inliers", "default_solver", "ransac",
           "required_iterations"]

SAMPLE_SIZE = 4  # Algorithm 2
MIN_REFINE = 4  # measurements the 8-DOF refinement needs at least
LO_THRESHOLD_SCHEDULE = (3.0, 2.0, 1.5, 1.0, 1.0)
LO_STEPS = 1  # Gauss-Newton steps per pass of the local optimisation
# A pass whose inlier set is the previous pass's, after a step that moved no residual by more
# than this (px), would not move the model: it is skipped.
LO_CONVERGED_PX = 1e-6

#: Whether :func:`gauss_newton_step` is compiled by default (numba installed and
#: ``PLANECAL_COMPILED`` not "0").
GN_COMPILED = _SOLVER_COMPILED and gauss_newton_kernel.AVAILABLE
if GN_COMPILED:
    load_or_defer("local_optimisation", gauss_newton_kernel.load)
load_deferred()  # the last of the kernels' imports: those another process was compiling, now from its cache

# Bail-out test for large measurement sets (multi-plane data pairs every line with every
# plane, so most pairs are wrong and most hypotheses are garbage): a hypothesis is scored
# on all measurements only if at least PREEMPT_MIN_HITS of a fixed random subset of
# PREEMPT_SUBSET are within the wide LO threshold. With a 14 % pair inlier rate a model near
# the truth fails it with probability ~0.6 % (binomial), a random one passes rarely.
# Scored hypotheses the search keeps for the competing-model search (the most supported).
KEEP_HYPOTHESES = 256
PREEMPT_ABOVE = 200
PREEMPT_SUBSET = 48
PREEMPT_MIN_HITS = 2


@dataclass(frozen=True)
class RansacResult:
    """Outcome of :func:`ransac`.

    Attributes
    ----------
    calibration : Calibration
        The best model (after local optimisation).
    inliers : ndarray, shape (N,), bool
        Measurements assigned to a (frame, plane) slot as inliers.
    iterations : int
        Minimal samples drawn.
    score : float
        MSAC cost of the best model, px^2 (lower is better).
    errors_px : ndarray, shape (N,)
        Largest end-point distance of each measurement to its re-projected line, px.
    hypotheses : int
        Solver solutions scored.
    inlier_frames : ndarray
        Sorted frame ids holding at least one inlier.
    confident : bool
        Whether the stopping rule's confidence was reached (False when ``max_iterations``
        ended the search first).
    search : MinimalSolverEstimator or None
        The search's estimator: the measurement set it scored (``prob``) and the hypotheses it
        kept (``kept_hypotheses``), which the competing-model search reuses
        (:func:`planecal.estimation.competing.check_competing`).
    """

    calibration: Calibration
    inliers: np.ndarray
    iterations: int
    score: float
    errors_px: np.ndarray
    hypotheses: int
    inlier_frames: np.ndarray
    confident: bool = True
    search: MinimalSolverEstimator | None = field(default=None, compare=False, repr=False)


def gauss_newton_step(R, t, scale, n, d, p, compiled: bool | None = None):
    """One Gauss-Newton step of the point-line distances of
    :func:`planecal.estimation.refine.residuals_and_jacobian` (points p (m, 2) on planes n (m, 3),
    d (m,)).

    Returns the new ``(R, t, scale)`` and the largest change of a residual the linearisation
    predicts, px. Raises ``numpy.linalg.LinAlgError`` on singular normal equations.
    ``compiled``: the compiled step (:mod:`planecal.estimation.gauss_newton_kernel`, equal to
    rounding) or this array code, the reference (default: :data:`GN_COMPILED`).
    """
    if GN_COMPILED if compiled is None else compiled:
        return gauss_newton_kernel.step(R, t, scale, n, d, p)
    r, J = residuals_and_jacobian(R, t, scale, n, d, p)
    step = -np.linalg.solve(J.T @ J, J.T @ r)
    return (*apply_step(R, t, scale, step), float(np.max(np.abs(J @ step))))


def default_solver(planes, segments):
    """The default solver: Algorithm 2 on (K, 4) samples, complex pairs as their nearest real
    solution (looked up at call time, so that tests can substitute the module's solver)."""
    return solve_minimal_batch(planes, segments, on_complex="nearest")


# --- the estimator: generate, score, refine --------------------------------------------


class MinimalSolverEstimator:
    """The known-plane estimator of :func:`planecal.estimation.robust_loop.run_ransac`:
    hypotheses from a batch minimal solver, their MSAC scores over (frame, plane) slots, and
    local optimisation.

    Parameters
    ----------
    prob : Problem
        The measurement set (:func:`planecal.estimation.scoring.check_inputs`).
    threshold_px : float
    solver : callable
        ``solver(planes (K, m, 4), segments (K, m, 2, 2))`` as for :func:`ransac`.
    rng : numpy.random.Generator
        Draws the bail-out subset (more than :data:`PREEMPT_ABOVE` measurements).
    sample_size : int
    """

    def __init__(self, prob: Problem, threshold_px: float, solver, rng: np.random.Generator,
                 sample_size: int = SAMPLE_SIZE):
        self.prob = prob
        self._kept = []  # (R, t, scale, wide) of scored hypotheses explaining more than their sample
        self.T = float(threshold_px)
        self.solver = solver
        self.sample_size = int(sample_size)
        self.scorer = Scorer(prob.planes, prob.segments, prob.slot, prob.line, threshold_px)
        self.pre = None
        if len(prob.idx) > PREEMPT_ABOVE:
            sub = np.sort(rng.choice(len(prob.idx), PREEMPT_SUBSET, replace=False))
            self.pre = Scorer(prob.planes[sub], prob.segments[sub], prob.slot[sub], prob.line[sub], threshold_px)

    def generate(self, pick: np.ndarray):
        """Solutions of the (B, m) samples: rotation (B, J, 3, 3), translation (B, J, 3),
        scale (B, J, 2), valid (B, J)."""
        return self.solver(self.prob.planes[pick], self.prob.segments[pick])

    def score(self, sols):
        """MSAC cost (B, J) (inf where invalid or bailed out), slots filled at the wide LO
        threshold (B, J), and the number of hypotheses scored."""
        B, J = sols.valid.shape
        valid = sols.valid.reshape(-1)
        R = sols.rotation.reshape(-1, 3, 3)
        t = sols.translation.reshape(-1, 3)
        s = sols.scale.reshape(-1, 2)
        cost = np.full(B * J, np.inf)
        wide = np.zeros(B * J, int)
        n = 0
        wide_T = LO_THRESHOLD_SCHEDULE[0] * self.T
        if self.pre is not None and valid.any():
            # bail-out test on a fixed random subset before scoring on all measurements
            v_idx = np.flatnonzero(valid)
            passed = self.pre.hits(R[v_idx], t[v_idx], s[v_idx], wide_T) >= PREEMPT_MIN_HITS
            n += int(len(v_idx) - passed.sum())
            valid = np.zeros_like(valid)
            valid[v_idx[passed]] = True
        if valid.any():
            cost[valid], wide[valid] = self.scorer.score_and_support(R[valid], t[valid], s[valid], wide_T)
            n += int(valid.sum())
            self._keep(R, t, s, wide)
        return cost.reshape(B, J), wide.reshape(B, J), n

    def _keep(self, R, t, s, wide):
        sel = np.flatnonzero(wide > self.sample_size)
        if len(sel):
            self._kept.append((R[sel], t[sel], s[sel], wide[sel]))
            if sum(len(k[3]) for k in self._kept) > 4 * KEEP_HYPOTHESES:
                self._kept = [self.kept_hypotheses()]

    def kept_hypotheses(self):
        """Up to :data:`KEEP_HYPOTHESES` of the scored hypotheses that explain more slots at the
        wide threshold than their own sample, the most explaining first: rotation (K, 3, 3),
        translation (K, 3), scale (K, 2), wide support (K,)."""
        if not self._kept:
            return np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0, int)
        R, t, s, w = (np.concatenate(x) for x in zip(*self._kept))
        order = np.argsort(-w, kind="stable")[:KEEP_HYPOTHESES]
        return R[order], t[order], s[order], w[order]

    def hypothesis(self, sols, k: int, j: int) -> Calibration:
        """Solution j of sample k."""
        return Calibration(sols.rotation[k, j], sols.translation[k, j], sols.scale[k, j])

    def evaluate(self, cal: Calibration, T=None):
        """Inlier mask (over the usable set) and MSAC cost of one model at threshold T."""
        return self.scorer.assign_model(cal.rotation, cal.translation, cal.scale, T)

    def refine(self, cal, inl, cost, *, best_inliers=None):
        """Local optimisation (Chum, Matas & Kittler's LO-RANSAC) by Gauss-Newton steps on the
        end points of the inliers at a threshold shrinking from 3 T to T: the wider first passes
        let a model pulled off by a noisy minimal sample recover the inliers it lost. Each pass
        re-assigns the inliers and takes :data:`LO_STEPS` steps; the model is kept only if the
        MSAC cost at T falls. Bounded steps, not a full LM per pass (as PoseLib bounds its LO):
        the procedure's final refinement converges from the model found.

        ``best_inliers``: the best model's inliers, given for a promising model; its refinement
        stops when its first pass lands on that inlier set (it would become the best model again).
        """
        best = (cal, inl, cost)
        R, t, s = cal.rotation, cal.translation, cal.scale
        prev, moved = None, np.inf
        for mult in LO_THRESHOLD_SCHEDULE:
            cur_inl, _ = self.scorer.assign_model(R, t, s, mult * self.T)
            if cur_inl.sum() < MIN_REFINE:
                break
            if moved < LO_CONVERGED_PX and np.array_equal(cur_inl, prev):
                continue
            prev = cur_inl
            pl = self.prob.planes[cur_inl]
            n, d = np.repeat(pl[:, :3], 2, axis=0), np.repeat(pl[:, 3], 2)
            p = self.prob.segments[cur_inl].reshape(-1, 2)
            try:
                for _ in range(LO_STEPS):
                    R, t, s, moved = gauss_newton_step(R, t, s, n, d, p)
            except np.linalg.LinAlgError:  # singular normal equations: the model stays
                break
            if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t)) and np.all(s > 0)):
                break  # a step to non-finite values or a non-positive scale
            new_inl, new_cost = self.scorer.assign_model(R, t, s)
            if new_cost < best[2]:
                best = ((R, t, s), new_inl, new_cost)
            if best_inliers is not None and np.array_equal(new_inl, best_inliers):
                break
            best_inliers = None  # only the first pass is checked
        if best[0] is cal:
            return best
        return Calibration(*best[0]), best[1], best[2]


# --- the loop -----------------------------------------------------------------------------


def ransac(
    planes,
    segments,
    threshold_px: float | None = None,
    seed: int | None = None,
    *,
    frames=None,
    line_ids=None,
    plane_ids=None,
    sample_mask=None,
    options: RansacOptions | None = None,
    min_support: int | None = None,
    solver=None,
    sample_size: int = SAMPLE_SIZE,
) -> RansacResult:
    """Robust calibration from all candidate plane-line measurements.

    Parameters
    ----------
    planes : array_like, shape (N, 4)
        Marker-frame plane of each measurement. N >= 4.
    segments : array_like, shape (N, 2, 2)
        Candidate segment end points, px.
    threshold_px : float, optional
        Largest orthogonal distance (px) of an inlier's end points to its re-projected line
        (default: ``options.threshold_px``).
    seed : int, optional
        Seed of the sampler (``numpy.random.default_rng``; default ``options.seed``); same
        inputs and seed, same result.
    frames : array_like of int, shape (N,), optional
        Frame id of each measurement. Samples use distinct frames; candidates of one
        frame compete for its plane. Default: each measurement is its own frame.
    line_ids, plane_ids : array_like of int, shape (N,), optional
        Identity of the physical line and plane of each measurement within its frame.
        Default: measurements of a frame with identical segments (planes) share them.
    sample_mask : array_like of bool, shape (N,), optional
        Measurements that minimal samples may draw (default: all). The others are still
        scored and can be inliers: a demoted candidate cannot seed a model but can support
        one.
    options : planecal.estimation.options.RansacOptions, optional
        Confidence, iteration bounds, batch size, local optimisation (default: the
        configuration schema's defaults). ``threshold_px`` and ``seed`` override its own.
    min_support : int, optional
        Distinct inlier frames the final model needs (default ``sample_size + 1``). A minimal
        sample fits its own frames exactly, so the default asks for at least one frame of
        support beyond it; with only ``sample_size`` frames there is none to ask for, and the
        result is the better of the minimal solutions, reported with ``confident = False``.
    solver : callable, optional
        Batch minimal solver ``solver(planes (K, m, 4), segments (K, m, 2, 2))`` returning
        an object with ``rotation`` (K, J, 3, 3), ``translation`` (K, J, 3), ``scale`` (K, J, 2)
        and ``valid`` (K, J), like :func:`~planecal.solvers.solve_minimal_batch` (the
        default, with complex pairs replaced by their nearest real solution).
    sample_size : int
        Measurements (from distinct frames) per minimal sample: 4 for Algorithm 2.

    Returns
    -------
    RansacResult

    Raises
    ------
    InsufficientMeasurementsError
        Fewer than ``sample_size`` usable measurements or distinct frames.
    DegenerateConfigurationError
        Every minimal sample was degenerate (section 4.3 of the paper).
    CalibrationFailedError
        No hypothesis has inliers in at least ``min_support`` distinct frames.
    """
    o = options if options is not None else RansacOptions()
    threshold_px = o.threshold_px if threshold_px is None else float(threshold_px)
    seed = o.seed if seed is None else int(seed)
    prob = check_inputs(planes, segments, threshold_px, o.confidence, frames, line_ids, plane_ids, sample_mask,
                         sample_size)
    N, F, frame_idx = prob.n_input, prob.n_frames, prob.frame_idx
    min_support = sample_size + 1 if min_support is None else int(min_support)
    rng = np.random.default_rng(seed)
    est = MinimalSolverEstimator(prob, threshold_px, default_solver if solver is None else solver, rng, sample_size)
    sampler = FrameSampler(prob.frame_idx, prob.sampleable, sample_size, rng)
    if sampler.n_frames < sample_size:
        raise InsufficientMeasurementsError(
            f"ransac: sampleable measurements come from {sampler.n_frames} distinct frames; "
            f"at least {sample_size} are needed"
        )
    run = run_ransac(est, sampler, confidence=o.confidence, min_iterations=o.min_iterations,
                     max_iterations=o.max_iterations, batch_size=o.batch_size, local_optimization=o.local_optimization)
    best, best_inl, best_cost, iterations, hypotheses = run.model, run.inliers, run.cost, run.iterations, run.hypotheses

    if hypotheses == 0:
        raise DegenerateConfigurationError(
            f"ransac: all {iterations} minimal samples were degenerate ({N} measurements from {F} frames): "
            "the motion does not determine the calibration (e.g. all image lines parallel, all planes "
            "rotated about one axis, or all through one point); vary the probe's rotation about all three "
            "axes and image different regions of the plane"
        )
    n_support = 0 if best is None else len(np.unique(frame_idx[best_inl]))
    if n_support < min(min_support, F):
        raise CalibrationFailedError(
            f"ransac: no hypothesis is supported by at least {min_support} frames within {threshold_px} px "
            f"(best: {n_support}) after {iterations} samples ({N} measurements from {F} frames); "
            "check the plane poses, the line detections and the threshold"
        )
    return _result(prob, est, best, best_inl, best_cost, iterations, hypotheses, run.reached and F > sample_size)


def _result(prob: Problem, est: MinimalSolverEstimator, best, best_inl, best_cost, iterations, hypotheses, confident):
    """The RansacResult, with masks and errors over the caller's N measurements."""
    _, e = est.scorer.errors(*cal_arrays(best))
    inliers = np.zeros(prob.n_input, bool)
    inliers[prob.idx] = best_inl
    errors_px = np.full(prob.n_input, np.inf)
    errors_px[prob.idx] = e[0]
    return RansacResult(
        calibration=best,
        inliers=inliers,
        iterations=iterations,
        score=float(best_cost),
        errors_px=errors_px,
        hypotheses=hypotheses,
        inlier_frames=np.unique(prob.frames[best_inl]),
        confident=confident,
        search=est,
    )


def assign_inliers(calibration: Calibration, planes, segments, threshold_px: float, *, frames=None,
                   line_ids=None, plane_ids=None):
    """Inliers and MSAC cost of a given model with :func:`ransac`'s slot assignment.

    Same measurement arguments as :func:`ransac`. Returns ``(inliers (N,) bool, cost px^2)``,
    so that two models can be compared on one measurement set.
    """
    prob = check_inputs(planes, segments, threshold_px, 0.5, frames, line_ids, plane_ids, None, 1)
    scorer = Scorer(prob.planes, prob.segments, prob.slot, prob.line, threshold_px)
    inl, cost = scorer.assign_model(calibration.rotation, calibration.translation, calibration.scale)
    inliers = np.zeros(prob.n_input, bool)
    inliers[prob.idx] = inl
    return inliers, cost
