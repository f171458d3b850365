"""Algorithm 1: the minimal solution from 3 plane-line measurements with known scales.

With ``(ax, ay)`` known, the detected lines are metric lines ``L'_i`` in the scan plane
(probe frame, z = 0). Each pair meets at ``P'_ij``; in the marker frame the image of
``P'_ij`` lies on both planes ``i`` and ``j``, so on their intersection line
``M + alpha_ij d_ij`` (``d_ij = n_i x n_j``, ``M`` the common point of the three planes):

    R P'_ij + t = M + alpha_ij d_ij.                                   (eq. 9)

Distances are preserved, which gives the P3P system (eq. 10, corrected) in the depths
``alpha``; for each real solution, the points ``P_ij`` and ``P'_ij`` give ``R, t`` by
absolute orientation (Horn). Any real depth triple yields a valid pose: the transformed
``L'_i`` passes through ``P_ij`` and ``P_ik``, both on plane ``i``. The ``d_ij`` are lines,
not rays, so depths of either sign are admissible: up to 8 solutions (erratum, docs/conventions.md).
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration
from planecal.solvers._common import as_measurements
from planecal.solvers.absolute_orientation import absolute_orientation
from planecal.solvers.p3p import p3p_signed

_PAIRS = ((0, 1), (0, 2), (1, 2))


def _p3p_instance(planes: np.ndarray, segments: np.ndarray, scale: np.ndarray):
    """Centre ``M`` (3,), directions ``d_ij`` (3, 3) and scan-plane points ``P'_ij`` (3, 3).

    Returns None for a degenerate configuration (parallel planes or lines, normals of the
    three planes coplanar, concurrent lines).
    """
    n, d = planes[:, :3], planes[:, 3]
    if abs(np.linalg.det(n)) < 1e-9:
        return None  # no single common point: coplanar normals or parallel planes
    M = np.linalg.solve(n, -d)
    metric = segments * scale  # (3, 2, 2) end points in mm on the scan plane
    hom = np.concatenate([metric, np.ones((3, 2, 1))], axis=-1)
    lines = np.cross(hom[:, 0], hom[:, 1])
    dirs, pts = [], []
    for i, j in _PAIRS:
        dij = np.cross(n[i], n[j])
        dirs.append(dij / np.linalg.norm(dij))
        p = np.cross(lines[i], lines[j])
        if abs(p[2]) < 1e-12 * np.linalg.norm(p[:2]) or p[2] == 0:
            return None  # parallel lines meet at infinity
        pts.append([p[0] / p[2], p[1] / p[2], 0.0])
    pts = np.array(pts)
    area2 = np.linalg.norm(np.cross(pts[1] - pts[0], pts[2] - pts[0]))
    span = max(np.linalg.norm(pts[a] - pts[b]) for a, b in _PAIRS)
    if span == 0 or area2 < 1e-9 * span**2:
        return None  # the three lines are concurrent
    return M, np.array(dirs), pts


def _polish_pose(R, t, planes, metric_segments, iterations: int = 3):
    """Gauss-Newton on the 6 original equations ``n_i.(R X_k + t) + d_i = 0``.

    The end points ``X_k`` (mm, on the scan plane) of each segment must lie on its plane.
    When the planes' common point is far away the P3P depths are large and the pose from
    them loses digits; a few Newton steps in ``(R, t)`` restore full precision. A step is
    kept only if it reduces the residual.
    """
    from planecal.geometry import rotvec_to_matrix

    n = np.repeat(planes[:, :3], 2, axis=0)
    d = np.repeat(planes[:, 3], 2)
    X = np.concatenate([metric_segments.reshape(-1, 2), np.zeros((6, 1))], axis=1)

    def residual(R_, t_):
        return np.einsum("ij,ij->i", n, X @ R_.T + t_) + d

    f = residual(R, t)
    for _ in range(iterations):
        RX = X @ R.T
        J = np.concatenate([np.cross(RX, n), n], axis=1)
        try:
            step = np.linalg.solve(J, -f)
        except np.linalg.LinAlgError:
            break
        R_new = rotvec_to_matrix(step[:3]) @ R
        t_new = t + step[3:]
        f_new = residual(R_new, t_new)
        if not np.abs(f_new).max() < np.abs(f).max():
            break
        R, t, f = R_new, t_new, f_new
    return R, t


def solve_known_scale(planes, segments, scale) -> list[Calibration]:
    """All real solutions of ``R, t`` from 3 plane-line measurements with known scales.

    Parameters
    ----------
    planes : array_like, shape (3, 4)
        Marker-frame planes ``(n, d)``.
    segments : array_like, shape (3, 2, 2)
        Segment end points, px.
    scale : array_like, shape (2,)
        Known ``(ax, ay)``, mm/px, both > 0.

    Returns
    -------
    list of Calibration
        Up to 8 solutions (depths of both signs). Empty for degenerate configurations
        (parallel planes, coplanar normals, parallel or concurrent lines), non-finite
        input and a count other than 3.
    """
    sc = np.asarray(scale, dtype=float)
    if sc.shape != (2,):
        raise ValueError(f"scale must be (ax, ay), got shape {sc.shape}")
    m = as_measurements(planes, segments, count=3)
    if m is None or not np.all(np.isfinite(sc)) or np.any(sc <= 0):
        return []
    P, S = m
    inst = _p3p_instance(P, S, sc)
    if inst is None:
        return []
    M, dirs, pts = inst
    dist = np.array([np.linalg.norm(pts[a] - pts[b]) for a, b in _PAIRS])
    out: list[Calibration] = []
    for depths in p3p_signed(dirs, dist):
        world = M + depths[:, None] * dirs
        R, t = absolute_orientation(pts, world)
        R, t = _polish_pose(R, t, P, S * sc)
        try:
            out.append(Calibration(R, t, sc))
        except ValueError:
            continue
    return out
