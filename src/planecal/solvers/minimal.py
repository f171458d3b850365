"""Algorithm 2: the minimal solution from 4 plane-line measurements, scale unknown.

Derivation (paper section 4.2, rewritten with explicit frames). A pixel ``p = (u, v)`` of
the ultrasound image maps to the marker frame as ``X = H p + t`` with ``H = [h1 h2] =
[ax r1, ay r2]``. If ``p`` lies on the image of plane ``i``, ``(n_i, d_i)`` in the marker
frame, then

    n_i . (u h1 + v h2 + t) + d_i = 0,                                      (*)

one linear equation in the 9 unknowns ``x = (h1, h2, t)``. The affine function of ``p`` on
the left vanishes on the whole detected line as soon as it vanishes at two distinct points
of it, so each segment's two end points give the segment's two independent constraints,
and 4 segments give an 8 x 9 system ``A x = b``. This is the same constraint set as the
paper's eq. (14), which states that ``H p_ij + t`` (``p_ij`` the intersection of lines i and
j, a combination of their end points) lies on the line ``M_ijk + alpha d_ij`` common to planes
i and j: see ``tests/test_solvers.py`` for the numerical equivalence.

Generically ``A`` has rank 8, so ``x = x_p + beta x_0`` with ``x_0`` spanning its null space.
The rotation makes ``h1 . h2 = 0`` (eq. 6), a quadratic in ``beta``: 0, 1 or 2 real roots.
Then ``ax = |h1|``, ``ay = |h2|``, ``r1 = h1/ax``, ``r2 = h2/ay``, ``R = [r1 r2 r1 x r2]``.

Degenerate motions (section 4.3) all add a direction to the null space of ``A``:
parallel image lines (``(0, 0, H e)``, e the common line direction), parallel plane
intersections (``(0, 0, D)``), coincident triple points ``M`` (``(h1, h2, t - M)``). A rank
below 8 therefore returns no solution.

Noise can leave the quadratic without a real root. Policy ``on_complex="nearest"`` (the
default) then returns the real part of the complex pair, ``beta = -b/2a``, which is the
member of the family minimising ``|h1 . h2|``, with ``h1, h2`` rotated symmetrically to be
orthogonal: a near-double root is the typical case under noise, and a hypothesis lost
there would make RANSAC miss good samples; a bad one is discarded by scoring.
``on_complex="drop"`` returns no solution instead.
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration
from planecal.solvers.common import (
    RANK_TOL,
    as_measurements,
    constraint_coefficients,
    denormalise,
    image_normalisation,
    orthogonal_enough,
    orthonormal_pair,
    quadratic_roots,
    rotation_from_pair,
)


def endpoint_system(planes: np.ndarray, segments: np.ndarray):
    """The linear system (*) in normalised image coordinates.

    Parameters
    ----------
    planes : ndarray, shape (K, 4)
        Unit-normal planes in the marker frame.
    segments : ndarray, shape (K, 2, 2)
        Segment end points, px.

    Returns
    -------
    A : ndarray, shape (2K, 9)
        Rows ``(u^ n, v^ n, n)`` for the normalised end points ``p^ = (p - c) / s``.
    b : ndarray, shape (2K,)
        ``-d``.
    centre, scale : (2,) ndarray and float
        The normalisation. The unknowns are ``(s h1, s h2, t + H c)``.
    """
    centre, scale = image_normalisation(segments)
    pts = (segments.reshape(-1, 2) - centre) / scale
    n = np.repeat(planes[:, :3], 2, axis=0)
    d = np.repeat(planes[:, 3], 2)
    A = np.concatenate([pts[:, :1] * n, pts[:, 1:] * n, n], axis=1)
    return A, -d, centre, float(scale)


def solutions_from_family(x_p, x_0, centre, scale, on_complex, condition: float = 1.0):
    """Solve ``h1 . h2 = 0`` on ``x = x_p + beta x_0``; returns Calibrations.

    ``x_p``, ``x_0`` are (9,) in normalised coordinates; ``condition`` is the linear
    system's condition number, which sets how close to zero rounding can leave the
    coefficients of a constraint that vanishes identically.
    """
    tol = max(RANK_TOL, 1e-12 * condition)
    a, b, c, vanishes = constraint_coefficients(x_p[0:3], x_0[0:3], x_p[3:6], x_0[3:6], tol)
    if vanishes:
        return []
    roots, valid, approx = quadratic_roots(a, b, c, on_complex)
    out: list[Calibration] = []
    for beta, ok, near in zip(roots, valid, approx):
        if not ok:
            continue
        h1, h2, t = denormalise(x_p + beta * x_0, centre, scale)
        if not near and not orthogonal_enough(h1, h2):
            continue
        r1, r2, ax, ay = orthonormal_pair(h1, h2)
        R = rotation_from_pair(r1, r2)
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t)) and ax > 0 and ay > 0):
            continue
        try:
            out.append(Calibration(R, t, (ax, ay)))
        except ValueError:
            continue
    return out


def solve_minimal(planes, segments, *, on_complex: str = "drop") -> list[Calibration]:
    """All real solutions of the 8-DOF calibration from 4 plane-line measurements.

    Parameters
    ----------
    planes : array_like, shape (4, 4)
        The phantom plane of each measurement in the marker frame, ``(n, d)``.
    segments : array_like, shape (4, 2, 2)
        The detected line of each measurement as two end points ``[[u0, v0], [u1, v1]]``, px.
    on_complex : {"drop", "nearest"}
        What to return when noise leaves no real root: nothing (default), or the nearest
        member of the family made orthogonal (see the module docstring).

    Returns
    -------
    list of Calibration
        0, 1 or 2 solutions. Empty for degenerate configurations (all lines parallel, all
        plane intersections parallel, all triple points coincident), for non-finite input
        and for fewer than 4 measurements. With more than 4 measurements the linear step
        is solved in the least-squares sense (the null direction is the least singular
        vector), which is not minimal but consistent.
    """
    P = np.asarray(planes, dtype=float)
    S = np.asarray(segments, dtype=float)
    if P.ndim == 2 and P.shape[0] < 4:
        as_measurements(P, S)  # shape checks only
        return []
    m = as_measurements(P, S)
    if m is None:
        return []
    P, S = m
    A, b, centre, scale = endpoint_system(P, S)
    U, sv, Vt = np.linalg.svd(A, full_matrices=True)
    if sv[0] == 0 or sv[7] < RANK_TOL * sv[0]:
        return []
    x_0 = Vt[8]
    # least-norm solution within the 8-dimensional row space (exact for K = 4)
    x_p = Vt[:8].T @ ((U[:, :8].T @ b) / sv[:8])
    return solutions_from_family(x_p, x_0, centre, scale, on_complex, condition=sv[0] / sv[7])
