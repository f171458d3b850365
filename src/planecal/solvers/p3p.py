"""P3P with signed depths, by intersecting two conics.

Given three unit directions ``b_k`` from a centre ``M`` and the three pairwise distances
``D_kl`` between the unknown points ``P_k = M + s_k b_k``, find all real ``(s1, s2, s3)``:

    s_k^2 + s_l^2 - 2 s_k s_l (b_k . b_l) = D_kl^2,     kl in {12, 13, 23}.

(The seed's eq. (10) with the erratum in docs/conventions.md: cross terms ``-2 a_ij a_ik d_ij.d_ik``.)
Camera P3P keeps ``s_k > 0``; in Algorithm 1 the directions are the intersection lines of
plane pairs, so every sign is admissible. The system is invariant under ``s -> -s``; with
``u = s2/s1`` and ``v = s3/s1`` it reduces to two conics in ``(u, v)``

    E1 = D13^2 (1 + u^2 - 2 c12 u) - D12^2 (1 + v^2 - 2 c13 v) = 0
    E2 = D23^2 (1 + u^2 - 2 c12 u) - D12^2 (u^2 + v^2 - 2 c23 u v) = 0

which meet in at most 4 points; ``s1 = +-D12 / sqrt(1 + u^2 - 2 c12 u)``: at most 8
solutions. The conics are intersected through a degenerate member ``E1 + lambda E2`` of
their pencil (a real root of a cubic), split into two lines, each cut with ``E1``.
"""

from __future__ import annotations

import numpy as np


def _conic(coeffs):
    """Symmetric 3x3 matrix of ``q_uu u^2 + q_vv v^2 + q_11 + 2 q_uv uv + 2 q_u1 u + 2 q_v1 v``."""
    quu, qvv, q11, quv, qu1, qv1 = coeffs
    return np.array([[quu, quv, qu1], [quv, qvv, qv1], [qu1, qv1, q11]], dtype=float)


def _adjugate(C):
    return np.array(
        [
            [C[1, 1] * C[2, 2] - C[1, 2] * C[2, 1], C[0, 2] * C[2, 1] - C[0, 1] * C[2, 2], C[0, 1] * C[1, 2] - C[0, 2] * C[1, 1]],
            [C[1, 2] * C[2, 0] - C[1, 0] * C[2, 2], C[0, 0] * C[2, 2] - C[0, 2] * C[2, 0], C[0, 2] * C[1, 0] - C[0, 0] * C[1, 2]],
            [C[1, 0] * C[2, 1] - C[1, 1] * C[2, 0], C[0, 1] * C[2, 0] - C[0, 0] * C[2, 1], C[0, 0] * C[1, 1] - C[0, 1] * C[1, 0]],
        ]
    )


def _split_degenerate(C):
    """Two real lines (3,), (3,) whose product is the degenerate conic C, or None.

    Richter-Gebert's construction: for ``C = l m^T + m l^T`` the adjugate is
    ``-(l x m)(l x m)^T``; with ``p = l x m``, ``C + [p]x`` has rank 1 and its rows and
    columns are ``l`` and ``m``.
    """
    B = _adjugate(C)
    i = int(np.argmax(np.abs(np.diag(B))))
    scale = np.abs(C).max()
    if B[i, i] > 1e-12 * scale**2:
        return None  # a complex-conjugate pair of lines: no real points off their vertex
    if abs(B[i, i]) <= 1e-12 * scale**2:
        # rank 1: a double line, C = l l^T
        j = int(np.argmax(np.abs(np.diag(C))))
        if C[j, j] == 0:
            return None
        l = C[j] / np.sqrt(abs(C[j, j]))
        return l, l
    p = B[:, i] / np.sqrt(-B[i, i])
    Cp = C + np.array([[0, p[2], -p[1]], [-p[2], 0, p[0]], [p[1], -p[0], 0]])
    j, k = np.unravel_index(int(np.argmax(np.abs(Cp))), Cp.shape)
    return Cp[j, :].copy(), Cp[:, k].copy()


def _cut_line(C, l):
    """Real points (u, v) where the line ``l`` meets the conic ``C``."""
    nrm = l[0] ** 2 + l[1] ** 2
    if nrm < 1e-300:
        return []
    a = np.array([-l[0] * l[2] / nrm, -l[1] * l[2] / nrm, 1.0])  # foot of the origin
    e = np.array([-l[1], l[0], 0.0]) / np.sqrt(nrm)
    qa = e @ C @ e
    qb = 2.0 * (a @ C @ e)
    qc = a @ C @ a
    sc = max(abs(qa), abs(qb), abs(qc), 1e-300)
    qa, qb, qc = qa / sc, qb / sc, qc / sc
    if abs(qa) < 1e-13:
        return [] if abs(qb) < 1e-13 else [a[:2] + (-qc / qb) * e[:2]]
    disc = qb * qb - 4 * qa * qc
    if disc < -1e-10:
        return []
    sq = np.sqrt(max(disc, 0.0))
    q = -0.5 * (qb + np.copysign(sq, qb))
    roots = [q / qa] if q == 0 else [q / qa, qc / q]
    return [a[:2] + r * e[:2] for r in roots]


def _p3p_signed_once(bearings, distances) -> np.ndarray:
    """:func:`p3p_signed` with point 1 as the reference of the ratios ``u, v`` only."""
    b = np.asarray(bearings, dtype=float)
    D12, D13, D23 = (float(x) for x in distances)
    if not (np.all(np.isfinite(b)) and np.isfinite(D12 + D13 + D23)) or min(D12, D13, D23) <= 0:
        return np.zeros((0, 3))
    c12, c13, c23 = b[0] @ b[1], b[0] @ b[2], b[1] @ b[2]
    Qa = _conic((1, 0, 1, 0, -c12, 0))  # 1 + u^2 - 2 c12 u
    Qb = _conic((0, 1, 1, 0, 0, -c13))  # 1 + v^2 - 2 c13 v
    Qc = _conic((1, 1, 0, -c23, 0, 0))  # u^2 + v^2 - 2 c23 u v
    C1 = D13**2 * Qa - D12**2 * Qb
    C2 = D23**2 * Qa - D12**2 * Qc
    # det(C1 + lam C2) is a cubic in lam: recover its coefficients by interpolation
    lams = np.array([-1.0, 0.0, 1.0, 2.0])
    dets = [np.linalg.det(C1 + x * C2) for x in lams]
    coef = np.linalg.solve(np.vander(lams, 4), dets)
    members = []
    if abs(coef[0]) > 1e-12 * np.abs(coef).max():
        for r in np.roots(coef):
            if abs(r.imag) <= 1e-9 * (1 + abs(r.real)):
                members.append((C1 + r.real * C2, C2))
    else:
        members.append((C2, C1))  # the cubic's root at infinity: C2 itself is degenerate
        for r in np.roots(coef[1:]) if abs(coef[1]) > 0 else []:
            if abs(r.imag) <= 1e-9 * (1 + abs(r.real)):
                members.append((C1 + r.real * C2, C2))

    def equations(s):
        s1, s2, s3 = s
        F = np.array([
            s1 * s1 + s2 * s2 - 2 * s1 * s2 * c12 - D12**2,
            s1 * s1 + s3 * s3 - 2 * s1 * s3 * c13 - D13**2,
            s2 * s2 + s3 * s3 - 2 * s2 * s3 * c23 - D23**2,
        ])
        J = 2 * np.array([
            [s1 - s2 * c12, s2 - s1 * c12, 0.0],
            [s1 - s3 * c13, 0.0, s3 - s1 * c13],
            [0.0, s2 - s3 * c23, s3 - s2 * c23],
        ])
        return F, J

    dscale = max(D12, D13, D23) ** 2

    def polish(s):
        # Gauss-Newton on the distance equations themselves: the conic route loses digits
        # when the centre M is far from the points (nearly parallel directions)
        F, J = equations(s)
        for _ in range(5):
            try:
                step = np.linalg.lstsq(J, -F, rcond=None)[0]
            except np.linalg.LinAlgError:
                break
            s_new = s + step
            F_new, J_new = equations(s_new)
            if np.abs(F_new).max() >= np.abs(F).max():
                break
            s, F, J = s_new, F_new, J_new
        return s, np.abs(F).max() / dscale

    best: list[np.ndarray] = []
    # a finite member C1 + lam C2 meets C2 exactly where C1 does (and stays a proper cut
    # when lam = 0, i.e. C0 = C1); the member at infinity, C2, is cut with C1
    for C0, cutter in members:
        lines = _split_degenerate(C0)
        if lines is None:
            continue
        found = []
        for l in lines:
            for uv in _cut_line(cutter, l):
                u, v = uv
                f = 1 + u * u - 2 * c12 * u
                if not np.isfinite(f) or f <= 0:
                    continue
                s1 = D12 / np.sqrt(f)
                s, res = polish(np.array([s1, u * s1, v * s1]))
                if res < 1e-9:
                    found.append(s)
        uniq: list[np.ndarray] = []
        for s in found:
            if all(np.abs(s - q).max() > 1e-7 * (1 + np.abs(q).max()) for q in uniq):
                uniq.append(s)
        if len(uniq) > len(best):
            best = uniq
    out = []
    for s in best:
        out.append(s)
        out.append(-s)
    return np.array(out).reshape(-1, 3)


def p3p_signed(bearings, distances) -> np.ndarray:
    """All real depth triples of the signed P3P problem.

    Parameters
    ----------
    bearings : array_like, shape (3, 3)
        Unit directions ``b1, b2, b3`` (rows).
    distances : array_like, shape (3,)
        ``(D12, D13, D23)``: ``|P1 - P2|, |P1 - P3|, |P2 - P3|``.

    Returns
    -------
    ndarray, shape (S, 3)
        Depth triples ``(s1, s2, s3)``, S <= 8, in +- pairs; each satisfies the three
        distance equations to a relative residual below 1e-9 (after Gauss-Newton polishing).

    Notes
    -----
    The ratios ``u = s2/s1``, ``v = s3/s1`` are badly scaled when ``|s1|`` is much smaller
    than another depth (a far centre seen along nearly parallel directions), and the conic
    intersection then loses roots. Each point in turn is taken as the reference and the
    solutions are merged, so that every root is found from an ordering in which it is well
    scaled.
    """
    b = np.asarray(bearings, dtype=float)
    D12, D13, D23 = (float(x) for x in distances)
    dist = {(0, 1): D12, (0, 2): D13, (1, 2): D23}

    def D(i, j):
        return dist[(min(i, j), max(i, j))]

    sols: list[np.ndarray] = []
    for order in ((0, 1, 2), (1, 0, 2), (2, 0, 1)):
        i, j, k = order
        part = _p3p_signed_once(b[list(order)], (D(i, j), D(i, k), D(j, k)))
        for s in part:
            full = np.empty(3)
            full[list(order)] = s
            if all(np.abs(full - q).max() > 1e-7 * (1 + np.abs(q).max()) for q in sols):
                sols.append(full)
    return np.array(sols).reshape(-1, 3)
