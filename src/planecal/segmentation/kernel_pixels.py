"""Compiled per-pixel and per-point loops of the detector (numba; :mod:`planecal.segmentation.kernels`
loads them): the ridge measure, its non-maximum suppression and flank test
(:func:`planecal.segmentation.enhance.ridge_points`, float32 as the array code), numpy's median
by quickselect, the frame's fill and the Hough transform's vote withdrawal.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba: a dependency, but the array code is kept for machines without it
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is absent
    njit = None


# ----------------------------------------------------------------------------- ridge points
def ridge_measure(hxx, hyy, hxy, mask, scale, thresh, r_out, cand_out):
    """Per pixel the ridge measure ``r = max(disc - half_tr - |half_tr + disc|, 0)`` (float32, as
    :func:`planecal.segmentation.enhance.ridge_points`) into ``r_out`` and the flat indices of
    the pixels passing the pre-threshold ``r * scale > thresh`` inside ``mask`` into
    ``cand_out``; returns their number."""
    H, W = hxx.shape
    half = np.float32(0.5)
    quarter = np.float32(0.25)
    zero = np.float32(0.0)
    n = 0
    for v in range(H):
        for u in range(W):
            a, b, c = hxx[v, u], hyy[v, u], hxy[v, u]
            ht = half * (a + b)
            dd = a - b
            disc = np.float32(math.sqrt(quarter * (dd * dd) + c * c))
            r = disc - ht - abs(ht + disc)
            if r < zero:
                r = zero
            r_out[v, u] = r
            if mask[v, u] and r * scale > thresh:
                cand_out[n] = v * W + u
                n += 1
    return n


def ridge_nms(r, cv_, cu_, du, dv):
    """Non-maximum suppression across the ridge: whether each candidate's measure is at least its
    neighbour's at ``+ (du, dv)`` and above the one at ``- (du, dv)`` (zero outside the frame)."""
    H, W = r.shape
    n = cv_.shape[0]
    keep = np.zeros(n, np.bool_)
    for k in range(n):
        v, u = cv_[k], cu_[k]
        c0 = r[v, u]
        vp, up = v + dv[k], u + du[k]
        vm, um = v - dv[k], u - du[k]
        rp = r[vp, up] if 0 <= vp < H and 0 <= up < W else np.float32(0.0)
        rm = r[vm, um] if 0 <= vm < H and 0 <= um < W else np.float32(0.0)
        keep[k] = c0 >= rp and c0 > rm
    return keep


# ----------------------------------------------------------------------------- medians
def _select(a, k):
    """The k-th smallest of ``a`` (reordered in place; Hoare's quickselect, middle pivot)."""
    lo, hi = 0, a.size - 1
    while lo < hi:
        pivot = a[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return a[k]


def _median(a):
    """numpy's median of a finite float64 array (reordered in place): the middle value, or the
    mean of the two middle values (their sum halved, as ``numpy.mean`` of two)."""
    n = a.size
    m = _select(a, n // 2)
    if n % 2:
        return m
    lo = a[0]
    for i in range(1, n // 2):  # the largest of the lower half (quickselect left it below n // 2)
        if a[i] > lo:
            lo = a[i]
    return (lo + m) / 2.0


def mad_std(x):
    """``1.4826 * median(|x - median(x)|)`` of a finite array (x converted to float64), as
    :func:`planecal.segmentation.enhance.robust_std` computes it; NaN for an empty array."""
    n = x.size
    if n == 0:
        return np.nan
    a = np.empty(n)
    for i in range(n):
        a[i] = x[i]
    med = _median(a.copy())
    for i in range(n):
        a[i] = abs(a[i] - med)
    return 1.4826 * _median(a)


def masked_mad_std(a, b, idx):
    """:func:`mad_std` of ``(a - b)`` (float32 differences) at the flat indices ``idx``."""
    fa, fb = a.ravel(), b.ravel()
    n = idx.size
    d = np.empty(n, np.float32)
    for i in range(n):
        d[i] = fa[idx[i]] - fb[idx[i]]
    return mad_std(d)


def fill_outside(image, mask, fill, out):
    """``out = where(mask, image, fill)`` as float32 (the frame with the fan's median outside it)."""
    fi, fm, fo = image.ravel(), mask.ravel(), out.ravel()
    for i in range(fi.size):
        fo[i] = np.float32(fi[i]) if fm[i] else fill


def ridge_flank(g, vv, uu, nu, nv, d, noise, min_contrast, contrast_out):
    """The flank test of :func:`planecal.segmentation.enhance.ridge_points` (float32 as the array
    code: both sides ``d`` px away along the normal ``(nu, nv)`` darker by ``min_contrast``
    noise units); the contrasts into ``contrast_out``, returns the mask of the points passing."""
    H, W = g.shape
    n = vv.shape[0]
    ok = np.zeros(n, np.bool_)
    d32 = np.float32(d)
    for k in range(n):
        u, v = uu[k], vv[k]
        su = np.float64(d32 * nu[k])
        sv = np.float64(d32 * nv[k])
        up = int(min(max(np.rint(u + su), 0.0), W - 1.0))
        vp = int(min(max(np.rint(v + sv), 0.0), H - 1.0))
        um = int(min(max(np.rint(u - su), 0.0), W - 1.0))
        vm = int(min(max(np.rint(v - sv), 0.0), H - 1.0))
        gp, gm = g[vp, up], g[vm, um]
        c = (g[v, u] - (gp if gp >= gm else gm)) / noise
        contrast_out[k] = c
        ok[k] = c >= min_contrast
    return ok


# ----------------------------------------------------------------------------- Hough
def hough_withdraw(acc, cells, w, gone, tmp):
    """``acc -= bincount(cells[gone].ravel(), w[gone].ravel())`` in place, the withdrawn votes
    summed per cell in the same order first (``tmp``: zeros of ``acc``'s size, left zero)."""
    n, m = cells.shape
    for i in range(n):
        if gone[i]:
            for j in range(m):
                tmp[cells[i, j]] += w[i]
    for i in range(n):
        if gone[i]:
            for j in range(m):
                c = cells[i, j]
                if tmp[c] != 0.0:
                    acc[c] -= tmp[c]
                    tmp[c] = 0.0


if njit is not None:
    _jit = njit(cache=True, error_model="numpy")
    ridge_measure = _jit(ridge_measure)
    ridge_nms = _jit(ridge_nms)
    _select = _jit(_select)
    _median = _jit(_median)
    mad_std = _jit(mad_std)
    masked_mad_std = _jit(masked_mad_std)
    fill_outside = _jit(fill_outside)
    ridge_flank = _jit(ridge_flank)
    hough_withdraw = _jit(hough_withdraw)
