"""Levenberg-Marquardt refinement of calibration and plane together (11 parameters).

Residuals are the orthogonal pixel distances of line points to the image line of the plane
(:func:`planecal.unknown_plane.model.image_lines`), as in :mod:`planecal.estimation.refine`, with the
plane now a parameter. With the per-point marker-frame plane ``n_i = R_i^T n``,
``d_i = n.p_i + d`` the first 8 Jacobian columns are those of
:func:`planecal.estimation.refine.residuals_and_jacobian`; the plane's are, with ``dr/dA, dr/dB, dr/dC``
of that module,

    dr/dn = dr/dA ax R_i r1 + dr/dB ay R_i r2 + dr/dC (R_i t + p_i),    dr/dd = dr/dC,

and the normal moves on its tangent plane, ``n <- normalise(n + E delta)`` with ``E`` from
:func:`planecal.unknown_plane.model.tangent_basis` (the two plane-tilt parameters, rad).

The covariance is ``sigma^2 (J^T J)^-1`` with ``sigma^2 = sum r^2 / (m - 11)``, over
``(rotvec, t, ax, ay, tilt_1, tilt_2, d)``; the tilts are about the basis ``E`` reported
with the result.

A point's residual is affine in the point, so the cost, ``J^T r`` and ``J^T J`` come from each
line's moments (:mod:`planecal.estimation.line_moments`) in O(lines) per evaluation;
:func:`residuals_jacobian` (per point) is the reference they are checked against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import InsufficientMeasurementsError
from planecal.estimation.line_moments import LineMoments, line_terms_at, total_blocks
from planecal.estimation.lm import lm_iteration
from planecal.estimation.refine import residuals_and_jacobian
from planecal.geometry import left_jacobian_inverse, matrix_to_rotvec, rotvec_to_matrix
from planecal.unknown_plane.model import tangent_basis, unit_plane

N_PARAMS = 11


@dataclass(frozen=True)
class PlaneRefineResult:
    """Outcome of :func:`refine_unknown_plane`.

    Attributes
    ----------
    calibration : Calibration
    plane : ndarray (4,)
        ``(n, d)`` in the reference frame, ``|n| = 1``, ``d <= 0``.
    covariance : ndarray (11, 11)
        Over ``(rotvec (rad), t (mm), ax, ay (mm/px), tilt_1, tilt_2 (rad), d (mm))``.
    tilt_basis : ndarray (3, 2)
        The directions ``E`` in which the two tilts move the normal.
    information : ndarray (11, 11)
        ``J^T J`` at the solution over the local increments (rotation increment instead of
        the rotation vector), px^-2 units, for the observability analysis.
    rms_px : float
    residuals : ndarray (m,)
    iterations : int
    converged : bool
    """

    calibration: Calibration
    plane: np.ndarray
    covariance: np.ndarray
    tilt_basis: np.ndarray
    information: np.ndarray
    rms_px: float
    residuals: np.ndarray
    iterations: int
    converged: bool

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.covariance), 0, None))


def stack_points(poses, points, *, with_owner: bool = False):
    """Per-point poses (m, 4, 4) and points (m, 2) from per-measurement poses and point arrays
    (non-finite points left out); with ``with_owner`` also each point's measurement index (m,)."""
    arrays = [np.asarray(pts, float).reshape(-1, 2) for pts in points]
    if not arrays:
        raise InsufficientMeasurementsError("unknown-plane refinement: no measurements")
    U = np.concatenate(arrays)
    K = np.repeat(np.arange(len(arrays)), [len(a) for a in arrays])
    ok = np.isfinite(U).all(axis=1)
    U, K = U[ok], K[ok]
    P = np.asarray(poses, float).reshape(-1, 4, 4)[K]
    return (P, U, K) if with_owner else (P, U)


def line_moments(poses, points):
    """The measurements' point moments and poses: ``(LineMoments, R_i (L, 3, 3), p_i (L, 3))``
    over the L measurements with a finite point (``LineMoments.index`` says which; its planes
    are unused: the unknown plane's move with the estimate, :func:`plane_terms`)."""
    lm = LineMoments.from_points(np.tile([0.0, 0.0, 1.0, 0.0], (len(points), 1)), points)
    T = np.asarray(poses, float).reshape(-1, 4, 4)[lm.index]
    return lm, T[:, :3, :3], T[:, :3, 3]


def plane_terms(state, lm: LineMoments, Ri, pi):
    """The lines' residual terms and their gradients over the 11 parameters (``grads`` (L, 3, 11))
    at ``state = (R, t, scale, n, d)``, as :func:`residuals_jacobian` per point."""
    R, t, s, n, d = state
    n_m = np.einsum("lji,j->li", Ri, n)
    d_m = pi @ n + d
    E = tangent_basis(n)
    extra = np.zeros((len(n_m), 3, 3))
    extra[:, 0, :2] = s[0] * (Ri @ R[:, 0]) @ E
    extra[:, 1, :2] = s[1] * (Ri @ R[:, 1]) @ E
    extra[:, 2, :2] = (Ri @ t + pi) @ E
    extra[:, 2, 2] = 1.0
    return line_terms_at(R, t, s, lm, planes=(n_m, d_m), extra=extra)


def residuals_jacobian(R, t, s, n, d, poses, uv):
    """Residuals (m,) and Jacobian (m, 11) over (delta_R, t, ax, ay, tilt_1, tilt_2, d)."""
    Ri, pi = poses[:, :3, :3], poses[:, :3, 3]
    n_m = np.einsum("mji,j->mi", Ri, n)
    d_m = pi @ n + d
    r, J8 = residuals_and_jacobian(R, t, s, n_m, d_m, uv)
    ax, ay = s
    A = ax * (n_m @ R[:, 0])
    B = ay * (n_m @ R[:, 1])
    g2 = A * A + B * B
    g = np.sqrt(g2)
    cA = uv[:, 0] / g - r * A / g2
    cB = uv[:, 1] / g - r * B / g2
    cC = 1.0 / g
    Rr1 = Ri @ R[:, 0]
    Rr2 = Ri @ R[:, 1]
    Rt = Ri @ t + pi
    dn = (cA * ax)[:, None] * Rr1 + (cB * ay)[:, None] * Rr2 + cC[:, None] * Rt
    E = tangent_basis(n)
    J = np.empty((len(r), N_PARAMS))
    J[:, :8] = J8
    J[:, 8:10] = dn @ E
    J[:, 10] = cC
    return r, J


def _apply(state, step):
    R, t, s, n, d = state
    E = tangent_basis(n)
    n2 = n + E @ step[8:10]
    n2 /= np.linalg.norm(n2)
    return rotvec_to_matrix(step[:3]) @ R, t + step[3:6], s + step[6:8], n2, d + step[10]


def best_offsets(state, lm: LineMoments, Ri, pi):
    """``state`` with ``t`` and ``d`` replaced by their least-squares optimum for the rest.

    The residual is linear in ``(t, d)`` (they enter only ``C``; ``A, B`` and ``g`` do not
    depend on them), so for fixed rotation, scales and normal the optimum is a 4-unknown
    linear fit. Projecting onto it after every step keeps LM out of the long valley along
    which ``t`` (in the marker frame) trades against ``d`` (in the reference frame) when the
    rotations are small (variable projection, Golub & Pereyra 1973, in its simplest form).
    A line's rows of that fit share their coefficients ``(n_i, 1) / g``, so its points enter
    through their centroid with weight ``k`` (the same least-squares solution).
    """
    R, t, s, n, d = state
    n_m = np.einsum("lji,j->li", Ri, n)
    A = s[0] * (n_m @ R[:, 0])
    B = s[1] * (n_m @ R[:, 1])
    w = np.sqrt(lm.k) / np.hypot(A, B)
    M = np.column_stack([n_m, np.ones(len(n_m))]) * w[:, None]
    y = -(A * lm.centre[:, 0] + B * lm.centre[:, 1] + pi @ n) * w
    sol, *_ = np.linalg.lstsq(M, y, rcond=1e-12)
    return R, sol[:3], s, n, float(sol[3])


def _point_residuals(terms, lm: LineMoments, uv, owner):
    """Each point's residual (m,) from its line's terms: ``r = r_c + (p - c) . (a_u u + a_v v)``."""
    pos = np.full(int(owner.max()) + 1 if len(owner) else 0, -1)
    pos[lm.index] = np.arange(len(lm))
    li = pos[owner]
    e = uv - lm.centre[li]
    return (terms.values[li, 0] + terms.values[li, 1] * np.sum(e * lm.u[li], 1)
            + terms.values[li, 2] * np.sum(e * lm.v[li], 1))


def refine_unknown_plane(calibration: Calibration, plane, poses, points, *, max_iterations: int = 100,
                         tolerance: float = 1e-12) -> PlaneRefineResult:
    """Refine calibration and plane by Levenberg-Marquardt on point-to-line distances.

    Parameters
    ----------
    calibration : Calibration
        Starting calibration.
    plane : array_like (4,)
        Starting plane in the reference frame.
    poses : sequence of (4, 4)
        ``reference_from_marker`` per measurement.
    points : sequence of arrays (k_i, 2)
        Image points (px) of each measurement's line.

    Returns
    -------
    PlaneRefineResult
        Its covariance may be huge or infinite when the data do not determine all 11
        parameters: :func:`planecal.unknown_plane.observability.observability` says which.

    Raises
    ------
    InsufficientMeasurementsError
        Fewer than 12 points.
    """
    lm, Ri, pi = line_moments(poses, points)
    m = lm.n_points
    if m <= N_PARAMS:
        raise InsufficientMeasurementsError(f"unknown-plane refinement: {m} points; at least {N_PARAMS + 1} are needed")
    pl = unit_plane(plane)
    state = (calibration.rotation.copy(), calibration.translation.copy(), calibration.scale.copy(), pl[:3].copy(), float(pl[3]))
    state = best_offsets(state, lm, Ri, pi)
    terms = plane_terms(state, lm, Ri, pi)
    cost, g, JtJ = total_blocks(lm, terms)
    lam, converged, it, rel = 1e-6, False, 0, np.inf
    for it in range(1, max_iterations + 1):

        def trial(step, state=state):
            new = _apply(state, step)
            if np.any(new[2] <= 0):
                return None
            new = best_offsets(new, lm, Ri, pi)
            t_n = plane_terms(new, lm, Ri, pi)
            c_n, g_n, H_n = total_blocks(lm, t_n)
            return (new, t_n, g_n, H_n), c_n

        new, cost, lam, rel = lm_iteration(JtJ, g, cost, lam, trial,
                                           diag_floor=1e-12 * max(np.diag(JtJ).max(), 1e-300), lam_floor=1e-15)
        improved = new is not None
        if improved:
            state, terms, g, JtJ = new
        if not improved or rel < tolerance or cost == 0.0:
            converged = True
            break
    _, uv, owner = stack_points(poses, points, with_owner=True)
    r = _point_residuals(terms, lm, uv, owner)
    R, t, s, n, d = state
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    # the basis of the reported tilts is the one at the solution (J^T J was built with it)
    sigma2 = cost / (m - N_PARAMS)
    try:
        cov_local = sigma2 * np.linalg.inv(JtJ)
    except np.linalg.LinAlgError:
        cov_local = np.full((N_PARAMS, N_PARAMS), np.inf)
    T = np.eye(N_PARAMS)
    T[:3, :3] = left_jacobian_inverse(matrix_to_rotvec(R))
    cov = T @ cov_local @ T.T
    plane_out, E = np.concatenate([n, [d]]), tangent_basis(n)
    if d > 0:
        # canonical sign d <= 0: with basis -E the tilts of -n are those of n; d changes sign
        plane_out, E = -plane_out, -E
        S = np.ones(N_PARAMS)
        S[10] = -1.0
        cov = cov * np.outer(S, S)
        JtJ = JtJ * np.outer(S, S)
    return PlaneRefineResult(Calibration(R, t, s), plane_out, cov, E, JtJ, float(np.sqrt(cost / m)), r, it, converged)
