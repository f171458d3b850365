"""Compiled loops of the detector's line fits (numba; :mod:`planecal.segmentation.kernels` loads
them): the weighted TLS and robust line fits, the sub-pixel echo points and the whole per-line
refinement of :func:`planecal.segmentation.detect._refine`. The array code stays the reference.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba: a dependency, but the array code is kept for machines without it
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is absent
    njit = None

# the robust fit's iterations inside the kernels: a typed int, not a literal 6, so that these calls
# use robust_line's one compiled specialisation (the Python caller passes an int64)
_ROBUST_ITERATIONS = np.int64(6)


# ----------------------------------------------------------------------------- line fits
def tls_line(P, w, out):
    """Weighted total-least-squares line of points ``P`` (N, 2) with weights ``w`` (N,) into
    ``out`` (3,) (as :func:`planecal.segmentation.fitting.fit_line_tls`); False where that
    returns None."""
    N = P.shape[0]
    sw = 0.0
    npos = 0
    for i in range(N):
        sw += w[i]
        if w[i] > 0:
            npos += 1
    if N < 2 or not math.isfinite(sw) or sw <= 0 or npos < 2:
        return False
    cx = 0.0
    cy = 0.0
    for i in range(N):
        cx += w[i] * P[i, 0]
        cy += w[i] * P[i, 1]
    cx /= sw
    cy /= sw
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for i in range(N):
        dx, dy = P[i, 0] - cx, P[i, 1] - cy
        sxx += w[i] * dx * dx
        syy += w[i] * dy * dy
        sxy += w[i] * dx * dy
    half_tr = 0.5 * (sxx + syy)
    disc = math.hypot(0.5 * (sxx - syy), sxy)
    major = half_tr + disc
    if not math.isfinite(major) or major <= 1e-12:
        return False
    phi = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    n0, n1 = -math.sin(phi), math.cos(phi)
    out[0], out[1], out[2] = n0, n1, -(n0 * cx + n1 * cy)
    return True


def robust_line(P, w0, init, width, n_iter, out):
    """:func:`planecal.segmentation.fitting.fit_line_robust` from ``init`` (3,) into ``out``;
    False where it returns None."""
    N = P.shape[0]
    line = np.empty(3)
    new = np.empty(3)
    tw = np.empty(N)
    for j in range(3):
        line[j] = init[j]
    for it in range(2 + n_iter):
        wd = width * 4.0 if it == 0 else (width * 2.0 if it == 1 else width)
        for i in range(N):
            r = (P[i, 0] * line[0] + P[i, 1] * line[1] + line[2]) / wd
            tw[i] = w0[i] * ((1.0 - r * r) ** 2 if abs(r) < 1.0 else 0.0)
        if not tls_line(P, tw, new):
            break
        if new[0] * line[0] + new[1] * line[1] < 0:
            for j in range(3):
                new[j] = -new[j]
        done = wd == width
        for j in range(3):
            if abs(new[j] - line[j]) > 1e-9 + 1e-5 * abs(line[j]):
                done = False
        for j in range(3):
            line[j] = new[j]
        if done:
            break
    for j in range(3):
        out[j] = line[j]
    return True


# ----------------------------------------------------------------------------- echo points
def echo_points(smooth, mask, steep, a, b, c, ulo, uhi, hw, noise, min_contrast, uv_out, contrast_out):
    """The centre-of-gravity echo point of each scan column ``ulo..uhi`` (rows when ``steep``:
    ``smooth`` and ``mask`` are then read transposed) across the line ``(a, b, c)`` (already
    swapped for a steep line), as :func:`planecal.segmentation.subpixel.echo_points`; returns the
    number of points written to ``uv_out`` (n, 2) and ``contrast_out`` (n,)."""
    H = smooth.shape[1] if steep else smooth.shape[0]
    n = uhi - ulo + 1
    m = 2 * hw + 1
    prof = np.empty((n, m))
    valid = np.zeros((n, m), np.bool_)
    vv0 = np.empty(n, np.int64)
    lo_f = np.empty(n)
    hi_f = np.empty(n)
    nf = max(1, m // 8)
    for k in range(n):
        u = ulo + k
        vl = -(a * u + c) / b
        v0 = int(np.rint(vl)) - hw
        vv0[k] = v0
        for j in range(m):
            v = v0 + j
            inside = 0 <= v < H
            vc = min(max(v, 0), H - 1)
            if steep:
                prof[k, j] = smooth[u, vc]
                valid[k, j] = inside and mask[u, vc]
            else:
                prof[k, j] = smooth[vc, u]
                valid[k, j] = inside and mask[vc, u]
        # the two ends of the window (both flanks are darker than an echo)
        s0 = 0.0
        c0 = 0
        s1 = 0.0
        c1 = 0
        for j in range(nf):
            if valid[k, j]:
                s0 += prof[k, j]
                c0 += 1
            if valid[k, m - nf + j]:
                s1 += prof[k, m - nf + j]
                c1 += 1
        lo_f[k] = s0 / c0 if c0 > 0 else np.nan
        hi_f[k] = s1 / c1 if c1 > 0 else np.nan
    lo_r = _running_nanmean(lo_f, m)
    hi_r = _running_nanmean(hi_f, m)
    count = 0
    for k in range(n):
        lo, hi = lo_r[k], hi_r[k]
        if math.isnan(lo):
            base = hi
        elif math.isnan(hi):
            base = lo
        else:
            base = max(lo, hi)
        if math.isnan(base):
            continue  # the array code's peak is NaN there: no point
        best = -np.inf
        kk = 0
        for j in range(m):
            if valid[k, j]:
                x = prof[k, j] - base
                if x > best:
                    best = x
                    kk = j
        if not (math.isfinite(best) and kk > 0 and kk < m - 1 and best / noise >= min_contrast):
            continue
        level = 0.5 * best
        # the contiguous run above half the peak, around the peak
        left = kk
        while left - 1 >= 0 and valid[k, left - 1] and prof[k, left - 1] - base > level:
            left -= 1
        right = kk
        while right + 1 < m and valid[k, right + 1] and prof[k, right + 1] - base > level:
            right += 1
        sw = 0.0
        sv = 0.0
        for j in range(left, right + 1):
            wgt = prof[k, j] - base - level
            sw += wgt
            sv += wgt * (vv0[k] + j)
        if not sw > 0:
            continue
        if steep:
            uv_out[count, 0] = sv / sw
            uv_out[count, 1] = ulo + k
        else:
            uv_out[count, 0] = ulo + k
            uv_out[count, 1] = sv / sw
        contrast_out[count] = best / noise
        count += 1
    return count


def _orient_line(line):
    """``line`` scaled to ``a^2 + b^2 = 1`` with ``b > 0`` (or ``a > 0`` when ``b = 0``), in place
    (:func:`planecal.segmentation.detect._orient`)."""
    nn = math.sqrt(line[0] * line[0] + line[1] * line[1])
    for j in range(3):
        line[j] /= nn
    if line[1] < 0 or (line[1] == 0 and line[0] < 0):
        for j in range(3):
            line[j] = -line[j]


def _argsort_stable(x):
    """The indices that sort ``x`` (1-D) stably, ``numpy.argsort(x, kind="stable")``: a bottom-up
    merge sort (numba's own argsort costs seconds to compile)."""
    n = x.size
    idx = np.arange(n)
    tmp = np.empty(n, np.int64)
    width = 1
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            i, j, k = lo, mid, lo
            while i < mid and j < hi:
                if x[idx[j]] < x[idx[i]]:
                    tmp[k] = idx[j]
                    j += 1
                else:
                    tmp[k] = idx[i]
                    i += 1
                k += 1
            while i < mid:
                tmp[k] = idx[i]
                i += 1
                k += 1
            while j < hi:
                tmp[k] = idx[j]
                j += 1
                k += 1
        idx, tmp = tmp, idx
        width *= 2
    return idx


def _heaviest_run_of(t, w, max_gap):
    """(t_lo, t_hi) of the run of sorted ``t`` (gaps <= max_gap) with the largest total weight,
    the first of equal ones (:func:`planecal.segmentation.detect._heaviest_run`)."""
    order = _argsort_stable(t)
    best = -np.inf
    lo = hi = 0.0
    start = 0
    mass = 0.0
    n = t.size
    for i in range(n):
        mass += w[order[i]]
        if i == n - 1 or t[order[i + 1]] - t[order[i]] > max_gap:
            if mass > best:
                best = mass
                lo, hi = t[order[start]], t[order[i]]
            start = i + 1
            mass = 0.0
    return lo, hi


def refine_line(smooth, mask, noise, line0, t0, t1, halfwidth, min_contrast, inlier_px, max_gap, pts_out, con_out,
                line_out, seg_out):
    """:func:`planecal.segmentation.detect._refine` up to the candidate's checks: two rounds of
    sub-pixel points, robust re-fit, inliers and their heaviest run, then the final fit, the
    points in order along the line and the segment. Returns the number of points (their
    coordinates and contrasts in ``pts_out``, ``con_out``; the line and segment in ``line_out``,
    ``seg_out``), or -1 where the array code returns None before its length and coverage checks."""
    H0, W0 = smooth.shape
    line = line0.copy()
    _orient_line(line)
    hw = int(math.ceil(halfwidth))
    cap = max(H0, W0) + 1
    uv = np.empty((cap, 2))
    con = np.empty(cap)
    new = np.empty(3)
    n = 0
    ta, tb = t0, t1
    for _ in range(2):
        a, b, c = line[0], line[1], line[2]
        steep = abs(a) > abs(b)
        W = H0 if steep else W0
        if steep:
            a, b = b, a
        lo_t, hi_t = min(ta, tb), max(ta, tb)
        # the scan columns the t range covers (planecal.segmentation.subpixel._point_at)
        if steep:
            p0u, p1u = -c * a + lo_t * b, -c * a + hi_t * b
        else:
            p0u, p1u = -c * a + lo_t * -b, -c * a + hi_t * -b
        ulo = max(int(math.ceil(min(p0u, p1u) - 0.5)), 0)
        uhi = min(int(math.floor(max(p0u, p1u) + 0.5)), W - 1)
        if uhi < ulo:
            return -1
        k = echo_points(smooth, mask, steep, a, b, c, ulo, uhi, hw, noise, min_contrast, uv, con)
        if k < 3:
            return -1
        if not robust_line(uv[:k], con[:k], line, inlier_px, _ROBUST_ITERATIONS, new):
            return -1
        for j in range(3):
            line[j] = new[j]
        _orient_line(line)
        n = 0
        for i in range(k):
            if abs(line[0] * uv[i, 0] + line[1] * uv[i, 1] + line[2]) < inlier_px:
                pts_out[n, 0], pts_out[n, 1] = uv[i, 0], uv[i, 1]
                con_out[n] = con[i]
                n += 1
        if n < 3:
            return -1
        t = np.empty(n)
        for i in range(n):
            t[i] = pts_out[i, 0] * -line[1] + pts_out[i, 1] * line[0]
        ta, tb = _heaviest_run_of(t, con_out[:n], max(3.0, 0.25 * max_gap))
        m = 0
        for i in range(n):
            if t[i] >= ta and t[i] <= tb:
                pts_out[m, 0], pts_out[m, 1] = pts_out[i, 0], pts_out[i, 1]
                con_out[m] = con_out[i]
                m += 1
        n = m
    if n < 3:
        return -1
    if not robust_line(pts_out[:n], con_out[:n], line, inlier_px, _ROBUST_ITERATIONS, new):
        return -1
    for j in range(3):
        line[j] = new[j]
    _orient_line(line)
    t = np.empty(n)
    for i in range(n):
        t[i] = pts_out[i, 0] * -line[1] + pts_out[i, 1] * line[0]
    order = _argsort_stable(t)
    P = pts_out[:n].copy()
    C = con_out[:n].copy()
    for i in range(n):
        pts_out[i, 0], pts_out[i, 1] = P[order[i], 0], P[order[i], 1]
        con_out[i] = C[order[i]]
    fx, fy = -line[2] * line[0], -line[2] * line[1]
    dx, dy = -line[1], line[0]
    t_first, t_last = t[order[0]], t[order[n - 1]]
    seg_out[0, 0], seg_out[0, 1] = fx + t_first * dx, fy + t_first * dy
    seg_out[1, 0], seg_out[1, 1] = fx + t_last * dx, fy + t_last * dy
    axis = 1 if abs(line[0]) > abs(line[1]) else 0
    if seg_out[0, axis] > seg_out[1, axis]:
        for j in range(2):
            seg_out[0, j], seg_out[1, j] = seg_out[1, j], seg_out[0, j]
        for i in range(n // 2):
            q = n - 1 - i
            pts_out[i, 0], pts_out[q, 0] = pts_out[q, 0], pts_out[i, 0]
            pts_out[i, 1], pts_out[q, 1] = pts_out[q, 1], pts_out[i, 1]
            con_out[i], con_out[q] = con_out[q], con_out[i]
    for j in range(3):
        line_out[j] = line[j]
    return n


def _running_nanmean(x, width):
    """Centred moving average over ``width`` samples, ignoring NaN (as the array code's)."""
    n = x.size
    c = np.zeros(n + 1)
    cnt = np.zeros(n + 1, np.int64)
    for i in range(n):
        ok = not math.isnan(x[i])
        c[i + 1] = c[i] + (x[i] if ok else 0.0)
        cnt[i + 1] = cnt[i] + (1 if ok else 0)
    h = width // 2
    out = np.empty(n)
    for i in range(n):
        lo = min(max(i - h, 0), n)
        hi = min(max(i + h + 1, 0), n)
        k = cnt[hi] - cnt[lo]
        out[i] = (c[hi] - c[lo]) / k if k > 0 else np.nan
    return out


if njit is not None:
    _jit = njit(cache=True, error_model="numpy")
    tls_line = _jit(tls_line)
    robust_line = _jit(robust_line)
    _running_nanmean = _jit(_running_nanmean)
    echo_points = _jit(echo_points)
    _orient_line = _jit(_orient_line)
    _argsort_stable = _jit(_argsort_stable)
    _heaviest_run_of = _jit(_heaviest_run_of)
    refine_line = _jit(refine_line)
