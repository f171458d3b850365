"""Algorithm 2 vectorised over K samples, by a closed-form elimination.

Same constraints as :mod:`planecal.solvers.minimal`, eliminated differently so that the
two implementations check each other. The affine function ``p -> n_i.(H p + t) + d_i``
vanishes on the detected line ``l_i = (a_i, b_i, c_i)`` exactly when its coefficients are
proportional to the line's:

    N h1 = mu * a,    N h2 = mu * b,    N t + d = mu * c,                     (1)

with ``N`` the 4x3 matrix of plane normals, ``mu`` one unknown factor per measurement and
``*`` the element-wise product. Let ``w`` span the left null space of ``N`` (``w^T N = 0``;
the generalised cross product of N's columns). Multiplying (1) by ``w^T`` removes ``h1, h2,
t`` and leaves 3 linear equations in the 4 factors ``mu``:

    (w*a) . mu = 0,    (w*b) . mu = 0,    (w*c) . mu = w . d,                 (2)

so ``mu = mu_p + beta mu_0`` with ``mu_0`` the generalised cross product of the three rows
and ``mu_p`` the least-norm solution. Because (2) puts each right-hand side of (1) in the
range of ``N``, (1) is then solved exactly by ``N^+ = (N^T N)^-1 N^T``: ``h1 = N^+ (mu*a)``,
``h2 = N^+ (mu*b)``, ``t = N^+ (mu*c - d)``, all affine in ``beta``, and ``h1 . h2 = 0`` is the
quadratic of Algorithm 2.

The degenerate motions of section 4.3 appear as: coplanar normals (parallel plane
intersections) -> ``w = 0``; parallel image lines -> rows 1 and 2 of (2) proportional, so
``mu_0 = 0``; coincident triple points (``d = -N M``) -> ``w . d = 0``. Each is detected
with a relative tolerance and gives no solution. Only fixed-size arithmetic on (K, ...)
arrays is used: no per-sample Python loop, no LAPACK call per sample.

With numba (a dependency) the same steps run compiled per sample
(:mod:`planecal.solvers.batch_kernel`, ~10x faster on large batches, ~50x on RANSAC's batches of
32); the array code here stays the reference. :data:`COMPILED` says which one
:func:`solve_minimal_batch` uses by default; the environment variable ``PLANECAL_COMPILED=0``
selects the array code.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from planecal.solvers import batch_kernel
from planecal.solvers.common import (
    ORTHO_TOL,
    RANK_TOL,
    constraint_coefficients,
    image_normalisation,
    orthogonal_enough,
    orthonormal_pair,
    quadratic_roots,
    rotation_from_pair,
)

#: Whether :func:`solve_minimal_batch` uses the compiled kernel by default (numba installed and
#: ``PLANECAL_COMPILED`` not "0"). The kernel is loaded here, at import: its machine code comes from
#: numba's cache (compiled once per machine), so that no timed call pays the load. (If another
#: process is compiling it at that moment, it is loaded after the estimation's kernels:
#: :func:`~planecal.solvers.batch_kernel.load_or_defer`.)
COMPILED = batch_kernel.AVAILABLE and os.environ.get("PLANECAL_COMPILED", "1") != "0"
if COMPILED:
    batch_kernel.load_or_defer("minimal_solver", batch_kernel.load)


@dataclass(frozen=True)
class BatchSolutions:
    """Up to S solutions for each of K samples (S = 2 for Algorithm 2, 8 for the known-scale
    batch; the shapes below are for S = 2).

    Attributes
    ----------
    rotation : ndarray, shape (K, 2, 3, 3)
    translation : ndarray, shape (K, 2, 3), mm
    scale : ndarray, shape (K, 2, 2), (ax, ay) mm/px
    valid : ndarray, shape (K, 2), bool
        Which slots hold a solution; invalid slots hold NaN.
    approximate : ndarray, shape (K, 2), bool
        Slots filled with the nearest real solution of a complex pair.
    """

    rotation: np.ndarray
    translation: np.ndarray
    scale: np.ndarray
    valid: np.ndarray
    approximate: np.ndarray

    def __len__(self) -> int:
        return self.valid.shape[0]

    @property
    def h(self) -> np.ndarray:
        """``H = [ax r1, ay r2]`` per slot, shape (K, 2, 3, 2)."""
        return self.rotation[..., :, :2] * self.scale[..., None, :]

    def calibrations(self, k: int):
        """The valid solutions of sample ``k`` as a list of :class:`~planecal.Calibration`."""
        from planecal.calibration import Calibration

        return [
            Calibration(self.rotation[k, j], self.translation[k, j], self.scale[k, j])
            for j in range(self.valid.shape[1])
            if self.valid[k, j]
        ]


def _cross4(a, b, c):
    """Generalised cross product of three (..., 4) vectors: orthogonal to all three."""
    def det3(x, y, z):
        return (
            x[..., 0] * (y[..., 1] * z[..., 2] - y[..., 2] * z[..., 1])
            - x[..., 1] * (y[..., 0] * z[..., 2] - y[..., 2] * z[..., 0])
            + x[..., 2] * (y[..., 0] * z[..., 1] - y[..., 1] * z[..., 0])
        )

    cols = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]
    out = [((-1) ** i) * det3(a[..., c_], b[..., c_], c[..., c_]) for i, c_ in enumerate(cols)]
    return np.stack(out, axis=-1)


def _inv3(M):
    """Inverses and determinants of (..., 3, 3) matrices by the adjugate."""
    a, b, c = M[..., 0, 0], M[..., 0, 1], M[..., 0, 2]
    d, e, f = M[..., 1, 0], M[..., 1, 1], M[..., 1, 2]
    g, h, i = M[..., 2, 0], M[..., 2, 1], M[..., 2, 2]
    A = e * i - f * h
    B = -(d * i - f * g)
    C = d * h - e * g
    det = a * A + b * B + c * C
    adj = np.stack(
        [
            np.stack([A, -(b * i - c * h), b * f - c * e], axis=-1),
            np.stack([B, a * i - c * g, -(a * f - c * d)], axis=-1),
            np.stack([C, -(a * h - b * g), a * e - b * d], axis=-1),
        ],
        axis=-2,
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        return adj / det[..., None, None], det


def solve_minimal_batch(planes, segments, *, on_complex: str = "drop", compiled: bool | None = None) -> BatchSolutions:
    """Algorithm 2 on K samples at once.

    Parameters
    ----------
    planes : array_like, shape (K, 4, 4)
        Marker-frame planes ``(n, d)`` of each sample's 4 measurements.
    segments : array_like, shape (K, 4, 2, 2)
        The corresponding segment end points, px.
    on_complex : {"drop", "nearest"}
        As in :func:`planecal.solvers.solve_minimal` (RANSAC uses ``"nearest"``).
    compiled : bool, optional
        Use the compiled kernel (True; an error without numba) or the array code (False);
        default :data:`COMPILED`.

    Returns
    -------
    BatchSolutions
        ``rotation (K, 2, 3, 3)``, ``translation (K, 2, 3)``, ``scale (K, 2, 2)``,
        ``valid (K, 2)``. Samples that are degenerate or hold non-finite values have no
        valid slot.
    """
    P = np.asarray(planes, dtype=float)
    S = np.asarray(segments, dtype=float)
    if P.ndim != 3 or P.shape[1:] != (4, 4):
        raise ValueError(f"planes must have shape (K, 4, 4), got {P.shape}")
    if S.ndim != 4 or S.shape[1:] != (4, 2, 2):
        raise ValueError(f"segments must have shape (K, 4, 2, 2), got {S.shape}")
    if P.shape[0] != S.shape[0]:
        raise ValueError(f"{P.shape[0]} plane samples but {S.shape[0]} segment samples")
    K = P.shape[0]
    if K == 0:
        z = np.zeros((0, 2), bool)
        return BatchSolutions(np.zeros((0, 2, 3, 3)), np.zeros((0, 2, 3)), np.zeros((0, 2, 2)), z, z.copy())
    if on_complex not in ("drop", "nearest"):
        raise ValueError(f"on_complex must be 'nearest' or 'drop', got {on_complex!r}")
    if COMPILED if compiled is None else compiled:
        if not batch_kernel.AVAILABLE:
            raise RuntimeError("solve_minimal_batch(compiled=True) needs numba (a dependency of planecal: pip install numba)")
        return BatchSolutions(*batch_kernel.solve(P, S, on_complex == "nearest", RANK_TOL, ORTHO_TOL))
    finite = np.all(np.isfinite(P), axis=(1, 2)) & np.all(np.isfinite(S), axis=(1, 2, 3))
    P = np.where(finite[:, None, None], P, 0.0)
    S = np.where(finite[:, None, None, None], S, 0.0)

    with np.errstate(invalid="ignore", divide="ignore"):
        nn = np.linalg.norm(P[..., :3], axis=-1)
        ok = finite & np.all(nn > 1e-12, axis=1)
        P = P / np.where(nn > 1e-12, nn, 1.0)[..., None]
        N = P[..., :3]  # (K, 4, 3)
        d = P[..., 3]  # (K, 4)

        centre, scale = image_normalisation(S)  # (K, 2), (K,)
        p0 = (S[:, :, 0, :] - centre[:, None, :]) / scale[:, None, None]
        p1 = (S[:, :, 1, :] - centre[:, None, :]) / scale[:, None, None]
        # line through the normalised end points, a^2 + b^2 = 1
        la = p0[..., 1] - p1[..., 1]
        lb = p1[..., 0] - p0[..., 0]
        lc = p0[..., 0] * p1[..., 1] - p0[..., 1] * p1[..., 0]
        ln = np.hypot(la, lb)
        ok &= np.all(ln > 1e-12, axis=1)
        ln = np.where(ln > 1e-12, ln, 1.0)
        la, lb, lc = la / ln, lb / ln, lc / ln

        w = _cross4(N[..., 0], N[..., 1], N[..., 2])  # (K, 4), |w| ~ |det| of 3 normals
        wn = np.linalg.norm(w, axis=-1)
        ok &= wn > 1e-8  # unit normals: |w| is the volume they span
        w = w / np.where(wn > 0, wn, 1.0)[:, None]

        g1, g2, g3 = w * la, w * lb, w * lc
        rhs = np.sum(w * d, axis=-1)
        dn = np.linalg.norm(d, axis=-1)
        ok &= np.abs(rhs) > RANK_TOL * np.maximum(dn, 1e-300)
        mu0 = _cross4(g1, g2, g3)
        G = np.stack([g1, g2, g3], axis=-2)  # (K, 3, 4)
        gn = np.linalg.norm(g1, axis=-1) * np.linalg.norm(g2, axis=-1) * np.linalg.norm(g3, axis=-1)
        ok &= np.linalg.norm(mu0, axis=-1) > RANK_TOL * np.maximum(gn, 1e-300)
        GGt_inv, _ = _inv3(G @ np.swapaxes(G, -1, -2))
        mup = np.einsum("kji,kj->ki", G, GGt_inv[..., :, 2] * rhs[:, None])

        NtN_inv, _ = _inv3(np.swapaxes(N, -1, -2) @ N)
        Npinv = NtN_inv @ np.swapaxes(N, -1, -2)  # (K, 3, 4)

        def lift(coef, mu):
            return np.einsum("kij,kj->ki", Npinv, coef * mu)

        h1p, h10 = lift(la, mup), lift(la, mu0)
        h2p, h20 = lift(lb, mup), lift(lb, mu0)
        tp = np.einsum("kij,kj->ki", Npinv, lc * mup - d)
        t0 = lift(lc, mu0)

        qa, qb, qc, vanishes = constraint_coefficients(h1p, h10, h2p, h20)
        ok &= ~vanishes
        beta, valid, approx = quadratic_roots(qa, qb, qc, on_complex)  # (K, 2)

        beta_ = beta[..., None]
        h1 = (h1p[:, None] + beta_ * h10[:, None]) / scale[:, None, None]
        h2 = (h2p[:, None] + beta_ * h20[:, None]) / scale[:, None, None]
        t = (tp[:, None] + beta_ * t0[:, None]) - h1 * centre[:, None, 0:1] - h2 * centre[:, None, 1:2]
        valid &= approx | orthogonal_enough(h1, h2)
        r1, r2, ax, ay = orthonormal_pair(h1, h2)
        R = rotation_from_pair(r1, r2)

    valid &= ok[:, None]
    valid &= np.all(np.isfinite(R), axis=(-1, -2)) & np.all(np.isfinite(t), axis=-1)
    valid &= (ax > 0) & (ay > 0) & np.isfinite(ax) & np.isfinite(ay)
    nan = ~valid
    R = np.where(nan[..., None, None], np.nan, R)
    t = np.where(nan[..., None], np.nan, t)
    sc = np.where(nan[..., None], np.nan, np.stack([ax, ay], axis=-1))
    return BatchSolutions(rotation=R, translation=t, scale=sc, valid=valid, approximate=approx & valid)
