"""Levenberg-Marquardt refinement of a calibration (paper section 5.3).

Cost: the sum of squared orthogonal pixel distances of line points to the re-projected
plane lines. For a marker-frame plane ``(n, d)`` the image line is (docs/conventions.md, erratum to
eq. 16)

    l = (A, B, C) = (ax n.r1, ay n.r2, n.t + d),    r(p) = (A u + B v + C) / sqrt(A^2 + B^2).

Parameters: a left rotation increment ``delta`` (``R <- exp([delta]x) R``), ``t`` and
``(ax, ay)``. With ``g = sqrt(A^2 + B^2)``:

    dr/dA = u/g - r A/g^2,   dr/dB = v/g - r B/g^2,   dr/dC = 1/g,
    dA/ddelta = ax (r1 x n),  dB/ddelta = ay (r2 x n),  dC/dt = n,  dA/dax = n.r1,  dB/day = n.r2.

The covariance is ``sigma^2 (J^T J)^-1`` with ``sigma^2 = sum r^2 / (m - 8)``, mapped from the
increment to the rotation vector by the inverse left Jacobian of SO(3), so it is over
``(rotvec, t, ax, ay)`` as :meth:`Calibration.params` orders them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import DegenerateConfigurationError, InsufficientMeasurementsError
from planecal.estimation.line_moments import LineMoments, line_terms_at, total_blocks
from planecal.estimation.lm import lm_iteration
from planecal.geometry import cross, left_jacobian_inverse, matrix_to_rotvec, rotvec_to_matrix


@dataclass(frozen=True)
class RefineResult:
    """Outcome of :func:`refine`.

    Attributes
    ----------
    calibration : Calibration
    covariance : ndarray, shape (8, 8)
        Over ``(rotvec (rad), t (mm), ax, ay (mm/px))``.
    rms_px : float
        Root mean square orthogonal distance of the points to their lines.
    iterations : int
    converged : bool
    residuals : ndarray, shape (m,)
        Signed point-line distances at the solution, px, in input order.
    """

    calibration: Calibration
    covariance: np.ndarray
    rms_px: float
    iterations: int
    converged: bool
    residuals: np.ndarray

    @property
    def std(self) -> np.ndarray:
        """Standard deviations (8,) of ``(rotvec, t, ax, ay)``."""
        return np.sqrt(np.diag(self.covariance))


def stack_lines(planes, points):
    """Per point: the unit normal (m, 3) and offset (m,) of its line's plane, and the point (m, 2),
    px; unusable planes (non-finite, zero normal) and non-finite points left out."""
    planes = np.asarray(planes, dtype=float)
    if planes.ndim != 2 or planes.shape[1] != 4:
        raise ValueError(f"refine: planes must have shape (M, 4), got {planes.shape}")
    if len(points) != len(planes):
        raise ValueError(f"refine: {len(planes)} planes but {len(points)} point arrays")
    pts = [np.asarray(p, dtype=float).reshape(-1, 2) for p in points]
    nrm = np.array([np.linalg.norm(pl[:3]) for pl in planes])  # per plane, as each line divides by it
    usable = np.all(np.isfinite(planes), axis=1) & (nrm > 1e-12)
    if not usable.any():
        raise InsufficientMeasurementsError("refine: no measurements")
    keep = np.flatnonzero(usable)
    p = np.concatenate([pts[k] for k in keep])
    of = np.repeat(np.arange(len(keep)), [len(pts[k]) for k in keep])
    unit = planes[keep, :3] / nrm[keep, None]
    offset = planes[keep, 3] / nrm[keep]
    ok = np.all(np.isfinite(p), axis=1)
    return unit[of[ok]], offset[of[ok]], p[ok]


def residuals_and_jacobian(R, t, scale, n, d, p):
    """Point-line distances (m,) and their Jacobian (m, 8) over (delta, t, ax, ay).

    Parameters
    ----------
    R : (3, 3), t : (3,), scale : (2,)
        The current calibration.
    n : (m, 3), d : (m,)
        The plane of each point (marker frame, unit normals).
    p : (m, 2)
        The points, px.
    """
    ax, ay = scale
    r1, r2 = R[:, 0], R[:, 1]
    nr1 = n @ r1
    nr2 = n @ r2
    A = ax * nr1
    B = ay * nr2
    C = n @ t + d
    g2 = A * A + B * B
    g = np.sqrt(g2)
    r = (A * p[:, 0] + B * p[:, 1] + C) / g
    dA = p[:, 0] / g - r * A / g2
    dB = p[:, 1] / g - r * B / g2
    dC = 1.0 / g
    J = np.empty((len(r), 8))
    J[:, 0:3] = dA[:, None] * ax * cross(r1, n) + dB[:, None] * ay * cross(r2, n)
    J[:, 3:6] = dC[:, None] * n
    J[:, 6] = dA * nr1
    J[:, 7] = dB * nr2
    return r, J


def apply_step(R, t, scale, step):
    return rotvec_to_matrix(step[:3]) @ R, t + step[3:6], scale + step[6:8]


def normal_equations_singular(JtJ, rcond: float = 1e-12) -> bool:
    """Whether the normal equations ``JtJ`` (8, 8) leave a parameter combination undetermined
    (scale-aware: the eigenvalues of the correlation matrix, smallest below ``rcond`` x the
    largest)."""
    JtJ = np.asarray(JtJ, float)
    dsq = np.sqrt(np.maximum(np.diag(JtJ), 1e-300))
    ev = np.linalg.eigvalsh(JtJ / np.outer(dsq, dsq))
    return bool(not np.all(np.isfinite(ev)) or ev[0] < rcond * ev[-1])


def refine(
    calibration: Calibration,
    planes,
    points,
    *,
    max_iterations: int = 100,
    tolerance: float = 1e-12,
) -> RefineResult:
    """Refine a calibration by Levenberg-Marquardt on point-to-line distances.

    Parameters
    ----------
    calibration : Calibration
        Starting point (e.g. the best RANSAC hypothesis).
    planes : array_like, shape (M, 4)
        Marker-frame plane of each measurement.
    points : sequence of M arrays, shape (k_i, 2)
        Image points (px) on the detected line of each measurement, e.g. its two end
        points or the sub-pixel echo points of the segmentation. Non-finite points, and
        measurements whose plane is non-finite or has a zero normal, are left out.
    max_iterations : int
    tolerance : float
        Stop when the relative decrease of the cost is below this.

    Returns
    -------
    RefineResult

    Raises
    ------
    InsufficientMeasurementsError
        Fewer than 9 points in all (8 parameters and a residual variance to estimate).
    DegenerateConfigurationError
        The normal equations are singular: the measurements do not determine all 8
        parameters (e.g. all planes parallel, or a degenerate motion of section 4.3).
    """
    n, d, p = stack_lines(planes, points)
    m = len(p)
    if m < 9:
        raise InsufficientMeasurementsError(f"refine: {m} points; at least 9 are needed for 8 parameters and a residual variance")
    # the residuals are affine in each line's points: the cost, J^T r and J^T J come from the
    # lines' moments in O(lines) per evaluation, exactly (planecal.estimation.line_moments)
    lines = LineMoments.from_points(planes, points)
    R, t, s = calibration.rotation.copy(), calibration.translation.copy(), calibration.scale.copy()
    cost, g, JtJ = total_blocks(lines, line_terms_at(R, t, s, lines))
    lam = 1e-3
    converged = False
    it = 0
    for it in range(1, max_iterations + 1):

        def trial(step, R=R, t=t, s=s):
            R_n, t_n, s_n = apply_step(R, t, s, step)
            if np.any(s_n <= 0):
                return None
            cost_n, g_n, JtJ_n = total_blocks(lines, line_terms_at(R_n, t_n, s_n, lines))
            return (R_n, t_n, s_n, g_n, JtJ_n), cost_n

        new, cost, lam, rel = lm_iteration(JtJ, g, cost, lam, trial, diag_floor=1e-12, lam_floor=1e-12)
        improved = new is not None
        if improved:
            R, t, s, g, JtJ = new
        if not improved or rel < tolerance or cost == 0.0:
            converged = True
            break
    if normal_equations_singular(JtJ):
        raise DegenerateConfigurationError(
            "refine: the measurements do not determine all 8 calibration parameters "
            "(normal equations singular); vary the probe's rotation about all three axes "
            "and image different regions of the plane"
        )
    # the SO(3) retraction makes Gram-Schmidt drift negligible; re-orthonormalise anyway
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    sigma2 = cost / (m - 8)
    cov_local = sigma2 * np.linalg.inv(JtJ)
    rotvec = matrix_to_rotvec(R)
    T = np.eye(8)
    T[:3, :3] = left_jacobian_inverse(rotvec)
    cov = T @ cov_local @ T.T
    cal = Calibration(R, t, s)
    r, _ = residuals_and_jacobian(R, t, s, n, d, p)
    return RefineResult(cal, cov, float(np.sqrt(cost / m)), it, converged, r)
