"""PEARL multi-line fitting (Isack & Boykov, IJCV 2012), numpy only.

Every point p gets one label: a line model or the outlier label. The energy is

    E(L, models) = sum_p w_p * D_p(L_p)                      (data)
                 + lambda * #{(p, q) neighbours : L_p != L_q}   (Potts smoothness)
                 + h * #{line models used}                      (label cost)

with ``D_p(line) = (dist(p, line) / sigma)^2`` when the point's ridge direction agrees with
the line's (within ``orientation_tol``; infinite otherwise) and ``D_p(outlier) = tau``.

PEARL alternates re-labelling with the models fixed and re-fitting the models to their
points. Isack & Boykov re-label with alpha-expansion (graph cuts); here re-labelling is
exact block coordinate descent: the neighbourhood graph (pixel positions at Chebyshev
distance <= 2) is coloured by ``(u mod 3, v mod 3)``, so points of one colour are never
neighbours and can all move to their best label at once (an ICM sweep that provably does
not increase E). Label costs are handled by greedy label deletion: a used model is removed
(its points re-labelled to their best remaining label) whenever that lowers E. Re-fitting is
weighted total least squares per label, which cannot increase E either. The loop stops when
E no longer decreases; :attr:`PearlResult.energy` records E after every step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.segmentation import kernels
from planecal.segmentation.fitting import fit_line_tls


@dataclass(frozen=True, eq=False)
class PearlResult:
    """Outcome of :func:`pearl`.

    Attributes
    ----------
    lines : ndarray, shape (K, 3)
        The surviving line models (normalised), in no particular order.
    labels : ndarray, shape (N,), int
        Index into ``lines`` per point, -1 for outliers.
    energy : list of float
        E after the initial labelling and after every re-labelling, label-deletion and
        re-fitting step (non-increasing).
    iterations : int
        Number of re-labelling / re-fitting alternations run.
    """

    lines: np.ndarray
    labels: np.ndarray
    energy: list
    iterations: int


def neighbour_pairs(uv: np.ndarray, radius: int = 2) -> np.ndarray:
    """Pairs of points whose integer positions are within Chebyshev distance ``radius``.

    Parameters
    ----------
    uv : ndarray, shape (N, 2)
        Positions, rounded to integers.

    Returns
    -------
    ndarray, shape (E, 2), int
        Index pairs ``(i, j)``, each unordered pair once.
    """
    p = np.rint(np.asarray(uv)).astype(np.int64)
    if p.shape[0] < 2:
        return np.zeros((0, 2), dtype=np.int64)
    lo = p.min(0) - radius
    q = p - lo
    W, H = q.max(0) + radius + 1
    grid = -np.ones((H, W), dtype=np.int64)
    grid[q[:, 1], q[:, 0]] = np.arange(len(q))
    pairs = []
    for dv in range(0, radius + 1):
        for du in range(-radius, radius + 1):
            if dv == 0 and du <= 0:
                continue
            j = grid[q[:, 1] + dv, q[:, 0] + du]
            ok = j >= 0
            if ok.any():
                pairs.append(np.stack([np.nonzero(ok)[0], j[ok]], axis=1))
    if not pairs:
        return np.zeros((0, 2), dtype=np.int64)
    return np.concatenate(pairs, axis=0)


def pearl(
    points: np.ndarray,
    weights: np.ndarray,
    proposals: np.ndarray,
    *,
    sigma: float,
    outlier_cost: float,
    label_cost: float,
    normals: np.ndarray | None = None,
    orientation_tol: float = np.radians(15.0),
    smoothness: float = 0.0,
    neighbours: np.ndarray | None = None,
    max_iter: int = 20,
    compiled: bool | None = None,
) -> PearlResult:
    """Fit several lines to weighted points by PEARL energy minimisation.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        (u, v), px.
    weights : ndarray, shape (N,)
        Per-point weights (> 0) multiplying the data costs.
    proposals : ndarray, shape (K, 3)
        Initial line models (e.g. Hough peaks).
    sigma : float
        Inlier noise scale, px.
    outlier_cost : float
        ``tau``, data cost of the outlier label (before weighting).
    label_cost : float
        ``h``, cost of every model in use.
    normals : ndarray, shape (N,), optional
        Ridge-normal angle of each point (radians); if given, a point can only be assigned
        to lines whose normal is within ``orientation_tol`` of its own.
    smoothness : float
        ``lambda`` of the Potts term (0: none).
    neighbours : ndarray, shape (E, 2), optional
        Neighbour pairs (default: :func:`neighbour_pairs` of ``points``).
    max_iter : int
    compiled : bool, optional
        The compiled loop (:func:`planecal.segmentation.kernels.pearl_fit`, equal to rounding)
        or this array code, the reference (default: ``kernels.COMPILED``).

    Returns
    -------
    PearlResult
    """
    P = np.asarray(points, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    N = P.shape[0]
    models = [np.asarray(m, dtype=np.float64) for m in np.atleast_2d(proposals)] if len(proposals) else []
    K = len(models)
    if N == 0 or K == 0:
        return PearlResult(np.zeros((0, 3)), -np.ones(N, dtype=int), [0.0], 0)
    if kernels.COMPILED if compiled is None else compiled:
        return _pearl_compiled(P, w, np.array(models), sigma, outlier_cost, label_cost, normals, orientation_tol,
                               smoothness, neighbours, max_iter)
    lam, E_pairs, classes = _smoothness_graph(P, smoothness, neighbours)
    cost = _Costs(P, w, sigma, normals, orientation_tol, lam, E_pairs, label_cost, K)

    # column 0: outlier; column k + 1: model k
    D = np.empty((N, K + 1))
    D[:, 0] = w * outlier_cost
    for k, m in enumerate(models):
        D[:, k + 1] = cost.data_column(m)

    active = np.ones(K + 1, dtype=bool)
    lab = np.argmin(D, axis=1)
    used = np.zeros(K + 1, dtype=bool)
    used[np.unique(lab)] = True
    used[0] = True
    active &= used
    E = cost.energy(D, lab)
    history = [E]
    it = 0
    for it in range(1, max_iter + 1):
        E_start = E
        # 1. re-labelling
        lab = _icm(D, lab, active, classes, lam)
        E = cost.energy(D, lab)
        history.append(E)
        # 2. greedy label deletion under the label cost
        lab, E = _delete_labels(D, lab, active, E, cost)
        active[1:] &= np.isin(np.arange(1, K + 1), lab)
        history.append(E)
        # 3. re-fitting: weighted TLS per model, kept only if its points' cost drops
        _refit(D, lab, active, models, cost)
        E = cost.energy(D, lab)
        history.append(E)
        if E_start - E <= 1e-9 * max(1.0, abs(E_start)):
            break

    kept = [k for k in range(1, K + 1) if active[k] and np.any(lab == k)]
    remap = -np.ones(K + 1, dtype=int)
    remap[kept] = np.arange(len(kept))
    lines = np.array([models[k - 1] for k in kept]).reshape(-1, 3)
    return PearlResult(lines=lines, labels=remap[lab], energy=history, iterations=it)


def _pearl_compiled(P, w, proposals, sigma, outlier_cost, label_cost, normals, orientation_tol, smoothness,
                    neighbours, max_iter):
    """:func:`pearl` by :func:`planecal.segmentation.kernels.pearl_fit`: the same graph, colouring
    and steps."""
    N, K = P.shape[0], proposals.shape[0]
    lam = float(smoothness)
    pix = np.rint(P).astype(np.int64)
    if lam > 0:
        E_pairs = (kernels.neighbour_graph(pix, 2) if neighbours is None and N >= 2
                   else neighbour_pairs(P) if neighbours is None else np.asarray(neighbours, dtype=np.int64))
        if E_pairs.shape[0] == 0:
            lam = 0.0
    if lam > 0:
        colour = np.mod(pix[:, 0], 3) + 3 * np.mod(pix[:, 1], 3)
    else:
        E_pairs, colour = np.zeros((0, 2), np.int64), np.zeros(N, np.int64)
    use_normals = normals is not None
    nrm = np.ascontiguousarray(normals, dtype=np.float64) if use_normals else np.zeros(N)
    models, labels = np.empty((K, 3)), np.empty(N, np.int64)
    energy = np.empty(1 + 3 * max(int(max_iter), 0))
    it, nh = kernels.pearl_fit(np.ascontiguousarray(P), np.ascontiguousarray(w), np.ascontiguousarray(proposals),
                               float(sigma), float(outlier_cost), float(label_cost), nrm, use_normals,
                               float(orientation_tol), lam, np.ascontiguousarray(E_pairs), colour, int(max_iter),
                               models, labels, energy)
    kept = np.flatnonzero(np.bincount(labels, minlength=K + 1)[1:]) + 1
    remap = -np.ones(K + 1, dtype=int)
    remap[kept] = np.arange(len(kept))
    return PearlResult(lines=models[kept - 1].reshape(-1, 3), labels=remap[labels], energy=[float(e) for e in energy[:nh]],
                       iterations=int(it))


def _smoothness_graph(P, smoothness, neighbours):
    """The Potts term's weight, neighbour pairs (E, 2) and the points split into 9 classes
    by pixel colouring (u mod 3, v mod 3), so that ICM can update a whole class at once:
    each class as (members, row of each directed edge, its neighbour, degree)."""
    N = P.shape[0]
    lam = float(smoothness)
    if lam > 0:
        E_pairs = neighbour_pairs(P) if neighbours is None else np.asarray(neighbours, dtype=np.int64)
        if E_pairs.shape[0] == 0:
            lam = 0.0
    else:
        E_pairs = np.zeros((0, 2), dtype=np.int64)
    if lam <= 0:
        return lam, E_pairs, [(np.arange(N), None, None, None)]
    pix = np.rint(P).astype(np.int64)
    colour = np.mod(pix[:, 0], 3) + 3 * np.mod(pix[:, 1], 3)
    src = np.r_[E_pairs[:, 0], E_pairs[:, 1]]
    dst = np.r_[E_pairs[:, 1], E_pairs[:, 0]]
    classes = []
    for c in range(9):
        members = np.nonzero(colour == c)[0]
        if members.size == 0:
            continue
        pos = np.full(N, -1, dtype=np.int64)
        pos[members] = np.arange(members.size)
        e = colour[src] == c
        rows, nb = pos[src[e]], dst[e]
        deg = np.bincount(rows, minlength=members.size).astype(np.float64)
        classes.append((members, rows, nb, deg))
    return lam, E_pairs, classes


class _Costs:
    """The PEARL energy's terms: data cost of a line, total energy of a labelling."""

    def __init__(self, P, w, sigma, normals, orientation_tol, lam, E_pairs, label_cost, K):
        self.P, self.w, self.sigma = P, w, sigma
        self.normals, self.orientation_tol = normals, orientation_tol
        self.lam, self.E_pairs, self.label_cost, self.K = lam, E_pairs, label_cost, K
        self.rowsN = np.arange(P.shape[0])

    def data_column(self, line):
        d = (self.P @ line[:2] + line[2]) / self.sigma
        cost = self.w * d * d
        if self.normals is not None:
            ang = np.arctan2(line[1], line[0])
            diff = np.abs(np.mod(self.normals - ang + 0.5 * np.pi, np.pi) - 0.5 * np.pi)
            cost = np.where(diff <= self.orientation_tol, cost, np.inf)
        return cost

    def energy(self, D, lab):
        e = D[self.rowsN, lab].sum()
        if self.lam > 0:
            e += self.lam * np.count_nonzero(lab[self.E_pairs[:, 0]] != lab[self.E_pairs[:, 1]])
        e += self.label_cost * np.count_nonzero(np.bincount(lab, minlength=self.K + 1)[1:])
        return float(e)


def _icm(D, lab, active, classes, lam, max_sweeps=10):
    """Iterated conditional modes over the colour classes, inactive labels excluded."""
    K1 = D.shape[1]
    lab = lab.copy()
    inactive = ~active
    for _ in range(max_sweeps):
        changed = 0
        for cls, rows, nb, deg in classes:
            cost = D[cls].copy()
            if lam > 0:
                cnt = np.bincount(rows * K1 + lab[nb], minlength=cls.size * K1)
                cost += lam * (deg[:, None] - cnt.reshape(cls.size, K1))
            cost[:, inactive] = np.inf
            cur = lab[cls]
            new = np.argmin(cost, axis=1)
            better = cost[np.arange(cls.size), new] < cost[np.arange(cls.size), cur] - 1e-12
            if better.any():
                lab[cls[better]] = new[better]
                changed += int(better.sum())
        if changed == 0 or lam == 0:
            break
    return lab


def _delete_labels(D, lab, active, E, cost: _Costs):
    """Greedily deactivate (in place in ``active``) the model whose removal lowers the energy
    most, its points going to their best remaining label, until none does: (labels, energy)."""
    while True:
        best_E, best_lab, best_k = E, None, None
        for k in np.unique(lab[lab > 0]):
            act = active.copy()
            act[k] = False
            trial = lab.copy()
            sel = trial == k
            c = D[sel][:, act]
            trial[sel] = np.nonzero(act)[0][np.argmin(c, axis=1)]
            e = cost.energy(D, trial)
            if e < best_E - 1e-12:
                best_E, best_lab, best_k = e, trial, k
        if best_k is None:
            return lab, E
        active[best_k] = False
        lab, E = best_lab, best_E


def _refit(D, lab, active, models, cost: _Costs):
    """Weighted TLS refit of every active model on its points, kept (in ``models`` and the
    column of ``D``) only if its points' cost drops."""
    P, w = cost.P, cost.w
    for k in np.nonzero(active[1:])[0] + 1:
        sel = lab == k
        new = fit_line_tls(P[sel], w[sel])
        if new is None:
            continue
        col = cost.data_column(new)
        if col[sel].sum() <= D[sel, k].sum():
            models[k - 1] = new
            D[:, k] = col
