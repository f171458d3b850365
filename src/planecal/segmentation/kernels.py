"""The plane-echo detector's inner loops compiled (numba, optional).

The array code stays the reference (and the path with ``PLANECAL_COMPILED=0``): the sub-pixel
echo points (:func:`planecal.segmentation.subpixel.echo_points`), the robust line fit
(:func:`planecal.segmentation.fitting.fit_line_robust`), PEARL's re-labelling, label deletion and
re-fitting (:func:`planecal.segmentation.pearl.pearl`) and the ridge points' per-pixel tests
(:func:`planecal.segmentation.enhance.ridge_points`). Each is written here as loops over the
pixels or points, the same steps with the same tests and tolerances; the array code spends most
of a frame's 40 ms in the per-call overhead of some 3,000 numpy calls on arrays of a few hundred
elements. The results equal the array code's to rounding (sums in another order); the test suite
checks them against it.

Compiled with ``cache=True`` under the machine-wide lock of the other kernels
(:func:`planecal.solvers.batch_kernel.load_or_defer`), as one kernel set ``segmentation``.
"""

from __future__ import annotations

import math
import os

import numpy as np

try:  # numba: a dependency, but the array code is kept for machines without it
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is absent
    njit = None

#: Whether the compiled loops can be used.
AVAILABLE = njit is not None
#: Whether the detector uses them by default (numba installed and ``PLANECAL_COMPILED`` not "0").
COMPILED = AVAILABLE and os.environ.get("PLANECAL_COMPILED", "1") != "0"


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
        if not robust_line(uv[:k], con[:k], line, inlier_px, 6, new):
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
    if not robust_line(pts_out[:n], con_out[:n], line, inlier_px, 6, new):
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


# ----------------------------------------------------------------------------- PEARL
def neighbour_graph(pix, radius):
    """Neighbour lists (CSR: ``start`` (N + 1,), ``nbr``) of integer positions ``pix`` (N, 2)
    within Chebyshev distance ``radius``, and the pairs (E, 2) in the order of
    :func:`planecal.segmentation.pearl.neighbour_pairs`."""
    N = pix.shape[0]
    lo0, lo1 = pix[0, 0], pix[0, 1]
    hi0, hi1 = pix[0, 0], pix[0, 1]
    for i in range(N):
        lo0, lo1 = min(lo0, pix[i, 0]), min(lo1, pix[i, 1])
        hi0, hi1 = max(hi0, pix[i, 0]), max(hi1, pix[i, 1])
    W = hi0 - lo0 + 2 * radius + 1
    H = hi1 - lo1 + 2 * radius + 1
    grid = -np.ones((H, W), np.int64)
    for i in range(N):
        grid[pix[i, 1] - lo1 + radius, pix[i, 0] - lo0 + radius] = i
    # pass 1: the pairs, in the array code's order (offset by offset, points in order)
    cap = N * (2 * radius + 1) * (radius + 1)
    pairs = np.empty((cap, 2), np.int64)
    E = 0
    for dv in range(0, radius + 1):
        for du in range(-radius, radius + 1):
            if dv == 0 and du <= 0:
                continue
            for i in range(N):
                j = grid[pix[i, 1] - lo1 + radius + dv, pix[i, 0] - lo0 + radius + du]
                if j >= 0:
                    pairs[E, 0] = i
                    pairs[E, 1] = j
                    E += 1
    return pairs[:E].copy()


def pearl_fit(P, w, proposals, sigma, outlier_cost, label_cost, normals, use_normals, orientation_tol, lam, pairs,
              colour, max_iter, models_out, labels_out, energy_out):
    """PEARL (:func:`planecal.segmentation.pearl.pearl`) after its set-up: ``proposals`` (K, 3),
    ``pairs`` (E, 2) the neighbour pairs (empty when ``lam`` is 0), ``colour`` (N,) each point's
    class of the re-labelling sweeps (0 for all when ``lam`` is 0). Writes the final models
    (K, 3), each point's label (0: outlier, k + 1: model k) and the energy history; returns
    ``(iterations, history length)``."""
    N = P.shape[0]
    K = proposals.shape[0]
    K1 = K + 1
    models = models_out
    for k in range(K):
        for j in range(3):
            models[k, j] = proposals[k, j]
    D = np.empty((N, K1))
    for i in range(N):
        D[i, 0] = w[i] * outlier_cost
    col = np.empty(N)
    for k in range(K):
        _data_column(P, w, sigma, normals, use_normals, orientation_tol, models[k], col)
        for i in range(N):
            D[i, k + 1] = col[i]
    # neighbours (CSR) for the smoothness term
    E = pairs.shape[0]
    deg = np.zeros(N, np.int64)
    for e in range(E):
        deg[pairs[e, 0]] += 1
        deg[pairs[e, 1]] += 1
    start = np.zeros(N + 1, np.int64)
    for i in range(N):
        start[i + 1] = start[i] + deg[i]
    fill = start[:N].copy()
    nbr = np.empty(max(2 * E, 1), np.int64)
    for e in range(E):
        a, b = pairs[e, 0], pairs[e, 1]
        nbr[fill[a]] = b
        fill[a] += 1
        nbr[fill[b]] = a
        fill[b] += 1
    lab = labels_out
    for i in range(N):
        best = D[i, 0]
        kb = 0
        for k in range(1, K1):
            if D[i, k] < best:
                best = D[i, k]
                kb = k
        lab[i] = kb
    active = np.zeros(K1, np.bool_)
    active[0] = True
    for i in range(N):
        active[lab[i]] = True
    nh = 0
    E0 = _energy(D, lab, pairs, lam, label_cost, K1)
    energy_out[nh] = E0
    nh += 1
    Ecur = E0
    it = 0
    # the points by colour class, in order within a class (a stable counting sort)
    order = np.empty(N, np.int64)
    first = np.zeros(10, np.int64)
    for i in range(N):
        first[colour[i] + 1] += 1
    for c in range(9):
        first[c + 1] += first[c]
    for i in range(N):
        order[first[colour[i]]] = i
        first[colour[i]] += 1
    cnt = np.zeros(K1, np.int64)
    cost = np.empty(K1)
    for it in range(1, max_iter + 1):
        E_start = Ecur
        # 1. re-labelling: sweeps over the colour classes (a class's points are never neighbours)
        for _ in range(10):
            changed = 0
            for oi in range(N):
                i = order[oi]
                for k in range(K1):
                    cnt[k] = 0
                for q in range(start[i], start[i + 1]):
                    cnt[lab[nbr[q]]] += 1
                for k in range(K1):
                    if active[k]:
                        cost[k] = D[i, k] + (lam * (deg[i] - cnt[k]) if lam > 0 else 0.0)
                    else:
                        cost[k] = np.inf
                kb = 0
                for k in range(1, K1):
                    if cost[k] < cost[kb]:
                        kb = k
                if cost[kb] < cost[lab[i]] - 1e-12:
                    lab[i] = kb
                    changed += 1
            if changed == 0 or lam == 0:
                break
        Ecur = _energy(D, lab, pairs, lam, label_cost, K1)
        energy_out[nh] = Ecur
        nh += 1
        # 2. greedy label deletion under the label cost
        Ecur = _delete_labels(D, lab, active, Ecur, pairs, lam, label_cost, K1)
        used = np.zeros(K1, np.bool_)
        for i in range(N):
            used[lab[i]] = True
        for k in range(1, K1):
            active[k] = active[k] and used[k]
        energy_out[nh] = Ecur
        nh += 1
        # 3. re-fitting: weighted TLS per model, kept only if its points' cost drops
        for k in range(1, K1):
            if not active[k]:
                continue
            m = 0
            for i in range(N):
                if lab[i] == k:
                    m += 1
            Pk = np.empty((m, 2))
            wk = np.empty(m)
            m = 0
            for i in range(N):
                if lab[i] == k:
                    Pk[m, 0], Pk[m, 1] = P[i, 0], P[i, 1]
                    wk[m] = w[i]
                    m += 1
            new = np.empty(3)
            if not tls_line(Pk, wk, new):
                continue
            _data_column(P, w, sigma, normals, use_normals, orientation_tol, new, col)
            s_new = 0.0
            s_old = 0.0
            for i in range(N):
                if lab[i] == k:
                    s_new += col[i]
                    s_old += D[i, k]
            if s_new <= s_old:
                for j in range(3):
                    models[k - 1, j] = new[j]
                for i in range(N):
                    D[i, k] = col[i]
        Ecur = _energy(D, lab, pairs, lam, label_cost, K1)
        energy_out[nh] = Ecur
        nh += 1
        if E_start - Ecur <= 1e-9 * max(1.0, abs(E_start)):
            break
    for k in range(K1):
        active[k] = active[k]
    return it, nh


def _data_column(P, w, sigma, normals, use_normals, orientation_tol, line, out):
    ang = math.atan2(line[1], line[0])
    for i in range(P.shape[0]):
        d = (P[i, 0] * line[0] + P[i, 1] * line[1] + line[2]) / sigma
        c = w[i] * d * d
        if use_normals:
            diff = abs(np.mod(normals[i] - ang + 0.5 * math.pi, math.pi) - 0.5 * math.pi)
            if not diff <= orientation_tol:
                c = np.inf
        out[i] = c


def _energy(D, lab, pairs, lam, label_cost, K1):
    e = 0.0
    for i in range(D.shape[0]):
        e += D[i, lab[i]]
    if lam > 0:
        diff = 0
        for q in range(pairs.shape[0]):
            if lab[pairs[q, 0]] != lab[pairs[q, 1]]:
                diff += 1
        e += lam * diff
    used = np.zeros(K1, np.bool_)
    for i in range(D.shape[0]):
        used[lab[i]] = True
    nused = 0
    for k in range(1, K1):
        if used[k]:
            nused += 1
    return e + label_cost * nused


def _delete_labels(D, lab, active, E, pairs, lam, label_cost, K1):
    """Greedily deactivate the model whose removal lowers the energy most (its points to their
    best remaining label) until none does; returns the energy (``lab``, ``active`` in place)."""
    N = D.shape[0]
    trial = np.empty(N, np.int64)
    best_lab = np.empty(N, np.int64)
    while True:
        best_E = E
        best_k = -1
        used = np.zeros(K1, np.bool_)
        for i in range(N):
            used[lab[i]] = True
        for k in range(1, K1):
            if not used[k]:
                continue
            for i in range(N):
                if lab[i] == k:
                    kb = -1
                    for q in range(K1):
                        if active[q] and q != k and (kb < 0 or D[i, q] < D[i, kb]):
                            kb = q
                    trial[i] = kb
                else:
                    trial[i] = lab[i]
            e = _energy(D, trial, pairs, lam, label_cost, K1)
            if e < best_E - 1e-12:
                best_E = e
                best_k = k
                for i in range(N):
                    best_lab[i] = trial[i]
        if best_k < 0:
            return E
        active[best_k] = False
        for i in range(N):
            lab[i] = best_lab[i]
        E = best_E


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


if AVAILABLE:
    _jit = njit(cache=True, error_model="numpy")
    tls_line = _jit(tls_line)
    robust_line = _jit(robust_line)
    _running_nanmean = _jit(_running_nanmean)
    echo_points = _jit(echo_points)
    _orient_line = _jit(_orient_line)
    _argsort_stable = _jit(_argsort_stable)
    _heaviest_run_of = _jit(_heaviest_run_of)
    refine_line = _jit(refine_line)
    neighbour_graph = _jit(neighbour_graph)
    _data_column = _jit(_data_column)
    _energy = _jit(_energy)
    _delete_labels = _jit(_delete_labels)
    pearl_fit = _jit(pearl_fit)
    ridge_measure = _jit(ridge_measure)
    ridge_nms = _jit(ridge_nms)
    hough_withdraw = _jit(hough_withdraw)
    _select = _jit(_select)
    _median = _jit(_median)
    mad_std = _jit(mad_std)
    masked_mad_std = _jit(masked_mad_std)
    fill_outside = _jit(fill_outside)
    ridge_flank = _jit(ridge_flank)


def load() -> None:
    """Load the compiled loops now (from numba's cache; compiling them the first time on a machine)."""
    P = np.array([[0.0, 0.0], [1.0, 0.1], [2.0, -0.1], [3.0, 0.0]])
    w = np.ones(4)
    out = np.empty(3)
    tls_line(P, w, out)
    robust_line(P, w, out.copy(), 2.5, 6, out)
    img = np.zeros((8, 8), np.float32)
    msk = np.ones((8, 8), np.bool_)
    echo_points(img, msk, False, 0.0, 1.0, -4.0, 0, 7, 2, 1.0, 2.5, np.empty((8, 2)), np.empty(8))
    refine_line(img, msk, 1.0, np.array([0.0, 1.0, -4.0]), -8.0, 8.0, 2.0, 2.5, 2.5, 40.0, np.empty((9, 2)), np.empty(9),
                np.empty(3), np.empty((2, 2)))
    pairs = neighbour_graph(np.rint(P).astype(np.int64), 2)
    K = 1
    pearl_fit(P, w, np.array([[0.0, 1.0, 0.0]]), 1.5, 9.0, 30.0, np.full(4, 0.5 * np.pi), True, 0.2, 0.5, pairs,
              np.zeros(4, np.int64), 3, np.empty((K, 3)), np.empty(4, np.int64), np.empty(3 * 3 + 1))
    cand = np.empty(64, np.int64)
    ridge_measure(img, img, img, msk, np.float32(1.0), np.float32(0.5), np.empty((8, 8), np.float32), cand)
    z = np.zeros(1, np.int64)
    ridge_nms(np.empty((8, 8), np.float32), z, z, z, z)
    hough_withdraw(np.zeros(4), np.zeros((1, 2), np.int64), np.ones(1), np.ones(1, np.bool_), np.zeros(4))
    mad_std(np.arange(5, dtype=np.float32))
    masked_mad_std(img, img, np.arange(4))
    fill_outside(np.zeros((8, 8), np.uint8), msk, np.float32(1.0), np.empty((8, 8), np.float32))
    z1 = np.zeros(1, np.float32)
    ridge_flank(img, z, z, z1, z1, 1.0, np.float32(1.0), np.float32(2.5), np.empty(1, np.float32))


if COMPILED:  # loaded at import, as the other kernels: no frame pays the load
    from planecal.solvers.batch_kernel import load_deferred, load_or_defer

    load_or_defer("segmentation", load)
    load_deferred()
