"""RANSAC's hypothesis scoring compiled per hypothesis (numba, optional): the MSAC cost and the
wide-threshold support of :class:`planecal.estimation.scoring.Scorer` in one pass.

The array code (``Scorer.errors`` then ``Scorer.scores`` and ``Scorer.support``) stays the
reference (the test suite checks the two agree). It writes six (H, N) intermediates per batch of
H hypotheses over N measurements and reduces them with ``reduceat``; on multi-plane data (N in
the thousands) that is most of a calibration's time. Here a hypothesis's residuals stay in two
rows of N and are reduced as they are made.

The results equal the array code's to rounding: the image-line coefficients are summed in
another order than BLAS's product, a residual is computed as ``(w^2 + z^2) / g^2`` from the end
points' unnormalised distances (the threshold test without a square root, the division only for
an inlier) and the slot costs are added one by one instead of pairwise, so a cost may differ in
its last bits (seen: 1e-15 relative), which can only change a choice between hypotheses whose
costs tie to that precision, or an end point exactly on the threshold.

Compiled with ``cache=True`` as :mod:`planecal.solvers.batch_kernel` is, and switched off with
it by ``PLANECAL_COMPILED=0``.
"""

from __future__ import annotations

import numpy as np

from planecal.solvers.batch_kernel import kernel_array

try:  # numba: a dependency, but the array code is kept for machines without it
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is absent
    njit = None

#: Whether the compiled scorer can be used.
AVAILABLE = njit is not None


def _hypothesis(R, sc, t):
    """The columns ``ax r1``, ``ay r2`` of a hypothesis and its translation, as 9 scalars."""
    return (R[0, 0] * sc[0], R[1, 0] * sc[0], R[2, 0] * sc[0], R[0, 1] * sc[1], R[1, 1] * sc[1], R[2, 1] * sc[1],
            t[0], t[1], t[2])


def _end_distances(hyp, n, d, seg, i):
    """Measurement i under a hypothesis (:func:`_hypothesis`): ``g^2`` (the squared norm of its
    image line's normal, ``g^2 = A^2 + B^2``) and its two end points' distances times ``g``."""
    h1x, h1y, h1z, h2x, h2y, h2z, tx, ty, tz = hyp
    nx, ny, nz = n[i, 0], n[i, 1], n[i, 2]
    A = h1x * nx + h1y * ny + h1z * nz
    B = h2x * nx + h2y * ny + h2z * nz
    C = tx * nx + ty * ny + tz * nz + d[i]
    return A * A + B * B, A * seg[i, 0, 0] + B * seg[i, 0, 1] + C, A * seg[i, 1, 0] + B * seg[i, 1, 1] + C


def _best_per_group(c, order, starts, out):
    """Within each group (``order[starts[k]:starts[k + 1]]``), every entry of ``c`` above the
    group's minimum becomes ``out``: each line keeps only its best plane."""
    N, G = order.shape[0], starts.shape[0]
    for k in range(G):
        lo = starts[k]
        hi = starts[k + 1] if k + 1 < G else N
        b = np.inf
        for j in range(lo, hi):
            b = min(b, c[order[j]])
        for j in range(lo, hi):
            if not c[order[j]] <= b:
                c[order[j]] = out


def _score(R, t, sc, n, d, seg, T, wide_T, shared, line_order, line_starts, slot_order, slot_starts,
           cost_out, wide_out):
    H = R.shape[0]
    N = n.shape[0]
    S = slot_starts.shape[0]
    out, out_w = 2.0 * T * T, 2.0 * wide_T * wide_T
    T2, wT2 = T * T, wide_T * wide_T
    c = np.empty(N)
    cw = np.empty(N)
    for h in range(H):
        hyp = _hypothesis(R[h], sc[h], t[h])
        for i in range(N):
            # distances times g = sqrt(g2): compared without the root and divided only for an
            # inlier (most pairs are outliers of most hypotheses)
            g2, w, z = _end_distances(hyp, n, d, seg, i)
            m2 = max(w * w, z * z)
            c[i], cw[i] = out, out_w
            inl, inl_w = m2 <= T2 * g2, m2 <= wT2 * g2
            if 0.0 < g2 < np.inf and (inl or inl_w):
                r = (w * w + z * z) / g2
                if inl:
                    c[i] = r
                if inl_w:
                    cw[i] = r
        if shared:  # each line keeps only its best plane
            _best_per_group(c, line_order, line_starts, out)
            _best_per_group(cw, line_order, line_starts, out_w)
        total = 0.0
        filled = 0
        for k in range(S):
            lo = slot_starts[k]
            hi = slot_starts[k + 1] if k + 1 < S else N
            b, bw = np.inf, np.inf
            for j in range(lo, hi):
                i = slot_order[j]
                b = min(b, c[i])
                bw = min(bw, cw[i])
            total += b
            if bw < out_w:
                filled += 1
        cost_out[h] = total
        wide_out[h] = filled


def _hits(R, t, sc, n, d, seg, T, hits_out):
    H = R.shape[0]
    N = n.shape[0]
    T2 = T * T
    for h in range(H):
        hyp = _hypothesis(R[h], sc[h], t[h])
        k = 0
        for i in range(N):
            g2, w, z = _end_distances(hyp, n, d, seg, i)
            if 0.0 < g2 < np.inf and max(w * w, z * z) <= T2 * g2:
                k += 1
        hits_out[h] = k


def _assign(R, t, sc, n, d, seg, T, shared, line_order, line_starts, slot_order, slot_starts, inl_out):
    """One hypothesis (R (3, 3), t (3,), sc (2,)): inlier mask into ``inl_out`` (N,) and the
    MSAC cost returned, as ``Scorer.assign`` (each slot's first minimum in slot order)."""
    N = n.shape[0]
    S = slot_starts.shape[0]
    out = 2.0 * T * T
    T2 = T * T
    c = np.empty(N)
    hyp = _hypothesis(R, sc, t)
    for i in range(N):
        g2, w, z = _end_distances(hyp, n, d, seg, i)
        c[i] = out
        if 0.0 < g2 < np.inf and max(w * w, z * z) <= T2 * g2:
            c[i] = (w * w + z * z) / g2
        inl_out[i] = False
    if shared:
        _best_per_group(c, line_order, line_starts, out)
    total = 0.0
    for k in range(S):
        lo = slot_starts[k]
        hi = slot_starts[k + 1] if k + 1 < S else N
        b = np.inf
        first = -1
        for j in range(lo, hi):
            if c[slot_order[j]] < b:
                b = c[slot_order[j]]
                first = slot_order[j]
        total += b
        if b < out:
            inl_out[first] = True
    return total


if AVAILABLE:
    # error_model="numpy": a zero line normal gives inf/NaN as in the array code (then an outlier)
    _hypothesis = njit(cache=True, inline="always")(_hypothesis)
    _end_distances = njit(cache=True, error_model="numpy", inline="always")(_end_distances)
    _best_per_group = njit(cache=True)(_best_per_group)
    _score = njit(cache=True, error_model="numpy")(_score)
    _hits = njit(cache=True, error_model="numpy")(_hits)
    _assign = njit(cache=True, error_model="numpy")(_assign)


def _int(a):
    return kernel_array(a, np.int64)


def kernel_arrays(n, d, seg, line_order, line_starts, slot_order, slot_starts):
    """``(n, d, seg, (line_order, line_starts, slot_order, slot_starts))`` converted once to the
    kernels' argument types, for callers that score one measurement set many times."""
    return kernel_array(n), kernel_array(d), kernel_array(seg), tuple(_int(a) for a in (line_order, line_starts, slot_order, slot_starts))


def score(R, t, scale, n, d, seg, T: float, wide_T: float, shared: bool, line_order, line_starts, slot_order,
          slot_starts):
    """MSAC costs (H,) at ``T`` and slots filled at ``wide_T`` (H,) of the hypotheses
    ``R (H, 3, 3), t (H, 3), scale (H, 2)`` over measurements ``n (N, 3), d (N,), seg (N, 2, 2)``
    grouped by the :class:`~planecal.estimation.scoring.Scorer`'s line and slot orders."""
    H = len(R)
    cost = np.empty(H)
    wide = np.empty(H, np.int64)
    _score(kernel_array(R), kernel_array(t), kernel_array(scale), kernel_array(n), kernel_array(d), kernel_array(seg), float(T), float(wide_T), bool(shared),
           _int(line_order), _int(line_starts), _int(slot_order), _int(slot_starts), cost, wide)
    return cost, wide


def hits(R, t, scale, n, d, seg, T: float):
    """Measurements (H,) whose both end points lie within ``T`` px of the hypothesis's line."""
    out = np.empty(len(R), np.int64)
    _hits(kernel_array(R), kernel_array(t), kernel_array(scale), kernel_array(n), kernel_array(d), kernel_array(seg), float(T), out)
    return out


def assign(R, t, scale, n, d, seg, T: float, shared: bool, line_order, line_starts, slot_order, slot_starts):
    """Inlier mask (N,) and MSAC cost of one hypothesis ``R (3, 3), t (3,), scale (2,)`` at
    threshold ``T`` (``Scorer.assign`` of ``Scorer.errors``)."""
    inl = np.empty(len(n), np.bool_)
    cost = _assign(kernel_array(R), kernel_array(t), kernel_array(scale), kernel_array(n), kernel_array(d), kernel_array(seg), float(T), bool(shared),
                   _int(line_order), _int(line_starts), _int(slot_order), _int(slot_starts), inl)
    return inl, float(cost)


def load() -> None:
    """Load the compiled scorer now (from numba's cache; compiling it the first time on a machine)."""
    one = (np.eye(3)[None], np.zeros((1, 3)), np.ones((1, 2)), np.zeros((1, 3)), np.zeros(1), np.zeros((1, 2, 2)))
    zero = np.zeros(1, np.int64)
    score(*one, 1.0, 2.0, True, zero, zero, zero, zero)
    hits(*one, 1.0)
    assign(*(a[0] if k < 3 else a for k, a in enumerate(one)), 1.0, True, zero, zero, zero, zero)
