"""The unknown-plane normal search compiled (numba, optional): one call per hypothesis.

:func:`planecal.unknown_plane.normal_search.search_normal` with
:func:`~planecal.unknown_plane.normal_search.fit_for_normals` (numpy over all normals of a grid,
from moments of the data) stays the reference; the test suite checks the two agree. The array
code spends about 10 ms per hypothesis in some 200 numpy calls (the moments, a batched
``eigvalsh`` and ``solve`` per grid, the cones); RANSAC draws 30 to hundreds of hypotheses per
calibration. Here one call runs the grid and the finer cones around its best normal: per normal
the 10x10 normal equations are summed point by point (a hypothesis has 2 end points in each of
its 6-10 frames), equilibrated as the array code does, and solved by Cholesky.

The array code keeps a normal only where the equilibrated matrix's smallest eigenvalue exceeds
1e-10 of its largest. Computing every normal's eigenvalues would cost more than the rest, so the
test is made on the winner only (Jacobi's method): a normal that fails it is dropped and the
next best taken, which selects the normal the array code selects (a matrix that passes is far
from singular, so its Cholesky factorisation succeeds). The results equal the array code's to
rounding (sums in another order). Switched off with the other kernels by ``PLANECAL_COMPILED=0``.
"""

from __future__ import annotations

import math

import numpy as np

from planecal.solvers.batch_kernel import kernel_array

try:  # numba: a dependency, but the array code is kept for machines without it
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is absent
    njit = None

#: Whether the compiled search can be used.
AVAILABLE = njit is not None

_NU = 10  # unknowns of the linear fit: h1, h2, t, d


def _assemble(T, uv, n0, n1, n2, M, b):
    """Normal equations (M (10, 10), upper triangle and mirror; b (10,)) of one normal; returns b.b."""
    for r in range(_NU):
        b[r] = 0.0
        for c in range(_NU):
            M[r, c] = 0.0
    a = np.empty(_NU)
    btb = 0.0
    for i in range(uv.shape[0]):
        # m = R_i^T n: the normal in the marker frame
        m0 = T[i, 0, 0] * n0 + T[i, 1, 0] * n1 + T[i, 2, 0] * n2
        m1 = T[i, 0, 1] * n0 + T[i, 1, 1] * n1 + T[i, 2, 1] * n2
        m2 = T[i, 0, 2] * n0 + T[i, 1, 2] * n1 + T[i, 2, 2] * n2
        u, v = uv[i, 0], uv[i, 1]
        a[0], a[1], a[2] = u * m0, u * m1, u * m2
        a[3], a[4], a[5] = v * m0, v * m1, v * m2
        a[6], a[7], a[8] = m0, m1, m2
        a[9] = 1.0
        y = -(n0 * T[i, 0, 3] + n1 * T[i, 1, 3] + n2 * T[i, 2, 3])
        btb += y * y
        for r in range(_NU):
            ar = a[r]
            b[r] += ar * y
            for c in range(r, _NU):
                M[r, c] += ar * a[c]
    for r in range(_NU):
        for c in range(r):
            M[r, c] = M[c, r]
    return btb


def _equilibrate(M, b, s):
    """``M / (s s^T)``, ``b / s`` in place with ``s = sqrt(diag M)`` (as the array code)."""
    for r in range(_NU):
        s[r] = math.sqrt(max(M[r, r], 1e-300))
    for r in range(_NU):
        b[r] /= s[r]
        for c in range(_NU):
            M[r, c] /= s[r] * s[c]


def _fit(T, uv, n0, n1, n2, M, b, s, x):
    """The fit of one normal: RMS distance (mm; inf where the Cholesky factorisation fails) and
    ``x`` (10,) = (h1, h2, t, d)."""
    btb = _assemble(T, uv, n0, n1, n2, M, b)
    atb = b.copy()
    _equilibrate(M, b, s)
    # Cholesky M = L L^T in the lower triangle of M
    for j in range(_NU):
        dj = M[j, j]
        for q in range(j):
            dj -= M[j, q] * M[j, q]
        if not dj > 0.0:
            return np.inf
        dj = math.sqrt(dj)
        M[j, j] = dj
        for r in range(j + 1, _NU):
            e = M[r, j]
            for q in range(j):
                e -= M[r, q] * M[j, q]
            M[r, j] = e / dj
    for r in range(_NU):  # L z = b
        e = b[r]
        for q in range(r):
            e -= M[r, q] * x[q]
        x[r] = e / M[r, r]
    for r in range(_NU - 1, -1, -1):  # L^T y = z
        e = x[r]
        for q in range(r + 1, _NU):
            e -= M[q, r] * x[q]
        x[r] = e / M[r, r]
    sse = btb
    for r in range(_NU):
        x[r] /= s[r]
        sse -= x[r] * atb[r]
    if not math.isfinite(sse):
        return np.inf
    return math.sqrt(max(sse, 0.0) / uv.shape[0])


def _well_posed(T, uv, n0, n1, n2, M, b, s):
    """The array code's test: the equilibrated matrix's eigenvalues (cyclic Jacobi) have the
    smallest above 1e-10 of the largest."""
    _assemble(T, uv, n0, n1, n2, M, b)
    _equilibrate(M, b, s)
    A = M.copy()
    for _ in range(60):
        off = 0.0
        diag = 0.0
        for p in range(_NU):
            diag += A[p, p] * A[p, p]
            for q in range(p + 1, _NU):
                off += A[p, q] * A[p, q]
        if off <= 1e-32 * diag:
            break
        for p in range(_NU):
            for q in range(p + 1, _NU):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                sn = t * c
                for r in range(_NU):
                    arp, arq = A[r, p], A[r, q]
                    A[r, p] = c * arp - sn * arq
                    A[r, q] = sn * arp + c * arq
                for r in range(_NU):
                    apr, aqr = A[p, r], A[q, r]
                    A[p, r] = c * apr - sn * aqr
                    A[q, r] = sn * apr + c * aqr
    lo, hi = A[0, 0], A[0, 0]
    for p in range(1, _NU):
        lo = min(lo, A[p, p])
        hi = max(hi, A[p, p])
    return lo > 1e-10 * hi


def _best(T, uv, N, M, b, s, x, X, rms):
    """Index of the best well-posed normal of ``N`` (D, 3) (-1 if none), its fit left in ``x``."""
    D = N.shape[0]
    for k in range(D):
        rms[k] = _fit(T, uv, N[k, 0], N[k, 1], N[k, 2], M, b, s, x)
        for r in range(_NU):
            X[k, r] = x[r]
    while True:
        k = -1
        lo = np.inf
        for j in range(D):
            if rms[j] < lo:  # the first of equal minima, as numpy's argmin
                lo = rms[j]
                k = j
        if k < 0:
            return -1
        if _well_posed(T, uv, N[k, 0], N[k, 1], N[k, 2], M, b, s):
            for r in range(_NU):
                x[r] = X[k, r]
            return k
        rms[k] = np.inf


def _search(T, uv, grid, polish_levels, step, cone_dirs, n_out, x_out):
    """:func:`planecal.unknown_plane.normal_search.search_normal`'s grid and cones; returns the
    best RMS (inf when no normal gives a usable fit), its normal and fit in the outputs."""
    M = np.empty((_NU, _NU))
    b = np.empty(_NU)
    s = np.empty(_NU)
    x = np.empty(_NU)
    D = max(grid.shape[0], cone_dirs + 1)
    X = np.empty((D, _NU))
    rms = np.empty(D)
    k = _best(T, uv, grid, M, b, s, x, X, rms)
    if k < 0:
        return np.inf
    best = rms[k]
    n = np.empty(3)
    for a in range(3):
        n[a] = grid[k, a]
    for r in range(_NU):
        x_out[r] = x[r]
    C = np.empty((cone_dirs + 1, 3))
    golden = math.pi * (3.0 - math.sqrt(5.0))
    for _ in range(polish_levels):
        # planecal.unknown_plane.normal_search.cone(n, 1.5 step, cone_dirs)
        nn = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        c0, c1, c2 = n[0] / nn, n[1] / nn, n[2] / nn
        ax_ = 0
        if abs(c1) < abs(c0):
            ax_ = 1
        if abs(c2) < min(abs(c0), abs(c1)):
            ax_ = 2
        a0 = 1.0 if ax_ == 0 else 0.0
        a1 = 1.0 if ax_ == 1 else 0.0
        a2 = 1.0 if ax_ == 2 else 0.0
        e10, e11, e12 = c1 * a2 - c2 * a1, c2 * a0 - c0 * a2, c0 * a1 - c1 * a0
        en = math.sqrt(e10 * e10 + e11 * e11 + e12 * e12)
        e10, e11, e12 = e10 / en, e11 / en, e12 / en
        e20, e21, e22 = c1 * e12 - c2 * e11, c2 * e10 - c0 * e12, c0 * e11 - c1 * e10
        C[0, 0], C[0, 1], C[0, 2] = c0, c1, c2
        half = 1.5 * step
        for i in range(cone_dirs):
            ii = i + 0.5
            rho = half * math.sqrt(ii / cone_dirs)
            phi = ii * golden
            cr, sr, cp, sp = math.cos(rho), math.sin(rho), math.cos(phi), math.sin(phi)
            C[i + 1, 0] = cr * c0 + sr * (cp * e10 + sp * e20)
            C[i + 1, 1] = cr * c1 + sr * (cp * e11 + sp * e21)
            C[i + 1, 2] = cr * c2 + sr * (cp * e12 + sp * e22)
        j = _best(T, uv, C, M, b, s, x, X, rms)
        if j >= 0 and rms[j] < best:
            best = rms[j]
            for a in range(3):
                n[a] = C[j, a]
            for r in range(_NU):
                x_out[r] = x[r]
        step /= 4.0
    for a in range(3):
        n_out[a] = n[a]
    return best


if AVAILABLE:
    _jit = njit(cache=True, error_model="numpy")
    _assemble, _equilibrate, _fit, _well_posed, _best = (_jit(f) for f in (_assemble, _equilibrate, _fit, _well_posed,
                                                                          _best))
    _search = _jit(_search)


def search(poses, uv, grid, polish_levels: int, step: float, cone_dirs: int):
    """The compiled search: ``(normal (3,), x (10,), rms)``, or None when no normal gives a
    usable fit. ``poses`` (k, 4, 4) and ``uv`` (k, 2) per point, ``grid`` (D, 3) unit normals,
    ``step`` the grid's spacing (rad), ``cone_dirs`` the normals of each finer cone."""
    n, x = np.empty(3), np.empty(_NU)
    best = _search(kernel_array(poses), kernel_array(uv), kernel_array(grid), int(polish_levels), float(step),
                   int(cone_dirs), n, x)
    if not math.isfinite(best):
        return None
    return n, x, float(best)


def load() -> None:
    """Load the compiled search now (from numba's cache; compiling it the first time on a machine)."""
    T = np.tile(np.eye(4), (12, 1, 1))
    search(T, np.arange(24.0).reshape(12, 2), np.array([[0.0, 0.0, 1.0]]), 1, 0.1, 4)
