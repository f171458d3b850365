"""Small geometric helpers shared by the solvers, the estimators and the simulator.

Conventions (docs/conventions.md): transforms are 4x4 matrices named ``a_from_b``; a plane
is ``(nx, ny, nz, d)`` with ``|n| = 1`` and ``n.X + d = 0``; an image line is ``(a, b, c)``
with ``a^2 + b^2 = 1`` and ``a*u + b*v + c = 0``.
"""

from __future__ import annotations

import math

import numpy as np


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[v]x`` of (..., 3) vectors -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of (..., 3) arrays (broadcasting); ``numpy.cross`` without its overhead."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: rotation vectors (..., 3) -> rotation matrices (..., 3, 3)."""
    w = np.asarray(rotvec, dtype=float)
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    K = skew(w)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * K + b * (K @ K)


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> rotation vectors (..., 3), angle in [0, pi].

    The algorithm of ``scipy.spatial.transform.Rotation.from_matrix(R).as_rotvec()`` (a
    matrix more than 1e-12 from orthogonal is first replaced by its nearest rotation, the
    quaternion is taken from the largest of the trace and the diagonal, Shepperd/Markley, and
    made canonical, w >= 0), in numpy: scipy's rotation module costs a fraction of a second
    to import and ~20 us of overhead per call; the test suite checks the two agree to 1e-12.

    Raises
    ------
    ValueError
        A matrix with a non-positive determinant (not a rotation).
    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"matrix_to_rotvec: expected (..., 3, 3) matrices, got shape {R.shape}")
    if R.shape == (3, 3):
        return _matrix_to_rotvec_one(R)
    M = R.reshape(-1, 3, 3)
    if len(M) and np.any(np.linalg.det(M) <= 0):
        k = int(np.flatnonzero(np.linalg.det(M) <= 0)[0])
        raise ValueError(f"matrix_to_rotvec: non-positive determinant (not a rotation) in matrix {k}: {M[k].tolist()}")
    off = np.abs(M @ np.swapaxes(M, -1, -2) - np.eye(3)) > 1e-12
    bad = np.any(off, axis=(-2, -1))
    if np.any(bad):
        U, _, Vt = np.linalg.svd(M[bad])
        M = M.copy()
        M[bad] = U @ Vt
    tr = M[:, 0, 0] + M[:, 1, 1] + M[:, 2, 2]
    choice = np.argmax(np.stack([M[:, 0, 0], M[:, 1, 1], M[:, 2, 2], tr], -1), axis=-1)
    q = np.empty((len(M), 4))  # (x, y, z, w)
    for c in range(4):
        s = choice == c
        if not np.any(s):
            continue
        m, t = M[s], tr[s]
        if c == 3:
            q[s] = np.stack([m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1], 1 + t], -1)
            continue
        i, j, k = c, (c + 1) % 3, (c + 2) % 3
        qc = np.empty((len(m), 4))
        qc[:, i] = 1 - t + 2 * m[:, i, i]
        qc[:, j] = m[:, j, i] + m[:, i, j]
        qc[:, k] = m[:, k, i] + m[:, i, k]
        qc[:, 3] = m[:, k, j] - m[:, j, k]
        q[s] = qc
    q /= np.sqrt(np.sum(q * q, axis=-1, keepdims=True))
    # canonical: w > 0, else the first non-zero of (x, y, z) positive
    flip = q[:, 3] < 0
    zero = q[:, 3] == 0
    for a in range(3):
        flip |= zero & (q[:, a] < 0)
        zero &= q[:, a] == 0
    q[flip] *= -1
    vn = np.sqrt(np.sum(q[:, :3] ** 2, axis=-1))
    angle = 2 * np.arctan2(vn, q[:, 3])
    a2 = angle ** 2
    small = angle <= 1e-3
    scale = np.where(small, 2 + a2 / 12 + 7 * a2 ** 2 / 2880, angle / (np.sin(angle / 2) + small))
    return (scale[:, None] * q[:, :3]).reshape(R.shape[:-2] + (3,))


def _matrix_to_rotvec_one(R: np.ndarray) -> np.ndarray:
    """:func:`matrix_to_rotvec` of one (3, 3) matrix in Python floats (the same operations
    in the same order: ~10x faster than the array path on one matrix)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = R.tolist()
    det = m00 * (m11 * m22 - m12 * m21) - m01 * (m10 * m22 - m12 * m20) + m02 * (m10 * m21 - m11 * m20)
    if not det > 0:
        return matrix_to_rotvec(R[None])[0]  # the array path raises with the message
    G = R @ R.T
    if float(np.abs(G - np.eye(3)).max()) > 1e-12:
        return matrix_to_rotvec(R[None])[0]
    tr = m00 + m11 + m22
    dec = (m00, m11, m22, tr)
    c = dec.index(max(dec))
    if c == 3:
        q = [m21 - m12, m02 - m20, m10 - m01, 1 + tr]
    else:
        m = ((m00, m01, m02), (m10, m11, m12), (m20, m21, m22))
        i, j, k = c, (c + 1) % 3, (c + 2) % 3
        q = [0.0, 0.0, 0.0, 0.0]
        q[i] = 1 - tr + 2 * m[i][i]
        q[j] = m[j][i] + m[i][j]
        q[k] = m[k][i] + m[i][k]
        q[3] = m[k][j] - m[j][k]
    nq = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    x, y, z, w = (v / nq for v in q)
    if w < 0 or (w == 0 and (x < 0 or (x == 0 and (y < 0 or (y == 0 and z < 0))))):
        x, y, z, w = -x, -y, -z, -w
    angle = 2 * math.atan2(math.sqrt(x * x + y * y + z * z), w)
    if angle <= 1e-3:
        a2 = angle * angle
        scale = 2 + a2 / 12 + 7 * a2 * a2 / 2880
    else:
        scale = angle / math.sin(angle / 2)
    return np.array([scale * x, scale * y, scale * z])


def left_jacobian_inverse(rotvec: np.ndarray) -> np.ndarray:
    """Inverse left Jacobian of SO(3) at ``rotvec`` (3,) -> (3, 3).

    For a small left perturbation ``exp(delta) @ exp(w)`` the rotation vector changes as
    ``log(exp(delta) exp(w)) = w + Jl^-1(w) @ delta + O(|delta|^2)``.
    """
    w = np.asarray(rotvec, dtype=float)
    theta = float(np.linalg.norm(w))
    K = skew(w)
    if theta < 1e-6:
        return np.eye(3) - 0.5 * K + (K @ K) / 12.0
    half = 0.5 * theta
    coef = (1.0 - half * np.cos(half) / np.sin(half)) / theta**2
    return np.eye(3) - 0.5 * K + coef * (K @ K)


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle of ``Ra^T Rb`` in degrees for (..., 3, 3) rotations."""
    M = np.swapaxes(np.asarray(Ra), -1, -2) @ np.asarray(Rb)
    c = (np.trace(M, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def transform_planes(a_from_b: np.ndarray, planes_b: np.ndarray) -> np.ndarray:
    """Map planes (..., 4) given in frame b into frame a: ``inv(a_from_b).T @ plane``.

    ``a_from_b`` is (4, 4) or broadcastable (..., 4, 4); the result keeps ``|n| = 1`` if
    the transform is rigid.
    """
    T = np.asarray(a_from_b, dtype=float)
    inv_T = np.linalg.inv(T)
    return np.einsum("...ji,...j->...i", inv_T, np.asarray(planes_b, dtype=float))


def normalize_planes(planes: np.ndarray) -> np.ndarray:
    """Scale planes (..., 4) so that their normals have unit norm."""
    p = np.asarray(planes, dtype=float)
    return p / np.linalg.norm(p[..., :3], axis=-1, keepdims=True)


def normalize_lines(lines: np.ndarray) -> np.ndarray:
    """Scale image lines (..., 3) so that ``a^2 + b^2 = 1``."""
    l = np.asarray(lines, dtype=float)
    return l / np.linalg.norm(l[..., :2], axis=-1, keepdims=True)


def point_line_distance(lines: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Signed distances (...,) of points (..., 2) to normalised lines (..., 3), px."""
    l = np.asarray(lines, dtype=float)
    p = np.asarray(points, dtype=float)
    return l[..., 0] * p[..., 0] + l[..., 1] * p[..., 1] + l[..., 2]


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Rigid 4x4 transform from a rotation (3, 3) and a translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def invert_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4) without a general matrix inverse."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def clip_line_to_image(line: np.ndarray, size=(640, 480), margin: float = 0.0) -> np.ndarray | None:
    """The part (2, 2) of an image line ``(a, b, c)`` in an image of ``size = (width, height)`` px inside ``[margin, w-1-margin] x [margin, h-1-margin]``, or None."""
    a, b, c = line
    w, h = size
    lo, hu, hv = margin, w - 1 - margin, h - 1 - margin
    pts = []
    if abs(b) > 1e-12:
        for u in (lo, hu):
            v = -(a * u + c) / b
            if lo <= v <= hv:
                pts.append((u, v))
    if abs(a) > 1e-12:
        for v in (lo, hv):
            u = -(b * v + c) / a
            if lo <= u <= hu:
                pts.append((u, v))
    if len(pts) < 2:
        return None
    pts = np.array(pts)
    dmat = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    i, j = np.unravel_index(np.argmax(dmat), dmat.shape)
    return np.array([pts[i], pts[j]])


def pose_problem(T, *, rigid_tol: float = 1e-4, max_translation_mm: float = 1e6, last_row_tol: float = 1e-9) -> str:
    """Why ``T`` is not a usable rigid 4x4 pose, in a short sentence, or ``""``.

    Checks in an order that never overflows: shape and finiteness, the size of the entries
    (a rotation element outside [-1, 1], a translation beyond ``max_translation_mm``, 1 km by
    default), the last row, then orthonormality (max |R^T R - I| <= ``rigid_tol``) and det +1.
    """
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        return f"expected a 4x4 matrix, got shape {T.shape}"
    if not np.all(np.isfinite(T)):
        return "non-finite values in the pose"
    R, t = T[:3, :3], T[:3, 3]
    big = float(np.abs(R).max())
    if big > 1.0 + rigid_tol:
        return f"rotation element {big:.3g} outside [-1, 1]: not a rotation"
    if float(np.abs(t).max()) > max_translation_mm:
        return f"translation {float(np.abs(t).max()):.3g} mm beyond {max_translation_mm:g} mm: implausible (units?)"
    if not np.allclose(T[3], [0, 0, 0, 1], atol=last_row_tol):
        return f"last row {np.round(T[3], 6).tolist()} is not [0, 0, 0, 1]"
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if err > rigid_tol or det < 0:
        return f"not a rigid transform: max |R^T R - I| = {err:.2e}, det = {det:.4f}"
    return ""
