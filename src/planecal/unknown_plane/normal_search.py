"""Initialisation of the unknown-plane calibration by a search over the plane's normal.

For a fixed unit normal ``n`` of the plane in the reference frame, every image point
``(u, v)`` of frame ``i`` (pose ``R_i, p_i``) on the plane's line satisfies

    (R_i^T n) . (u h1 + v h2 + t) + d = -n . p_i,      h1 = ax r1, h2 = ay r2,

which is *linear* in the 10 unknowns ``(h1, h2, t, d)``, and its residual is the mapped
point's signed distance to the plane, in mm. The normal has two degrees of freedom, so
:func:`search_normal` evaluates this linear least-squares fit for a Fibonacci grid of
normals over the hemisphere (``n`` and ``-n`` are the same plane), keeps the normal of the
smallest RMS distance, and turns ``(h1, h2, t)`` into a calibration (the closest orthonormal
pair to ``h1/|h1|, h2/|h2|``). Two end points per frame give two rows, so at least 6 frames
(12 rows, 12 unknowns with the normal) are needed; more make the minimum sharper.

Why not the linear system of Prager et al. (31 unknowns ``n h1^T, n h2^T, n t^T, n, d``):
its coefficients are ``vec(R_i)``, which spans few directions when the rotations are small.
On the PLUS single-wall recording (rotation ranges 32, 6 and 11 degrees) its two smallest
singular values were 5.3e-5 and 5.2e-5 (the next 2.9e-4, column-equilibrated) and the
solution gave ``ay = 223 mm/px``. The normal search needs no lifting: for the true normal the
10-unknown system is well posed whenever the calibration is determined at all.

Compiled: :mod:`planecal.unknown_plane.normal_search_kernel` runs the grid and the cones of one
search in one call (numba; :func:`fit_for_normals`, the array code, stays the reference and the
path with ``PLANECAL_COMPILED=0``).
"""

from __future__ import annotations

import os
from functools import lru_cache

import numpy as np

from planecal.calibration import Calibration
from planecal.solvers.batch_kernel import load_deferred, load_or_defer
from planecal.unknown_plane import normal_search_kernel

MIN_FRAMES = 6
#: Normals of each finer cone around the best normal.
CONE_DIRS = 60

#: Whether :func:`search_normal` runs the compiled search by default (numba installed and
#: ``PLANECAL_COMPILED`` not "0"); loaded at import, as the other kernels.
COMPILED = normal_search_kernel.AVAILABLE and os.environ.get("PLANECAL_COMPILED", "1") != "0"
if COMPILED:
    load_or_defer("normal_search", normal_search_kernel.load)
    load_deferred()


def hemisphere(n_dirs: int) -> np.ndarray:
    """``n_dirs`` near-uniform unit vectors (n_dirs, 3) with z > 0 (a Fibonacci lattice)."""
    return _hemisphere(int(n_dirs)).copy()


@lru_cache(maxsize=8)
def _hemisphere(n_dirs: int) -> np.ndarray:
    i = np.arange(n_dirs) + 0.5
    z = i / n_dirs
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def cone(n, half_angle: float, n_dirs: int) -> np.ndarray:
    """``n_dirs`` unit vectors (n_dirs + 1, 3) within ``half_angle`` (rad) of ``n``, ``n`` first."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    a = np.eye(3)[int(np.argmin(np.abs(n)))]
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    i = np.arange(n_dirs) + 0.5
    rho = half_angle * np.sqrt(i / n_dirs)
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    d = np.cos(rho)[:, None] * n + np.sin(rho)[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    return np.vstack([n, d])


def fit_for_normals(poses, uv, normals):
    """The 10-unknown least-squares fit for each candidate normal.

    The normal equations are assembled from moments of the data that do not depend on the
    normal (``sum_k w_k R_k (x) R_k`` etc., ``w`` in ``u^2, uv, u, v^2, v, 1``), so the cost
    per normal does not grow with the number of points.

    Parameters
    ----------
    poses : (k, 4, 4)
        ``reference_from_marker`` of each point's frame.
    uv : (k, 2)
        Image points, px.
    normals : (D, 3)
        Unit normals to try.

    Returns
    -------
    rms_mm : ndarray (D,)
        RMS point-to-plane distance of the fit, mm (inf where the system is singular).
    x : ndarray (D, 10)
        ``(h1, h2, t, d)`` per normal.
    """
    poses = np.asarray(poses, float)
    uv = np.asarray(uv, float)
    N = np.asarray(normals, float)
    R, p = poses[:, :3, :3], poses[:, :3, 3]
    k = len(uv)
    w = [uv[:, 0], uv[:, 1], np.ones(k)]
    NN = (N[:, :, None] * N[:, None, :]).reshape(len(N), 9)
    AtA = np.empty((len(N), 10, 10))
    Atb = np.empty((len(N), 10))
    for i in range(3):
        for j in range(i, 3):
            Q = np.einsum("k,kia,kjb->ijab", w[i] * w[j], R, R).reshape(9, 9)
            G = (NN @ Q).reshape(len(N), 3, 3)
            AtA[:, 3 * i:3 * i + 3, 3 * j:3 * j + 3] = G
            AtA[:, 3 * j:3 * j + 3, 3 * i:3 * i + 3] = np.swapaxes(G, 1, 2)
        col = np.einsum("k,kja->ja", w[i], R)  # sum_k w_i R_k^T, applied to n
        AtA[:, 3 * i:3 * i + 3, 9] = AtA[:, 9, 3 * i:3 * i + 3] = N @ col
        T = np.einsum("k,kja,kl->jla", w[i], R, p).reshape(9, 3)
        Atb[:, 3 * i:3 * i + 3] = -(NN @ T)
    AtA[:, 9, 9] = k
    Atb[:, 9] = -N @ p.sum(axis=0)
    btb = np.einsum("di,ij,dj->d", N, p.T @ p, N)
    # equilibrate (pixel-coordinate columns are ~100x the unit columns) before solving
    s = np.sqrt(np.maximum(np.einsum("dii->di", AtA), 1e-300))
    As = AtA / (s[:, :, None] * s[:, None, :])
    bs = Atb / s
    rms = np.full(len(N), np.inf)
    x = np.full((len(N), 10), np.nan)
    ev = np.linalg.eigvalsh(As)
    ok = ev[:, 0] > 1e-10 * ev[:, -1]
    if ok.any():
        y = np.linalg.solve(As[ok], bs[ok][..., None])[..., 0]
        x[ok] = y / s[ok]
        # |A x - b|^2 = b.b - 2 x.Atb + x.AtA.x  (= b.b - x.Atb at the solution)
        sse = btb[ok] - np.einsum("di,di->d", x[ok], Atb[ok])
        rms[ok] = np.sqrt(np.maximum(sse, 0.0) / k)
    return rms, x


def to_model(n, x):
    """``(Calibration, plane (4,))`` from a normal and its fit ``(h1, h2, t, d)``, or None."""
    h1, h2, t, d = x[0:3], x[3:6], x[6:9], x[9]
    ax, ay = np.linalg.norm(h1), np.linalg.norm(h2)
    if not (np.isfinite(ax) and np.isfinite(ay) and ax > 1e-9 and ay > 1e-9):
        return None
    U, _, Vt = np.linalg.svd(np.column_stack([h1 / ax, h2 / ay]), full_matrices=False)
    r12 = U @ Vt
    R = np.column_stack([r12, np.cross(r12[:, 0], r12[:, 1])])
    try:
        cal = Calibration(R, t, (ax, ay))
    except ValueError:
        return None
    return cal, np.concatenate([np.asarray(n, float), [d]])


def search_normal(poses, uv, *, n_dirs: int = 600, polish_levels: int = 2, compiled: bool | None = None):
    """Calibration and plane from points ``uv`` (k, 2) with poses (k, 4, 4), by the normal search.

    Parameters
    ----------
    poses, uv
        As for :func:`fit_for_normals`; use at least :data:`MIN_FRAMES` frames' end points.
    n_dirs : int
        Normals on the hemisphere (600: about 6 degrees apart).
    polish_levels : int
        Refine the best normal on finer cones around it (each 4x finer).
    compiled : bool, optional
        The compiled search (:mod:`planecal.unknown_plane.normal_search_kernel`, equal to
        rounding) or this array code, the reference (default: :data:`COMPILED`).

    Returns
    -------
    (Calibration, ndarray (4,), float) or None
        The calibration, the plane ``(n, d)`` in the reference frame and the RMS
        point-to-plane distance (mm) of the fit; None when no normal gives a usable fit.
    """
    step = np.sqrt(4.0 * np.pi / (2 * n_dirs))  # grid spacing, rad
    if COMPILED if compiled is None else compiled:
        found = normal_search_kernel.search(poses, uv, _hemisphere(int(n_dirs)), polish_levels, step, CONE_DIRS)
        if found is None:
            return None
        n, xb, best = found
    else:
        N = _hemisphere(int(n_dirs))
        rms, x = fit_for_normals(poses, uv, N)
        k = int(np.argmin(rms))
        if not np.isfinite(rms[k]):
            return None
        n, best, xb = N[k], rms[k], x[k]
        for _ in range(polish_levels):
            C = cone(n, 1.5 * step, CONE_DIRS)
            r2, x2 = fit_for_normals(poses, uv, C)
            j = int(np.argmin(r2))
            if r2[j] < best:
                n, best, xb = C[j], r2[j], x2[j]
            step /= 4.0
    out = to_model(n, xb)
    return None if out is None else (out[0], out[1], float(best))
