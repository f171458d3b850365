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
from planecal.solvers.absolute_orientation import absolute_orientation
from planecal.solvers.common import as_measurements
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


def _polymul(a, b):
    """Products of (K, p) and (K, q) coefficient arrays (highest power first): (K, p + q - 1)."""
    out = np.zeros(a.shape[:-1] + (a.shape[-1] + b.shape[-1] - 1,))
    for i in range(a.shape[-1]):
        out[..., i:i + b.shape[-1]] += a[..., i:i + 1] * b
    return out


def _quartic_roots(coef):
    """Real roots (K, 4) of quartics (K, 5) (highest power first), NaN where none.

    Eigenvalues of the companion matrices, batched. A quartic whose leading coefficient
    vanishes relative to the others has a root at infinity (the reference depth is ~0): its
    finite roots are still found, the lost one is not.
    """
    K = len(coef)
    lead = coef[:, 0]
    big = np.abs(coef).max(axis=1)
    ok = np.abs(lead) > 1e-12 * np.where(big > 0, big, 1.0)
    comp = np.zeros((K, 4, 4))
    comp[:, 1:, :3] = np.eye(3)
    with np.errstate(invalid="ignore", divide="ignore"):
        comp[:, 0, :] = -coef[:, 1:] / np.where(ok, lead, 1.0)[:, None]
    comp[~ok] = 0.0
    ev = np.linalg.eigvals(comp)
    real = (np.abs(ev.imag) <= 1e-7 * (1 + np.abs(ev.real))) & ok[:, None]
    return np.where(real, ev.real, np.nan)


def solve_known_scale_batch(planes, segments, scale):
    """Algorithm 1 on K samples at once (vectorised), for RANSAC.

    Same geometry as :func:`solve_known_scale` (the P3P instance of eq. 9-10, then absolute
    orientation), with the P3P solved by Grunert's elimination: with ``u = s2/s1`` and
    ``v = s3/s1``, the difference of two distance equations is linear in ``u``; substituting
    it into the third gives a quartic in ``v`` (built here by polynomial products, solved
    by batched companion-matrix eigenvalues), each real root a depth pair ``+-s``. Depths
    are polished by Gauss-Newton on the distance equations and kept only when these hold
    to a relative 1e-8. Unlike :func:`solve_known_scale` it does not retry with another
    reference point, so it may miss a root when one depth is ~0 (a hypothesis generator
    can afford that); every solution it returns satisfies the measurements.

    Parameters
    ----------
    planes : array_like, shape (K, 3, 4)
    segments : array_like, shape (K, 3, 2, 2)
    scale : array_like, shape (2,)
        Known ``(ax, ay)``, mm/px.

    Returns
    -------
    BatchSolutions
        Arrays with S = 8 slots per sample (``approximate`` all False).
    """
    from planecal.solvers.batch import BatchSolutions

    P = np.asarray(planes, dtype=float)
    S = np.asarray(segments, dtype=float)
    sc = np.asarray(scale, dtype=float)
    if P.ndim != 3 or P.shape[1:] != (3, 4) or S.shape != (len(P), 3, 2, 2):
        raise ValueError(f"solve_known_scale_batch: planes (K, 3, 4) and segments (K, 3, 2, 2) expected, got {P.shape}, {S.shape}")
    if sc.shape != (2,) or not np.all(np.isfinite(sc)) or np.any(sc <= 0):
        raise ValueError(f"solve_known_scale_batch: scale must be two positive numbers, got {scale!r}")
    K = len(P)
    with np.errstate(invalid="ignore", divide="ignore"):
        nn = np.linalg.norm(P[..., :3], axis=-1)
        ok = np.all(np.isfinite(P), axis=(1, 2)) & np.all(np.isfinite(S), axis=(1, 2, 3)) & np.all(nn > 1e-12, axis=1)
        ok &= np.all(np.linalg.norm(S[:, :, 1] - S[:, :, 0], axis=-1) > 1e-9, axis=1)
        n = np.where(ok[:, None, None], P[..., :3] / nn[..., None], np.eye(3))
        d = np.where(ok[:, None], P[..., 3] / nn, 0.0)
        ok &= np.abs(np.linalg.det(n)) > 1e-9
        n = np.where(ok[:, None, None], n, np.eye(3))
        M = np.linalg.solve(n, -d[..., None])[..., 0]  # (K, 3) common point of the planes
        metric = np.where(ok[:, None, None, None], S * sc, [[0.0, 0.0], [1.0, 0.0]])
        hom = np.concatenate([metric, np.ones(metric.shape[:-1] + (1,))], axis=-1)
        lines = np.cross(hom[:, :, 0], hom[:, :, 1])  # (K, 3, 3)
        pi, pj = np.array(_PAIRS).T
        dirs = np.cross(n[:, pi], n[:, pj])
        dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
        p = np.cross(lines[:, pi], lines[:, pj])
        ok &= np.all((np.abs(p[..., 2]) >= 1e-12 * np.linalg.norm(p[..., :2], axis=-1)) & (p[..., 2] != 0), axis=1)
        pts = np.concatenate([p[..., :2] / p[..., 2:], np.zeros((K, 3, 1))], axis=-1)  # P'_ij (K, 3, 3)
        area2 = np.linalg.norm(np.cross(pts[:, 1] - pts[:, 0], pts[:, 2] - pts[:, 0]), axis=-1)
        D = np.linalg.norm(pts[:, pi] - pts[:, pj], axis=-1)  # (D12, D13, D23) of the P3P
        span = D.max(axis=1)
        ok &= (span > 0) & (area2 >= 1e-9 * span**2) & np.all(np.isfinite(pts), axis=(1, 2))
    D = np.where(ok[:, None], D, 1.0)
    c12 = np.sum(dirs[:, 0] * dirs[:, 1], axis=-1)
    c13 = np.sum(dirs[:, 0] * dirs[:, 2], axis=-1)
    c23 = np.sum(dirs[:, 1] * dirs[:, 2], axis=-1)
    D12s, D13s, D23s = D[:, 0] ** 2, D[:, 1] ** 2, D[:, 2] ** 2
    # u = N(v) / Q(v): N = 1 - v^2 + k (1 + v^2 - 2 c13 v), k = (D23^2 - D12^2) / D13^2; Q = 2 (c12 - c23 v)
    k = (D23s - D12s) / D13s
    one = np.ones(K)
    g = np.stack([one, -2 * c13, one], axis=1)  # 1 + v^2 - 2 c13 v (v^2 first)
    N = np.stack([-one, 0 * one, one], axis=1) + k[:, None] * g
    Q = np.stack([-2 * c23, 2 * c12], axis=1)
    # u^2 - 2 c12 u + 1 = (D12^2 / D13^2) g(v), times Q^2:
    quart = _polymul(N, N) - 2 * c12[:, None] * np.pad(_polymul(N, Q), ((0, 0), (1, 0))) \
        + np.pad(_polymul(Q, Q), ((0, 0), (2, 0))) - (D12s / D13s)[:, None] * _polymul(g, _polymul(Q, Q))
    v = _quartic_roots(quart)  # (K, 4)
    with np.errstate(invalid="ignore", divide="ignore"):
        Nv = N[:, 0:1] * v * v + N[:, 1:2] * v + N[:, 2:3]
        Qv = Q[:, 0:1] * v + Q[:, 1:2]
        u = Nv / Qv
        f = 1 + v * v - 2 * c13[:, None] * v
        s1 = np.sqrt(D13s[:, None] / f)
    s = np.stack([s1, u * s1, v * s1], axis=-1)  # (K, 4, 3)
    s, good = _polish_depths(s, c12, c13, c23, D12s, D13s, D23s)
    good &= ok[:, None]
    s = np.concatenate([s, -s], axis=1)  # (K, 8, 3): depths of either sign
    good = np.concatenate([good, good], axis=1)
    with np.errstate(invalid="ignore", over="ignore"):
        world = M[:, None, None, :] + s[..., None] * dirs[:, None, :, :]  # (K, 8, 3, 3)
    # absolute orientation (Horn / Umeyama, as absolute_orientation) on every slot; slots
    # without a solution get zeros so that the batched SVD stays finite
    g4 = good[..., None, None]
    world = np.where(g4, world, 0.0)
    src = np.where(g4, pts[:, None], 0.0)
    cs, cd = src.mean(axis=-2), world.mean(axis=-2)
    C = np.einsum("...ki,...kj->...ij", world - cd[..., None, :], src - cs[..., None, :])
    U, _, Vt = np.linalg.svd(C)
    det = np.sign(np.linalg.det(U @ Vt))
    U = U * np.where(det == 0, 1.0, det)[..., None, None] ** np.array([0, 0, 1])
    R = U @ Vt
    t = cd - np.einsum("...ij,...j->...i", R, cs)
    good &= np.all(np.isfinite(R), axis=(-1, -2)) & np.all(np.isfinite(t), axis=-1)
    nan = np.nan
    return BatchSolutions(
        rotation=np.where(good[..., None, None], R, nan),
        translation=np.where(good[..., None], t, nan),
        scale=np.where(good[..., None], np.broadcast_to(sc, t.shape[:-1] + (2,)), nan),
        valid=good,
        approximate=np.zeros_like(good),
    )


def _polish_depths(s, c12, c13, c23, D12s, D13s, D23s, iterations: int = 5):
    """Gauss-Newton on the three distance equations for depth triples s (K, R, 3); returns
    the polished triples and whether the equations hold to a relative 1e-8."""
    c12, c13, c23 = c12[:, None], c13[:, None], c23[:, None]
    D12s, D13s, D23s = D12s[:, None], D13s[:, None], D23s[:, None]
    scale = np.maximum(np.maximum(D12s, D13s), D23s)

    def eqs(x):
        a, b, c = x[..., 0], x[..., 1], x[..., 2]
        F = np.stack([a * a + b * b - 2 * a * b * c12 - D12s, a * a + c * c - 2 * a * c * c13 - D13s,
                      b * b + c * c - 2 * b * c * c23 - D23s], axis=-1)
        z = np.zeros_like(a)
        J = 2 * np.stack([np.stack([a - b * c12, b - a * c12, z], -1), np.stack([a - c * c13, z, c - a * c13], -1),
                          np.stack([z, b - c * c23, c - b * c23], -1)], axis=-2)
        return F, J

    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        fin = np.all(np.isfinite(s), axis=-1)
        s = np.where(fin[..., None], s, 1.0)
        F, J = eqs(s)
        for _ in range(iterations):
            Jr = np.where(np.isfinite(J).all(axis=(-1, -2), keepdims=True) & (np.abs(np.linalg.det(J)) > 1e-300)[..., None, None], J, np.eye(3))
            step = np.linalg.solve(Jr, -F[..., None])[..., 0]
            s_new = s + step
            F_new, J_new = eqs(s_new)
            better = np.abs(F_new).max(axis=-1) < np.abs(F).max(axis=-1)
            s = np.where(better[..., None], s_new, s)
            F = np.where(better[..., None], F_new, F)
            J = np.where(better[..., None, None], J_new, J)
        good = fin & (np.abs(F).max(axis=-1) <= 1e-8 * scale) & np.all(np.isfinite(s), axis=-1)
    return s, good
