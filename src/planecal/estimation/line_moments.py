"""The inlier lines reduced to their points' moments: cost, residuals and Jacobian per line in O(lines).

The refinement's residual of point ``p`` of line ``l`` is ``r = psi_l . (p, 1)``, with ``psi_l =
(A, B, C) / sqrt(A^2 + B^2)`` the line the calibration predicts for the line's plane
(:mod:`planecal.estimation.refine`). ``r`` is affine in ``p``, so everything the diagnostics take
from a line's points (its sum of squares, its gradient and Gauss-Newton block ``J_l^T J_l``, the
offset and tilt of its residuals) depends on the points only through their count ``k``,
centroid ``c`` and scatter about ``c``. The scatter is kept in the points' own principal axes
``(u, v)`` (``u`` along the line): with ``p = c + alpha u + beta v``,

    r = r_c + alpha a_u + beta a_v,     r_c = psi . (c, 1),  a_u = psi_12 . u,  a_v = psi_12 . v,

so ``sum r^2 = k r_c^2 + S_uu a_u^2 + 2 S_uv a_u a_v + S_vv a_v^2`` (``S`` the second moments of
``alpha, beta``) without the cancellation of raw moments, and the same for ``J^T J`` and ``J^T r``
with the gradients ``j_c, j_u, j_v`` of ``r_c, a_u, a_v``. The points are read once; each
evaluation at a calibration then costs O(lines), not O(points).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration
from planecal.geometry import skew


@dataclass(frozen=True)
class LineMoments:
    """Moments of the points of each usable line measurement.

    Attributes
    ----------
    index : (L,) int
        Position of each line in the measurements it was built from (lines without a usable
        plane or without a finite point are left out, as :func:`planecal.estimation.refine.stack_lines`
        leaves them out).
    n : (L, 3), d : (L,)
        The line's marker-frame plane, unit normal.
    k : (L,) int
        Finite points of the line.
    centre : (L, 2)
        Their centroid, px.
    u, v : (L, 2)
        Their principal direction (along the line) and its perpendicular (``v`` = ``u`` turned
        by +90 degrees).
    s_uu, s_uv, s_vv : (L,)
        Second moments (px^2) of the points' coordinates ``alpha`` along ``u`` and ``beta`` along ``v``
        about the centroid.
    half_length : (L,)
        Half the extent of the points along ``u``, px.
    basis : (L, 3, 3)
        Rows ``(c, 1)``, ``(u, 0)``, ``(v, 0)``: ``basis @ psi`` is ``(r_c, a_u, a_v)``.
    weights : (L, 3, 3)
        ``[[k, 0, 0], [0, S_uu, S_uv], [0, S_uv, S_vv]]``: the line's sum of squares is
        ``x^T weights x`` with ``x = (r_c, a_u, a_v)``.
    """

    index: np.ndarray
    n: np.ndarray
    d: np.ndarray
    k: np.ndarray
    centre: np.ndarray
    u: np.ndarray
    v: np.ndarray
    s_uu: np.ndarray
    s_uv: np.ndarray
    s_vv: np.ndarray
    half_length: np.ndarray
    basis: np.ndarray
    weights: np.ndarray

    def __len__(self) -> int:
        return len(self.k)

    @property
    def n_points(self) -> int:
        return int(self.k.sum())

    def subset(self, sel) -> LineMoments:
        """The lines ``sel`` (a boolean mask or indices over the L lines)."""
        return LineMoments(*(getattr(self, f)[sel] for f in self.__dataclass_fields__))

    def own_line_rms(self) -> np.ndarray:
        """RMS distance (px) of each line's points to their own total-least-squares line, (L,);
        NaN with fewer than 3 points."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.k >= 3, np.sqrt(np.maximum(self.s_vv, 0.0) / self.k), np.nan)

    @classmethod
    def from_points(cls, planes, points, max_points: int | None = None) -> LineMoments:
        """Moments of each measurement's points.

        Parameters
        ----------
        planes : (K, 4)
            Marker-frame plane of each measurement.
        points : list of K arrays (k_i, 2)
            Its points, px.
        max_points : int, optional
            Keep at most this many points per line, evenly spaced along the input order (as
            the jackknife's refits do: :func:`planecal.trust.uncertainty.thin`).
        """
        planes = np.asarray(planes, float).reshape(-1, 4)
        if len(points) != len(planes):
            raise ValueError(f"LineMoments: {len(planes)} planes but {len(points)} point arrays")
        arrays = [np.asarray(p, float).reshape(-1, 2) for p in points]
        counts = np.array([len(p) for p in arrays], int)
        P = np.concatenate(arrays) if len(arrays) else np.zeros((0, 2))
        if max_points is not None and np.any(counts > max_points):
            sel = thin_index(counts, max_points)
            P, counts = P[sel], np.minimum(counts, max_points)
        x, y = P[:, 0].copy(), P[:, 1].copy()  # columns: numpy reduces a length-2 axis slowly
        nrm = np.linalg.norm(planes[:, :3], axis=1)
        usable = np.all(np.isfinite(planes), axis=1) & (nrm > 1e-12)
        if not (usable.all() and np.isfinite(x.sum() + y.sum())):  # the common case skips the masks
            owner = np.repeat(np.arange(len(arrays)), counts)
            keep = np.isfinite(x) & np.isfinite(y) & usable[owner]
            x, y, owner = x[keep], y[keep], owner[keep]
            counts = np.bincount(owner, minlength=len(arrays))
        lines = np.flatnonzero(counts > 0)
        k = counts[lines]
        if len(k) == 0:
            z, z2, z33 = np.zeros(0), np.zeros((0, 2)), np.zeros((0, 3, 3))
            return cls(lines, np.zeros((0, 3)), z, k, z2, z2, z2, z, z, z, z, z33, z33)
        # the points are grouped by line (concatenated in line order): reduceat sums each line
        start = np.concatenate([[0], np.cumsum(k)[:-1]])
        cx, cy = np.add.reduceat(x, start) / k, np.add.reduceat(y, start) / k
        ex, ey = x - np.repeat(cx, k), y - np.repeat(cy, k)
        sxx, sxy, syy = (np.add.reduceat(q, start) for q in (ex * ex, ex * ey, ey * ey))
        phi = 0.5 * np.arctan2(2 * sxy, sxx - syy)  # the major axis of the 2x2 scatter
        ux, uy = np.cos(phi), np.sin(phi)
        uxp, uyp = np.repeat(ux, k), np.repeat(uy, k)
        al = ex * uxp + ey * uyp
        be = ey * uxp - ex * uyp
        half = 0.5 * (np.maximum.reduceat(al, start) - np.minimum.reduceat(al, start))
        s_uu, s_uv, s_vv = (np.add.reduceat(q, start) for q in (al * al, al * be, be * be))
        n = planes[lines, :3] / nrm[lines, None]
        d = planes[lines, 3] / nrm[lines]
        basis = np.zeros((len(k), 3, 3))
        basis[:, 0] = np.stack([cx, cy, np.ones(len(k))], -1)
        basis[:, 1, :2] = np.stack([ux, uy], -1)
        basis[:, 2, :2] = np.stack([-uy, ux], -1)
        weights = np.zeros((len(k), 3, 3))
        weights[:, 0, 0] = k
        weights[:, 1, 1], weights[:, 1, 2], weights[:, 2, 1], weights[:, 2, 2] = s_uu, s_uv, s_uv, s_vv
        return cls(index=lines, n=n, d=d, k=k, centre=basis[:, 0, :2].copy(), u=basis[:, 1, :2].copy(),
                   v=basis[:, 2, :2].copy(), s_uu=s_uu, s_uv=s_uv, s_vv=s_vv, half_length=half, basis=basis,
                   weights=weights)


def thin(points, k: int) -> np.ndarray:
    """At most ``k`` of the points (m, 2), evenly spaced along their order."""
    p = np.asarray(points, float).reshape(-1, 2)
    if len(p) <= k:
        return p
    return p[np.linspace(0, len(p) - 1, k).round().astype(int)]


def thin_index(counts, k: int) -> np.ndarray:
    """Indices into the concatenation of arrays of ``counts`` (L,) points each that select
    :func:`thin` of every array (the same points, for all lines at once)."""
    counts = np.asarray(counts, int)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int)
    long = counts > k
    cols = np.arange(k)
    idx = start[:, None] + cols[None, :]
    keep = cols[None, :] < counts[:, None]
    # linspace(0, m - 1, k) is arange(k) * ((m - 1) / (k - 1)), its last point set to m - 1
    spaced = cols[None, :] * ((counts[long] - 1) / (k - 1))[:, None]
    spaced[:, -1] = counts[long] - 1
    idx[long] = start[long, None] + spaced.round().astype(int)
    return idx[keep]


@dataclass(frozen=True)
class LineTerms:
    """The residuals of each line at one calibration and their gradients over (delta, t, ax, ay).

    ``values`` (L, 3): ``r_c``, the residual at the centroid (the mean residual, px), and ``a_u``,
    ``a_v``, its change per px along ``u`` (the tilt) and along ``v``; ``grads`` (L, 3, 8) their
    gradients.
    """

    values: np.ndarray
    grads: np.ndarray

    @property
    def r_c(self) -> np.ndarray:
        return self.values[:, 0]

    @property
    def a_u(self) -> np.ndarray:
        return self.values[:, 1]

    @property
    def a_v(self) -> np.ndarray:
        return self.values[:, 2]


def line_terms(cal: Calibration, lm: LineMoments) -> LineTerms:
    """:class:`LineTerms` of every line at ``cal``; the derivatives of
    :func:`planecal.estimation.refine.residuals_and_jacobian` taken per line."""
    return line_terms_at(cal.rotation, cal.translation, cal.scale, lm)


def line_terms_at(R, t, scale, lm: LineMoments, *, planes=None, extra=None) -> LineTerms:
    """:func:`line_terms` at ``R`` (3, 3), ``t`` (3,), ``scale`` (2,).

    ``planes``: ``(n (L, 3), d (L,))``, the lines' marker-frame planes (unit normals) instead of
    ``lm``'s (the unknown-plane refinement's, which move with its plane). ``extra``: derivatives
    (L, 3, E) of each line's ``(A, B, C)`` over further parameters, whose gradients are appended
    to the 8 (``grads`` is then (L, 3, 8 + E)).
    """
    ax, ay = scale
    n, d = (lm.n, lm.d) if planes is None else planes
    L = len(n)
    nr = n @ R[:, :2]
    psi = np.empty((L, 3))
    psi[:, 0] = ax * nr[:, 0]
    psi[:, 1] = ay * nr[:, 1]
    psi[:, 2] = n @ t + d
    g = np.sqrt(psi[:, 0] ** 2 + psi[:, 1] ** 2)
    psi /= g[:, None]
    # dl/dtheta, rows A, B, C over (delta, t, ax, ay): dA/ddelta = ax (r1 x n) = -ax n [r1]x, ...
    dl = np.zeros((L, 3, 8 + (0 if extra is None else extra.shape[2])))
    if extra is not None:
        dl[:, :, 8:] = extra
    rot = n @ np.concatenate([ax * skew(R[:, 0]), ay * skew(R[:, 1])], 1)
    dl[:, 0, 0:3] = -rot[:, 0:3]
    dl[:, 1, 0:3] = -rot[:, 3:6]
    dl[:, 0, 6] = nr[:, 0]
    dl[:, 1, 7] = nr[:, 1]
    dl[:, 2, 3:6] = n
    values = (lm.basis @ psi[:, :, None])[:, :, 0]
    # d(w . psi)/dtheta = (w - (w . psi) (psi_1, psi_2, 0)) / g . dl, since dpsi/dl = (I - psi (psi_1, psi_2, 0)^T) / g
    Q = lm.basis.copy()
    Q[:, :, :2] -= values[:, :, None] * psi[:, None, :2]
    Q /= g[:, None, None]
    return LineTerms(values, Q @ dl)


def line_blocks(lm: LineMoments, terms: LineTerms):
    """Per-line sum of squared residuals (L,), gradient ``J_l^T r_l`` (L, 8) and Gauss-Newton
    block ``J_l^T J_l`` (L, 8, 8)."""
    wx = (lm.weights @ terms.values[:, :, None])[:, :, 0]
    cost = np.sum(terms.values * wx, 1)
    gt = np.swapaxes(terms.grads, 1, 2)
    grad = (gt @ wx[:, :, None])[:, :, 0]
    H = gt @ (lm.weights @ terms.grads)
    return cost, grad, H


def total_blocks(lm: LineMoments, terms: LineTerms):
    """:func:`line_blocks` summed over the lines: cost (float), gradient (8,), ``J^T J`` (8, 8)."""
    wx = (lm.weights @ terms.values[:, :, None])[:, :, 0]
    cost = float(np.sum(terms.values * wx))
    grad = np.einsum("lci,lc->i", terms.grads, wx)
    H = np.einsum("lci,lcj->ij", terms.grads, lm.weights @ terms.grads)
    return cost, grad, H
