"""Misfit-aware uncertainty of a calibration: the delete-one-frame jackknife.

The covariance of :func:`planecal.refine.refine` is ``sigma^2 (J^T J)^-1`` over *points*: it
treats the ~400 echo points of a line as independent and the model as exact, so it only
measures the scatter of points about their lines. The error of a calibration comes from
what moves a whole line: tracking error, the echo's offset from the plane, the non-affine
speed-of-sound map. These act per frame, so the unit of resampling is the frame: refit the
calibration on the inlier measurements minus one frame, for every inlier frame, and take the
jackknife variance

    C = (n - 1) / n * sum_i (theta_(i) - theta_bar)(theta_(i) - theta_bar)^T

over the local parameters (rotation increment, t, ax, ay). It includes the model misfit to
the extent that the misfit differs between frames; a bias common to all frames (a wrong
speed of sound, a wrong marker size) is not in it (the goodness-of-fit test of
:mod:`planecal.trust.fit` is for that). It does not include RANSAC choosing other
candidates (the inlier set is fixed).

**The refits.** Each replicate starts one frame away from the all-frame solution ``theta``. The
default (``refit="one_step"``) takes one Gauss-Newton step from ``theta`` with the all-frame
normal equations minus the deleted frame's block, ``delta_i = -(H - H_i)^-1 (g - g_i)``, from
per-frame blocks computed once (:mod:`planecal.estimation.line_moments`): no Jacobian per replicate.
A replicate whose step is not to be trusted is refitted by LM instead (:func:`one_step_untrusted`):
the deleted frame carried most of the information along some direction (the reduced system is
ill-conditioned relative to the full one), or the step is large (the linearisation's error grows
with it). On simulated sessions of 6-30 frames the result agrees with LM refits of every replicate
to 2 % in the mapped-point std (tests/test_diagnostics.py states and checks the tolerance).

With few frames the variance estimate itself is unreliable (``n - 1`` degrees of freedom at
most, fewer when the 8 parameters use up most of the constraints): see
:data:`planecal.trust.assess.MIN_REDUNDANCY`.
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import DegenerateConfigurationError, InsufficientMeasurementsError, PlanecalError
from planecal.estimation.line_moments import LineMoments, line_blocks, line_terms, line_terms_at, thin, total_blocks
from planecal.estimation.lm import lm_iteration
from planecal.estimation.refine import apply_step, normal_equations_singular, refine
from planecal.geometry import matrix_to_rotvec
from planecal.trust.metric import point_std_mm

#: Echo points kept per line (evenly spaced) in the replicates: the line's offset and direction,
#: which is all a line constrains, are kept, and an LM refit costs ~1/10.
MAX_POINTS_PER_LINE = 40

#: LM iterations per refit: the refit starts at the all-frame solution, one frame away.
REFIT_ITERATIONS = 6

#: A one-step replicate is refitted by LM when the deleted frame leaves less than this share of
#: the all-frame information along some direction (smallest eigenvalue of ``H^-1/2 (H - H_i) H^-1/2``)...
MIN_RETAINED_INFORMATION = 0.3

#: ...or when its step is larger than this: rotation (rad) plus the largest relative scale change.
#: The one-step's relative error is of the order of this size (measured: median 1x, up to ~10x).
MAX_STEP = 0.01

#: The ``refit`` methods of :func:`jackknife`.
REFITS = ("one_step", "gauss_newton", "lm")


def local_difference(cal: Calibration, ref: Calibration) -> np.ndarray:
    """``cal - ref`` over (delta, t, ax, ay), ``delta`` the left increment ``R = exp([delta]x) R_ref``."""
    return np.concatenate([matrix_to_rotvec(cal.rotation @ ref.rotation.T), cal.translation - ref.translation,
                           cal.scale - ref.scale])


def singular_stack(H, rcond: float = 1e-12) -> np.ndarray:
    """:func:`planecal.estimation.refine.normal_equations_singular` of each matrix of a stack
    (F, 8, 8) at once: the scale-aware eigenvalue test, (F,) bool."""
    H = np.asarray(H, float)
    dsq = np.sqrt(np.maximum(np.diagonal(H, axis1=1, axis2=2), 1e-300))
    with np.errstate(invalid="ignore", over="ignore"):
        C = H / (dsq[:, :, None] * dsq[:, None, :])
    out = ~np.all(np.isfinite(C), axis=(1, 2))
    if (~out).any():
        ev = np.linalg.eigvalsh(C[~out])
        out[~out] = ~np.all(np.isfinite(ev), axis=1) | (ev[:, 0] < rcond * ev[:, -1])
    return out


def frame_blocks(cal: Calibration, lm: LineMoments, frames, ids):
    """Normal-equation blocks of each frame at ``cal``: ``H_f = sum J^T J`` (F, 8, 8) and
    ``g_f = sum J^T r`` (F, 8) over the frame's lines, ``frames`` (L,) the frame of each line of
    ``lm`` and ``ids`` (F,) the frames."""
    _, g_l, H_l = line_blocks(lm, line_terms(cal, lm))
    pos = np.searchsorted(ids, frames)
    H_f = np.zeros((len(ids), 8, 8))
    g_f = np.zeros((len(ids), 8))
    np.add.at(H_f, pos, H_l)
    np.add.at(g_f, pos, g_l)
    return H_f, g_f


def one_step_replicates(cal: Calibration, H_f, g_f):
    """One Gauss-Newton step per deleted frame from the all-frame blocks.

    Returns
    -------
    steps : (F, 8)
        ``-(H - H_i)^-1 (g - g_i)`` over (delta, t, ax, ay) (NaN where singular).
    singular : (F,) bool
        The reduced normal equations leave a combination undetermined (the frame is essential).
    untrusted : (F,) bool
        :func:`one_step_untrusted`.
    """
    H, g = H_f.sum(0), g_f.sum(0)
    Hr, gr = H[None] - H_f, g[None] - g_f
    singular = singular_stack(Hr)
    steps = np.full(gr.shape, np.nan)
    ok = ~singular
    if ok.any():
        steps[ok] = -np.linalg.solve(Hr[ok], gr[ok][..., None])[..., 0]
    untrusted = one_step_untrusted(cal, H, Hr, steps) & ok
    return steps, singular, untrusted


def one_step_untrusted(cal: Calibration, H, Hr, steps) -> np.ndarray:
    """Replicates (F,) whose one step is not to be trusted: the reduced normal equations ``Hr``
    (F, 8, 8) keep less than :data:`MIN_RETAINED_INFORMATION` of ``H`` along some direction, the
    step is larger than :data:`MAX_STEP` (rotation in rad plus the largest relative scale change),
    or it makes a scale non-positive."""
    size = np.linalg.norm(steps[:, :3], axis=1) + np.max(np.abs(steps[:, 6:8]) / cal.scale, axis=1)
    bad = ~(size <= MAX_STEP) | np.any(cal.scale + steps[:, 6:8] <= 0, axis=1)
    try:
        Li = np.linalg.inv(np.linalg.cholesky(H))
    except np.linalg.LinAlgError:
        return np.ones(len(Hr), bool)
    fin = np.all(np.isfinite(Hr), axis=(1, 2))
    retained = np.zeros(len(Hr))
    if fin.any():
        retained[fin] = np.linalg.eigvalsh(Li[None] @ Hr[fin] @ Li.T[None])[:, 0]
    return bad | (retained < MIN_RETAINED_INFORMATION)


def refit_lines(cal: Calibration, lm: LineMoments, *, max_iterations: int = REFIT_ITERATIONS,
                tolerance: float = 1e-10) -> np.ndarray:
    """The LM refit of :func:`planecal.refine.refine` on the lines' moments: the same cost, the
    same steps and damping (:func:`planecal.estimation.lm.lm_iteration`), in O(lines) per
    iteration instead of O(points). Returns the refit's difference from ``cal`` (8,) over
    (delta, t, ax, ay).

    Raises
    ------
    InsufficientMeasurementsError, DegenerateConfigurationError
        As :func:`planecal.refine.refine`: fewer than 9 points, or singular normal equations at
        the end.
    """
    if lm.n_points < 9:
        raise InsufficientMeasurementsError(f"refine: {lm.n_points} points; at least 9 are needed")

    def evaluate(R, t, s):
        c, g, H = total_blocks(lm, line_terms_at(R, t, s, lm))
        return g, H, c

    R, t, s = cal.rotation, cal.translation, cal.scale
    g, JtJ, cost = evaluate(R, t, s)
    lam = 1e-3
    for _ in range(max_iterations):
        def trial(step, R=R, t=t, s=s):
            R_n, t_n, s_n = apply_step(R, t, s, step)
            if np.any(s_n <= 0):
                return None
            g_n, H_n, c_n = evaluate(R_n, t_n, s_n)
            return (R_n, t_n, s_n, g_n, H_n), c_n

        new, cost, lam, rel = lm_iteration(JtJ, g, cost, lam, trial, diag_floor=1e-12, lam_floor=1e-12)
        if new is not None:
            R, t, s, g, JtJ = new
        if new is None or rel < tolerance or cost == 0.0:
            break
    if normal_equations_singular(JtJ):
        raise DegenerateConfigurationError("refit: normal equations singular")
    U, _, Vt = np.linalg.svd(R)
    return np.concatenate([matrix_to_rotvec((U @ Vt) @ cal.rotation.T), t - cal.translation, s - cal.scale])


def jackknife(cal: Calibration, planes, points, frames, grid, *, refit: str = "one_step") -> dict | None:
    """Delete-one-frame jackknife of the calibration.

    Parameters
    ----------
    cal : Calibration
        The calibration from all inlier measurements (the replicates start there).
    planes : (K, 4)
        Marker-frame plane of each inlier measurement.
    points : list of K arrays (k_i, 2)
        The points the refinement fitted for each (at most :data:`MAX_POINTS_PER_LINE` per line
        are used, evenly spaced).
    frames : (K,)
        Frame id of each measurement.
    grid : (G, 2)
        Pixels at which the mapped-point error is reported.
    refit : {"one_step", "gauss_newton", "lm"}
        ``one_step``: one Gauss-Newton step per replicate from the per-frame blocks, and an LM
        refit for the replicates :func:`one_step_untrusted` names; ``gauss_newton``: the step
        for every replicate (no refit; the reference the checks compare against); ``lm``: a full
        :func:`planecal.refine.refine` per replicate (``REFIT_ITERATIONS``).

    Returns
    -------
    dict or None
        ``method``, ``n_replicates``, ``n_failed``, ``failed_frames`` (the frames whose removal
        left the refit undetermined: essential frames), ``n_refit`` (replicates refitted by LM),
        ``std`` (per parameter, keys ``rx .. ay``: rotation in rad about the marker axes, t in
        mm, scales in mm/px), ``point_error_mm`` (``p50``, ``p95``, ``max`` over the grid of the
        RMS std of the mapped point), ``point_std_mm`` (G,), ``cov_local`` (8, 8) list. None
        with fewer than 3 frames.
    """
    if refit not in REFITS:
        raise ValueError(f"jackknife: refit must be one of {', '.join(map(repr, REFITS))}, got {refit!r}")
    frames = np.asarray(frames)
    ids = np.array(sorted(set(frames.tolist())))
    if len(ids) < 3:
        return None
    planes = np.asarray(planes, float).reshape(-1, 4)
    if refit == "lm":
        points = [thin(p, MAX_POINTS_PER_LINE) for p in points]
        steps, singular, untrusted = np.full((len(ids), 8), np.nan), np.zeros(len(ids), bool), np.ones(len(ids), bool)
    else:
        lm = LineMoments.from_points(planes, points, max_points=MAX_POINTS_PER_LINE)
        line_frames = frames[lm.index]
        H_f, g_f = frame_blocks(cal, lm, line_frames, ids)
        steps, singular, untrusted = one_step_replicates(cal, H_f, g_f)
        if refit == "gauss_newton":
            # the plain step everywhere; a non-positive scale makes the replicate unusable
            singular |= np.any(cal.scale + steps[:, 6:8] <= 0, axis=1)
            untrusted[:] = False
    deltas, failed = [], []
    for i, fid in enumerate(ids.tolist()):
        if singular[i]:
            failed.append(int(fid))  # leaving this frame out makes the problem degenerate: the frame is essential
            continue
        if not untrusted[i]:
            deltas.append(steps[i])  # R = exp([delta]x) R_cal: the step is the replicate's difference itself
            continue
        try:
            if refit == "lm":
                keep = np.flatnonzero(frames != fid)
                res = refine(cal, planes[keep], [points[k] for k in keep], max_iterations=REFIT_ITERATIONS,
                             tolerance=1e-10)
                deltas.append(local_difference(res.calibration, cal))
            else:
                deltas.append(refit_lines(cal, lm.subset(line_frames != fid)))
        except PlanecalError:
            failed.append(int(fid))
    n = len(deltas)
    if n < 3:
        return None
    D = np.asarray(deltas)
    Dc = D - D.mean(0)
    cov = (n - 1) / n * (Dc.T @ Dc)
    pstd = point_std_mm(cal, cov, grid)
    names = ("rx", "ry", "rz", "tx", "ty", "tz", "ax", "ay")
    n_refit = int(np.sum(untrusted & ~singular))
    how = {"one_step": f"one-step refit, {n_refit} of {len(ids)} by LM", "gauss_newton": "one-step refit",
           "lm": "lm refit"}[refit]
    return {
        "method": f"jackknife over frames (delete one inlier frame, {how})",
        "n_replicates": n,
        "n_failed": len(failed),
        "failed_frames": failed,
        "n_refit": n_refit,
        "std": {k: float(v) for k, v in zip(names, np.sqrt(np.diag(cov)))},
        "point_error_mm": {"p50": float(np.percentile(pstd, 50)), "p95": float(np.percentile(pstd, 95)),
                           "max": float(pstd.max())},
        "point_std_mm": pstd.tolist(),
        "cov_local": cov.tolist(),
    }
