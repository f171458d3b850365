"""Weighted total-least-squares line fits."""

from __future__ import annotations

import numpy as np

from planecal.segmentation import kernels


def fit_line_tls(points: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray | None:
    """Weighted total-least-squares line through points.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        (u, v), px.
    weights : ndarray, shape (N,), optional
        Non-negative weights (default 1).

    Returns
    -------
    ndarray, shape (3,), or None
        The normalised line (a, b, c) minimising ``sum w (a u + b v + c)^2``, or None if fewer
        than two points carry weight or they coincide.
    """
    p = np.asarray(points, dtype=np.float64)
    w = np.ones(len(p)) if weights is None else np.asarray(weights, dtype=np.float64)
    sw = w.sum()
    if p.shape[0] < 2 or not np.isfinite(sw) or sw <= 0 or np.count_nonzero(w > 0) < 2:
        return None
    c = (w @ p) / sw
    d = p - c
    wd = d * w[:, None]
    sxx, syy, sxy = wd[:, 0] @ d[:, 0], wd[:, 1] @ d[:, 1], wd[:, 0] @ d[:, 1]
    # closed-form 2x2 eigen-decomposition: the normal is the minor axis of the scatter
    half_tr = 0.5 * (sxx + syy)
    disc = np.hypot(0.5 * (sxx - syy), sxy)
    major = half_tr + disc
    if not np.isfinite(major) or major <= 1e-12:
        return None
    phi = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # direction of the major axis
    n = np.array([-np.sin(phi), np.cos(phi)])
    return np.array([n[0], n[1], -(n @ c)])


def fit_line_robust(
    points: np.ndarray,
    weights: np.ndarray | None = None,
    init: np.ndarray | None = None,
    *,
    width: float = 2.5,
    n_iter: int = 6,
    compiled: bool | None = None,
) -> np.ndarray | None:
    """Iteratively reweighted TLS line fit with Tukey's biweight.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
    weights : ndarray, shape (N,), optional
        Prior weights (e.g. peak contrasts).
    init : ndarray, shape (3,), optional
        Starting line; default the plain weighted TLS fit.
    width : float
        Tukey constant, px: points farther than this from the line get zero weight. The
        first two iterations use 4x and 2x this width (graduated non-convexity).
    n_iter : int
        Iterations at the final width.
    compiled : bool, optional
        The compiled loop (:mod:`planecal.segmentation.kernels`, equal to rounding) or this
        array code, the reference (default: ``kernels.COMPILED``).

    Returns
    -------
    ndarray, shape (3,), or None
    """
    p = np.asarray(points, dtype=np.float64)
    w0 = np.ones(len(p)) if weights is None else np.asarray(weights, dtype=np.float64)
    line = fit_line_tls(p, w0) if init is None else np.asarray(init, dtype=np.float64)
    if line is None:
        return None
    if kernels.COMPILED if compiled is None else compiled:
        out = np.empty(3)
        kernels.robust_line(np.ascontiguousarray(p), np.ascontiguousarray(w0), np.ascontiguousarray(line),
                            float(width), int(n_iter), out)
        return out
    # graduated width: a starting line a few px off must not lock onto its own neighbourhood
    widths = [width * f for f in (4.0, 2.0)] + [width] * n_iter
    for wd in widths:
        r = (p @ line[:2] + line[2]) / wd
        tw = np.where(np.abs(r) < 1.0, (1.0 - r**2) ** 2, 0.0)
        new = fit_line_tls(p, w0 * tw)
        if new is None:
            break
        if new[:2] @ line[:2] < 0:
            new = -new
        # np.allclose(new, line, rtol=1e-5, atol=1e-9), written out: it is called thousands of times per image
        if wd == width and bool(np.all(np.abs(new - line) <= 1e-9 + 1e-5 * np.abs(line))):
            line = new
            break
        line = new
    return line
