"""Input checking and the last steps shared by the minimal solvers."""

from __future__ import annotations

import numpy as np

# A linear system whose smallest retained singular value is below this fraction of the
# largest is treated as rank deficient: one of the degenerate motions of section 4.3.
RANK_TOL = 1e-10


def as_measurements(planes, segments, count: int | None = None):
    """Validate and convert plane-line measurements.

    Parameters
    ----------
    planes : array_like, shape (K, 4)
    segments : array_like, shape (K, 2, 2)
    count : int, optional
        Required number of measurements; fewer (or more) gives ``None``.

    Returns
    -------
    (planes, segments) as float arrays with unit plane normals, or ``None`` when the input
    cannot give a solution (wrong count, non-finite values, a zero normal, a segment of
    zero length). Malformed trailing shapes raise ``ValueError``: they are programming
    errors, not data.
    """
    P = np.asarray(planes, dtype=float)
    S = np.asarray(segments, dtype=float)
    if P.ndim != 2 or P.shape[-1] != 4:
        raise ValueError(f"planes must have shape (K, 4), got {P.shape}")
    if S.ndim != 3 or S.shape[-2:] != (2, 2):
        raise ValueError(f"segments must have shape (K, 2, 2), got {S.shape}")
    if P.shape[0] != S.shape[0]:
        raise ValueError(f"{P.shape[0]} planes but {S.shape[0]} segments")
    if count is not None and P.shape[0] != count:
        return None
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(S))):
        return None
    norms = np.linalg.norm(P[:, :3], axis=1)
    lengths = np.linalg.norm(S[:, 1] - S[:, 0], axis=1)
    if np.any(norms < 1e-12) or np.any(lengths < 1e-9):
        return None
    return P / norms[:, None], S


def image_normalisation(segments: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre (2,) and scale (float) mapping pixel end points to O(1) coordinates.

    ``p_hat = (p - centre) / scale``; works on (..., K, 2, 2) segments, reducing over the
    last three axes, and returns arrays broadcastable against them.
    """
    pts = segments.reshape(segments.shape[:-3] + (-1, 2))
    centre = pts.mean(axis=-2)
    scale = np.sqrt(np.mean(np.sum((pts - centre[..., None, :]) ** 2, axis=-1), axis=-1))
    scale = np.where(scale > 0, scale, 1.0)
    return centre, scale


def constraint_coefficients(h1p, h10, h2p, h20, tol: float = RANK_TOL):
    """Coefficients of ``h1 . h2`` on the family ``h = h_p + beta h_0``, and a degeneracy flag.

    Inputs are (..., 3). Returns ``a, b, c`` (...) of ``a beta^2 + b beta + c`` and a bool
    (...) that is True where the constraint vanishes identically, each coefficient below
    ``tol`` times its natural size: then every ``beta`` is a solution. This is the scale
    ambiguity of coincident triple points (paper Fig. 6c), where the family is
    ``(0, 0, M) + beta (h1, h2, t - M)`` and ``h1 . h2 = beta^2 (h1 . h2) = 0``.
    """
    a = np.sum(h10 * h20, axis=-1)
    b = np.sum(h1p * h20, axis=-1) + np.sum(h10 * h2p, axis=-1)
    c = np.sum(h1p * h2p, axis=-1)
    n1p, n10 = np.linalg.norm(h1p, axis=-1), np.linalg.norm(h10, axis=-1)
    n2p, n20 = np.linalg.norm(h2p, axis=-1), np.linalg.norm(h20, axis=-1)
    size = n1p * n20 + n10 * n2p + n10 * n20 + n1p * n2p
    size = np.where(size > 0, size, 1.0)
    vanishes = (np.abs(a) <= tol * size) & (np.abs(b) <= tol * size) & (np.abs(c) <= tol * size)
    return a, b, c, vanishes


def quadratic_roots(a, b, c, on_complex: str):
    """Real roots of ``a x^2 + b x + c`` for arrays of coefficients.

    Returns
    -------
    roots : ndarray, shape (..., 2)
    valid : ndarray, shape (..., 2), bool
    approximate : ndarray, shape (..., 2), bool
        True for the root returned in place of a complex pair (``on_complex="nearest"``):
        the real part ``-b / 2a``, the member of the one-parameter family that comes
        closest to satisfying the constraint.

    Numerically stable form ``q = -(b + sign(b) sqrt(disc)) / 2``, roots ``q/a`` and
    ``c/q``; a vanishing leading coefficient falls back to the linear root.
    """
    a, b, c = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (a, b, c)))
    shape = a.shape
    roots = np.full(shape + (2,), np.nan)
    valid = np.zeros(shape + (2,), bool)
    approx = np.zeros(shape + (2,), bool)
    scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), np.abs(c))
    scale = np.where(scale > 0, scale, 1.0)
    a_, b_, c_ = a / scale, b / scale, c / scale
    linear = np.abs(a_) < 1e-14
    disc = b_ * b_ - 4 * a_ * c_
    with np.errstate(invalid="ignore", divide="ignore"):
        real = (~linear) & (disc >= 0)
        sq = np.sqrt(np.where(real, disc, 0.0))
        q = -0.5 * (b_ + np.where(b_ >= 0, sq, -sq))
        r1 = q / a_
        r2 = np.where(q != 0, c_ / q, r1)
        roots[..., 0] = np.where(real, r1, roots[..., 0])
        roots[..., 1] = np.where(real, r2, roots[..., 1])
        valid[..., 0] |= real
        valid[..., 1] |= real & (q != 0)
        lin_ok = linear & (np.abs(b_) > 1e-14)
        roots[..., 0] = np.where(lin_ok, -c_ / np.where(lin_ok, b_, 1.0), roots[..., 0])
        valid[..., 0] |= lin_ok
        if on_complex == "nearest":
            cplx = (~linear) & (disc < 0)
            roots[..., 0] = np.where(cplx, -b_ / (2 * np.where(cplx, a_, 1.0)), roots[..., 0])
            valid[..., 0] |= cplx
            approx[..., 0] |= cplx
        elif on_complex != "drop":
            raise ValueError(f"on_complex must be 'nearest' or 'drop', got {on_complex!r}")
    return roots, valid, approx


def orthonormal_pair(h1: np.ndarray, h2: np.ndarray):
    """Scales and the nearest orthonormal pair of directions to (..., 3) columns h1, h2.

    ``ax = |h1|``, ``ay = |h2|``; the unit vectors are rotated symmetrically in their
    plane until orthogonal, which is the polar (nearest in Frobenius norm) orthonormal
    pair. Exact solutions are unchanged up to rounding.

    Returns
    -------
    r1, r2 : ndarray, shape (..., 3)
    ax, ay : ndarray, shape (...)
    """
    ax = np.linalg.norm(h1, axis=-1)
    ay = np.linalg.norm(h2, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u1 = h1 / ax[..., None]
        u2 = h2 / ay[..., None]
        m = u1 + u2
        k = u1 - u2
        m /= np.linalg.norm(m, axis=-1, keepdims=True)
        k /= np.linalg.norm(k, axis=-1, keepdims=True)
    r1 = (m + k) / np.sqrt(2.0)
    r2 = (m - k) / np.sqrt(2.0)
    return r1, r2, ax, ay


ORTHO_TOL = 1e-6


def orthogonal_enough(h1: np.ndarray, h2: np.ndarray) -> np.ndarray:
    """Whether (..., 3) columns h1, h2 are orthogonal to within ``ORTHO_TOL`` (cosine).

    A real root of the constraint makes them orthogonal up to rounding; when the linear
    system is badly conditioned, rounding can leave a root far from orthogonal, and
    orthonormalising it would return a calibration that violates the measurements.
    """
    n = np.linalg.norm(h1, axis=-1) * np.linalg.norm(h2, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.abs(np.sum(h1 * h2, axis=-1)) <= ORTHO_TOL * n


def rotation_from_pair(r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) with columns ``r1, r2, r1 x r2``."""
    return np.stack([r1, r2, np.cross(r1, r2)], axis=-1)


def denormalise(xhat: np.ndarray, centre: np.ndarray, scale: float):
    """(s h1, s h2, t + H c) -> (h1, h2, t)."""
    h1 = xhat[..., 0:3] / scale
    h2 = xhat[..., 3:6] / scale
    t = xhat[..., 6:9] - h1 * centre[0] - h2 * centre[1]
    return h1, h2, t
