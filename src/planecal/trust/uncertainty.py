"""Misfit-aware uncertainty of a calibration: the delete-one-frame jackknife.

The covariance of :func:`planecal.refine.refine` is ``sigma^2 (J^T J)^-1`` over *points*: it
treats the ~400 echo points of a line as independent and the model as exact, so it only
measures the scatter of points about their lines. The error of a calibration comes from
what moves a whole line: tracking error, the echo's offset from the plane, the non-affine
speed-of-sound map. These act per frame, so the unit of resampling is the frame: refit the
calibration (LM, from the found calibration) on the inlier measurements minus one frame, for
every inlier frame, and take the jackknife variance

    C = (n - 1) / n * sum_i (theta_(i) - theta_bar)(theta_(i) - theta_bar)^T

over the local parameters (rotation increment, t, ax, ay). It includes the model misfit to
the extent that the misfit differs between frames; a bias common to all frames (a wrong
speed of sound, a wrong marker size) is not in it (the goodness-of-fit test of
:mod:`planecal.trust.fit` is for that). It does not include RANSAC choosing other
candidates (the inlier set is fixed).

With few frames the variance estimate itself is unreliable (``n - 1`` degrees of freedom at
most, fewer when the 8 parameters use up most of the constraints): see
:data:`planecal.trust.assess.MIN_REDUNDANCY`.
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import PlanecalError
from planecal.estimation.refine import apply_step, normal_equations_singular, refine, residuals_and_jacobian, stack_lines
from planecal.geometry import matrix_to_rotvec

#: Echo points kept per line in the refits (evenly spaced): the line's offset and direction,
#: which is all a line constrains, are kept; the refits cost ~1/10.
MAX_POINTS_PER_LINE = 40

#: LM iterations per refit: the refit starts at the all-frame solution, one frame away.
REFIT_ITERATIONS = 6


def _thin(points, k=MAX_POINTS_PER_LINE):
    p = np.asarray(points, float).reshape(-1, 2)
    if len(p) <= k:
        return p
    return p[np.linspace(0, len(p) - 1, k).round().astype(int)]


def local_difference(cal: Calibration, ref: Calibration) -> np.ndarray:
    """``cal - ref`` over (delta, t, ax, ay), ``delta`` the left increment ``R = exp([delta]x) R_ref``."""
    return np.concatenate([matrix_to_rotvec(cal.rotation @ ref.rotation.T), cal.translation - ref.translation,
                           cal.scale - ref.scale])


def _gauss_newton_replicates(cal: Calibration, planes, points, frames, ids, steps: int):
    """Replicates by Gauss-Newton from the all-frame solution, from per-frame normal-equation
    blocks: the first step needs no new Jacobian, ``delta_i = -(H - H_i)^-1 (g - g_i)``."""
    H_f, g_f, data = {}, {}, {}
    for fid in ids:
        sel = np.flatnonzero(frames == fid)
        n, d, p = stack_lines(planes[sel], [points[k] for k in sel])
        r, J = residuals_and_jacobian(cal.rotation, cal.translation, cal.scale, n, d, p)
        H_f[fid], g_f[fid], data[fid] = J.T @ J, J.T @ r, (n, d, p)
    H, g = sum(H_f.values()), sum(g_f.values())
    out = []
    for fid in ids:
        try:
            if normal_equations_singular(H - H_f[fid]):
                raise np.linalg.LinAlgError("singular without this frame")
            step = -np.linalg.solve(H - H_f[fid], g - g_f[fid])
            R, t, s = apply_step(cal.rotation, cal.translation, cal.scale, step)
            rest = [data[k] for k in ids if k != fid]
            n, d, p = (np.concatenate([x[i] for x in rest]) for i in range(3))
            for _ in range(steps - 1):
                r, J = residuals_and_jacobian(R, t, s, n, d, p)
                R, t, s = apply_step(R, t, s, -np.linalg.solve(J.T @ J, J.T @ r))
            out.append(local_difference(Calibration(R, t, s), cal) if np.all(s > 0) else None)
        except (np.linalg.LinAlgError, ValueError):
            out.append(None)
    return out


def jackknife(cal: Calibration, planes, points, frames, grid, *, refit: str = "gauss_newton", steps: int = 1) -> dict | None:
    """Delete-one-frame jackknife of the calibration.

    Parameters
    ----------
    cal : Calibration
        The calibration from all inlier measurements (the refits start there).
    planes : (K, 4)
        Marker-frame plane of each inlier measurement.
    points : list of K arrays (k_i, 2)
        The points the refinement fitted for each.
    frames : (K,)
        Frame id of each measurement.
    grid : (G, 2)
        Pixels at which the mapped-point error is reported.
    refit : {"gauss_newton", "lm"}
        ``gauss_newton``: ``steps`` Gauss-Newton iterations from the all-frame solution (the
        first from per-frame blocks of the normal equations, no new Jacobian); ``lm``: a full
        :func:`planecal.refine.refine` per replicate (``REFIT_ITERATIONS``). Both start one
        frame away from the solution, where Gauss-Newton converges quadratically; the test
        suite checks that they agree. With few frames (a replicate nearly exactly determined)
        they do not: :func:`planecal.trust.assess.assess` uses ``lm`` there.

    Returns
    -------
    dict or None
        ``method``, ``n_replicates``, ``n_failed``, ``failed_frames`` (the frames whose removal
        left the refit undetermined: essential frames), ``std`` (per parameter, keys ``rx .. ay``:
        rotation in rad about the marker axes, t in mm, scales in mm/px),
        ``point_error_mm`` (``p50``, ``p95``, ``max`` over the grid of the RMS std of the
        mapped point), ``point_std_mm`` (G,), ``cov_local`` (8, 8) list. None with fewer
        than 3 frames.
    """
    from planecal.trust.metric import point_std_mm

    frames = np.asarray(frames)
    ids = sorted(set(frames.tolist()))
    if len(ids) < 3:
        return None
    thin = [_thin(p) for p in points]
    planes = np.asarray(planes, float)
    deltas, failed = [], []
    if refit == "gauss_newton":
        for fid, dlt in zip(ids, _gauss_newton_replicates(cal, planes, thin, frames, ids, steps)):
            if dlt is None:
                failed.append(int(fid))  # leaving this frame out makes the problem degenerate: the frame is essential
            else:
                deltas.append(dlt)
    elif refit == "lm":
        for fid in ids:
            keep = np.flatnonzero(frames != fid)
            try:
                res = refine(cal, planes[keep], [thin[k] for k in keep], max_iterations=REFIT_ITERATIONS, tolerance=1e-10)
            except PlanecalError:
                failed.append(int(fid))
                continue
            deltas.append(local_difference(res.calibration, cal))
    else:
        raise ValueError(f"jackknife: refit must be 'gauss_newton' or 'lm', got {refit!r}")
    n = len(deltas)
    if n < 3:
        return None
    D = np.asarray(deltas)
    Dc = D - D.mean(0)
    cov = (n - 1) / n * (Dc.T @ Dc)
    pstd = point_std_mm(cal, cov, grid)
    names = ("rx", "ry", "rz", "tx", "ty", "tz", "ax", "ay")
    return {
        "method": f"jackknife over frames (delete one inlier frame, {refit} refit)",
        "n_replicates": n,
        "n_failed": len(failed),
        "failed_frames": failed,
        "std": {k: float(v) for k, v in zip(names, np.sqrt(np.diag(cov)))},
        "point_error_mm": {"p50": float(np.percentile(pstd, 50)), "p95": float(np.percentile(pstd, 95)),
                           "max": float(pstd.max())},
        "point_std_mm": pstd.tolist(),
        "cov_local": cov.tolist(),
    }
