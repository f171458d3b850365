"""The Gauss-Newton step of RANSAC's local optimisation compiled (numba, optional).

:func:`planecal.estimation.ransac.gauss_newton_step` (residuals and Jacobian by
:func:`planecal.estimation.refine.residuals_and_jacobian`, the normal equations, the step applied
by :func:`planecal.estimation.refine.apply_step`) stays the reference; the test suite checks the
two agree. The array code spends ~0.1 ms per step in some 60 numpy calls on ~40 lines; a
calibration takes 20-70 such steps. Here one call forms ``J^T J`` and ``J^T r`` point by point,
solves the 8x8 system and applies the step.

The results equal the array code's to rounding (``J^T J`` summed point by point, not by BLAS),
so a local optimisation may end a few ulps elsewhere; the final refinement converges from there
to the same optimum. Switched off with the other kernels by ``PLANECAL_COMPILED=0``.
"""

from __future__ import annotations

import math

import numpy as np

from planecal.solvers.batch_kernel import kernel_array

try:  # numba: a dependency, but the array code is kept for machines without it
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is absent
    njit = None

#: Whether the compiled step can be used.
AVAILABLE = njit is not None


def _step(R, t, sc, n, d, p, R_out, t_out, s_out):
    """One step from (R, t, sc) into the outputs; returns the largest predicted change of a
    residual (px), or -1.0 when the normal equations are singular (outputs then unset)."""
    m = n.shape[0]
    ax, ay = sc[0], sc[1]
    r1x, r1y, r1z = R[0, 0], R[1, 0], R[2, 0]
    r2x, r2y, r2z = R[0, 1], R[1, 1], R[2, 1]
    J = np.empty((m, 8))
    JtJ = np.zeros((8, 8))
    Jtr = np.zeros(8)
    for i in range(m):
        nx, ny, nz = n[i, 0], n[i, 1], n[i, 2]
        nr1 = nx * r1x + ny * r1y + nz * r1z
        nr2 = nx * r2x + ny * r2y + nz * r2z
        A = ax * nr1
        B = ay * nr2
        C = nx * t[0] + ny * t[1] + nz * t[2] + d[i]
        g2 = A * A + B * B
        g = math.sqrt(g2)
        u, v = p[i, 0], p[i, 1]
        r = (A * u + B * v + C) / g
        dA = u / g - r * A / g2
        dB = v / g - r * B / g2
        dC = 1.0 / g
        # r1 x n and r2 x n
        c1x, c1y, c1z = r1y * nz - r1z * ny, r1z * nx - r1x * nz, r1x * ny - r1y * nx
        c2x, c2y, c2z = r2y * nz - r2z * ny, r2z * nx - r2x * nz, r2x * ny - r2y * nx
        J[i, 0] = dA * ax * c1x + dB * ay * c2x
        J[i, 1] = dA * ax * c1y + dB * ay * c2y
        J[i, 2] = dA * ax * c1z + dB * ay * c2z
        J[i, 3] = dC * nx
        J[i, 4] = dC * ny
        J[i, 5] = dC * nz
        J[i, 6] = dA * nr1
        J[i, 7] = dB * nr2
        for a in range(8):
            Ja = J[i, a]
            Jtr[a] += Ja * r
            for b in range(a, 8):
                JtJ[a, b] += Ja * J[i, b]
    for a in range(8):
        for b in range(a):
            JtJ[a, b] = JtJ[b, a]
    # Gaussian elimination with partial pivoting (LAPACK's gesv, as numpy.linalg.solve)
    M = JtJ.copy()
    x = -Jtr
    for k in range(8):
        piv = k
        best = abs(M[k, k])
        for i in range(k + 1, 8):
            if abs(M[i, k]) > best:
                best = abs(M[i, k])
                piv = i
        if best == 0.0:
            return -1.0
        if piv != k:
            for j in range(8):
                M[k, j], M[piv, j] = M[piv, j], M[k, j]
            x[k], x[piv] = x[piv], x[k]
        for i in range(k + 1, 8):
            f = M[i, k] / M[k, k]
            for j in range(k, 8):
                M[i, j] -= f * M[k, j]
            x[i] -= f * x[k]
    for k in range(7, -1, -1):
        s = x[k]
        for j in range(k + 1, 8):
            s -= M[k, j] * x[j]
        x[k] = s / M[k, k]
    moved = 0.0
    for i in range(m):
        s = 0.0
        for a in range(8):
            s += J[i, a] * x[a]
        moved = max(moved, abs(s))
    # Rodrigues (planecal.geometry.rotvec_to_matrix) of the rotation increment, applied on the left
    wx, wy, wz = x[0], x[1], x[2]
    theta = math.sqrt(wx * wx + wy * wy + wz * wz)
    if theta < 1e-8:
        fa, fb = 1.0 - theta * theta / 6.0, 0.5 - theta * theta / 24.0
    else:
        fa, fb = math.sin(theta) / theta, (1.0 - math.cos(theta)) / (theta * theta)
    # E = I + fa [w]x + fb [w]x^2 with [w]x^2 = w w^T - theta^2 I, in scalars (a matmul would make
    # numba bind BLAS, which triples the compile time)
    d = 1.0 - fb * theta * theta
    E00, E01, E02 = d + fb * wx * wx, -fa * wz + fb * wx * wy, fa * wy + fb * wx * wz
    E10, E11, E12 = fa * wz + fb * wy * wx, d + fb * wy * wy, -fa * wx + fb * wy * wz
    E20, E21, E22 = -fa * wy + fb * wz * wx, fa * wx + fb * wz * wy, d + fb * wz * wz
    for j in range(3):
        R_out[0, j] = E00 * R[0, j] + E01 * R[1, j] + E02 * R[2, j]
        R_out[1, j] = E10 * R[0, j] + E11 * R[1, j] + E12 * R[2, j]
        R_out[2, j] = E20 * R[0, j] + E21 * R[1, j] + E22 * R[2, j]
    for i in range(3):
        t_out[i] = t[i] + x[3 + i]
    s_out[0], s_out[1] = sc[0] + x[6], sc[1] + x[7]
    return moved


if AVAILABLE:
    _step = njit(cache=True, error_model="numpy")(_step)


def step(R, t, scale, n, d, p):
    """:func:`planecal.estimation.ransac.gauss_newton_step` compiled: the new ``(R, t, scale)``
    and the largest predicted change of a residual (px). Raises ``numpy.linalg.LinAlgError`` on
    singular normal equations (a zero pivot)."""
    R_out, t_out, s_out = np.empty((3, 3)), np.empty(3), np.empty(2)
    R, t, scale, n, d, p = (kernel_array(a) for a in (R, t, scale, n, d, p))
    moved = _step(R, t, scale, n, d, p, R_out, t_out, s_out)
    if moved < 0:
        raise np.linalg.LinAlgError("Singular matrix")
    return R_out, t_out, s_out, float(moved)


def load() -> None:
    """Load the compiled step now (from numba's cache; compiling it the first time on a machine)."""
    n = np.array([[0.0, 0.0, 1.0]] * 8)
    p = np.arange(16.0).reshape(8, 2)
    try:
        step(np.eye(3), np.zeros(3), np.ones(2), n, np.zeros(8), p)
    except np.linalg.LinAlgError:
        pass
