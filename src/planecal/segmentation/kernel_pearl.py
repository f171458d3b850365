"""PEARL's loop compiled (numba; :mod:`planecal.segmentation.kernels` loads it): the neighbour
graph, re-labelling sweeps over the colour classes, greedy label deletion and TLS re-fits of
:func:`planecal.segmentation.pearl.pearl`, which stays the reference.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba: a dependency, but the array code is kept for machines without it
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is absent
    njit = None

from planecal.segmentation.kernel_lines import tls_line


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


if njit is not None:
    _jit = njit(cache=True, error_model="numpy")
    neighbour_graph = _jit(neighbour_graph)
    _data_column = _jit(_data_column)
    _energy = _jit(_energy)
    _delete_labels = _jit(_delete_labels)
    pearl_fit = _jit(pearl_fit)
