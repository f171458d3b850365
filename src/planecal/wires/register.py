"""Wire-phantom measurements on validation ultrasound frames.

Two steps, both independent of any calibration being evaluated and of ground truth:

- :func:`detect_blobs`: bright compact blobs on speckle (the wires' cross-sections, which grow
  with depth as the beam widens): multi-scale scale-normalised Laplacian of Gaussian, a robust
  per-depth-band noise normalisation, non-maximum suppression, and a background-subtracted,
  Gaussian-windowed centroid for the sub-pixel centre.
- :func:`assign_wires` / :func:`register_wires`: the wires are parallel, so their cross-section
  in a plane perpendicular to them is a known 2D point pattern; the blobs, scaled to mm by the
  scanner's nominal pixel spacing, show nearly the same pattern up to a 2D rigid motion (and a
  mirror, since the side the plane is seen from is unknown), plus a small scale/stretch from
  speed of sound and an oblique plane. The pattern is registered by scoring every similarity
  that a pair of blobs and a pair of wires define, refining the best ones (similarity, then a
  bounded affine), and matching by nearest neighbour with a gate. A blob is dropped when no
  wire is within the gate, when two wires are (they cannot be told apart), when two blobs
  claim one wire, or when a different registration explains the blobs almost as well and gives
  it another wire: ambiguous matches are dropped, never guessed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planecal.wires.detect import Blobs

__all__ = ["WireRegistration", "assign_wires", "register_wires", "wire_pattern"]


# --------------------------------------------------------------------------- the pattern
def wire_pattern(wires, *, max_angle_deg: float = 2.0) -> tuple[list, np.ndarray, np.ndarray]:
    """Cross-section of parallel wires in a plane perpendicular to them.

    Parameters
    ----------
    wires : sequence of Wire (``id``, ``point`` (3,), ``direction`` (3,))
    max_angle_deg : float
        Largest allowed angle between a wire and the mean direction.

    Returns
    -------
    ids : list
    pattern : ndarray, shape (n, 2)
        In-plane coordinates (mm) of each wire, in a right-handed basis ``(e1, e2)`` with
        ``e1 x e2 = d``.
    direction : ndarray, shape (3,)
        The common unit direction ``d``.

    Raises
    ------
    ValueError
        If fewer than 3 wires are given, or the wires are not parallel.
    """
    ids = [w.id for w in wires]
    if len(ids) < 3:
        raise ValueError(f"wire_pattern: need at least 3 wires, got {len(ids)}")
    D = np.array([np.asarray(w.direction, float) / np.linalg.norm(w.direction) for w in wires])
    D = D * np.sign(D @ D[0])[:, None]
    d = D.mean(axis=0)
    d /= np.linalg.norm(d)
    ang = np.degrees(np.arccos(np.clip(D @ d, -1.0, 1.0)))
    if ang.max() > max_angle_deg:
        raise ValueError(f"wire_pattern: wires are not parallel (wire {ids[int(ang.argmax())]} is {ang.max():.1f} deg off)")
    a = np.eye(3)[int(np.argmin(np.abs(d)))]
    e1 = a - (a @ d) * d
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    P = np.array([np.asarray(w.point, float) for w in wires])
    return ids, np.column_stack([P @ e1, P @ e2]), d


# --------------------------------------------------------------------------- registration
@dataclass
class WireRegistration:
    """Result of :func:`register_wires`.

    Attributes
    ----------
    matches : list of (wire_id, uv)
        ``uv`` (2,) px, the blob centre assigned to the wire.
    residual_mm : ndarray, shape (m,)
        Distance of each matched blob to its registered wire, mm.
    blob_index : ndarray, shape (m,)
        Index of each match's blob in the input.
    transform : ndarray, shape (2, 3) or None
        Affine map from pattern mm to image mm (``uv * spacing``); None if not registered.
    mirrored : bool
        Whether the pattern was registered mirrored.
    dropped : list of (blob index, reason)
        Every blob not matched, with why.
    ambiguous_with : ndarray, shape (2, 3) or None
        The runner-up registration, when one explains the blobs almost as well.
    cost : float
        Truncated squared-distance cost of the registration, mm^2.
    """

    matches: list = field(default_factory=list)
    residual_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    blob_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    transform: np.ndarray | None = None
    mirrored: bool = False
    dropped: list = field(default_factory=list)
    ambiguous_with: np.ndarray | None = None
    cost: float = np.inf


def _similarity_from_pairs(P0, P1, B0, B1):
    """Similarities (H, 2, 3) mapping P0 -> B0 and P1 -> B1, with complex arithmetic."""
    p0 = P0[:, 0] + 1j * P0[:, 1]
    p1 = P1[:, 0] + 1j * P1[:, 1]
    b0 = B0[:, 0] + 1j * B0[:, 1]
    b1 = B1[:, 0] + 1j * B1[:, 1]
    a = (b1 - b0) / (p1 - p0)
    t = b0 - a * p0
    A = np.empty((len(a), 2, 3))
    A[:, 0, 0], A[:, 0, 1], A[:, 0, 2] = a.real, -a.imag, t.real
    A[:, 1, 0], A[:, 1, 1], A[:, 1, 2] = a.imag, a.real, t.imag
    return A


def apply_step(A, P):
    return P @ A[:2, :2].T + A[:2, 2]


def _fit_similarity(P, B):
    """Least-squares similarity (no reflection) P -> B (Umeyama), (2, 3)."""
    mp, mb = P.mean(0), B.mean(0)
    Pc, Bc = P - mp, B - mb
    S = Bc.T @ Pc / len(P)
    U, sv, Vt = np.linalg.svd(S)
    E = np.diag([1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ E @ Vt
    var = (Pc**2).sum() / len(P)
    s = float((sv * np.diag(E)).sum() / var) if var > 0 else 1.0
    A = np.zeros((2, 3))
    A[:, :2] = s * R
    A[:, 2] = mb - s * R @ mp
    return A


def _fit_affine(P, B):
    X = np.column_stack([P, np.ones(len(P))])
    sol, *_ = np.linalg.lstsq(X, B, rcond=None)
    return sol.T


def _assign(A, pattern, B, gate):
    """Nearest predicted wire per blob: (wire index or -1, distance, second distance)."""
    pred = apply_step(A, pattern)
    d = np.linalg.norm(B[:, None, :] - pred[None, :, :], axis=-1)  # (k, n)
    order = np.argsort(d, axis=1)
    d1 = d[np.arange(len(B)), order[:, 0]]
    d2 = d[np.arange(len(B)), order[:, 1]] if pattern.shape[0] > 1 else np.full(len(B), np.inf)
    w = np.where(d1 < gate, order[:, 0], -1)
    return w, d1, d2


def _cost(A, pattern, B, gate):
    pred = apply_step(A, pattern)
    d2 = ((B[:, None, :] - pred[None, :, :]) ** 2).sum(-1).min(1)
    return float(np.minimum(d2, gate**2).sum())


def _refine(A, pattern, B, gates, scale_range, max_stretch, min_matches):
    """Alternate nearest-neighbour matching and fitting with shrinking gates: similarity
    first, then an affine whose stretch and scale are bounded (else the similarity)."""
    models = ["similarity", "similarity"] + ["affine"] * (len(gates) - 2)
    for model, gate in zip(models, gates):
        w, d1, _ = _assign(A, pattern, B, gate)
        sel = np.nonzero(w >= 0)[0]
        best: dict[int, int] = {}
        for i in sel:  # several blobs on one wire: fit with the closest
            if w[i] not in best or d1[i] < d1[best[w[i]]]:
                best[w[i]] = i
        idx = np.array(sorted(best.values()), dtype=int)
        if len(idx) < min_matches:
            return A
        P, Q = pattern[w[idx]], B[idx]
        if model == "affine" and len(P) >= 4:
            sv = np.linalg.svd(P - P.mean(0), compute_uv=False)
            if sv[-1] > 0.2 * sv[0]:
                C = _fit_affine(P, Q)
                s = np.linalg.svd(C[:, :2], compute_uv=False)
                if (np.linalg.det(C[:, :2]) > 0 and s[0] / s[1] <= max_stretch
                        and scale_range[0] <= np.sqrt(s[0] * s[1]) <= scale_range[1] * max_stretch):
                    A = C
                    continue
        C = _fit_similarity(P, Q)
        if scale_range[0] <= np.sqrt(abs(np.linalg.det(C[:, :2]))) <= scale_range[1]:
            A = C
    return A


def register_wires(
    blobs,
    wires,
    nominal_spacing_mm,
    *,
    gate_mm: float = 1.5,
    coarse_gate_mm: float = 4.0,
    scale_range: tuple[float, float] = (0.8, 1.25),
    max_stretch: float = 1.3,
    allow_mirror: bool = True,
    min_matches: int = 3,
    max_seed_blobs: int = 10,
    min_pair_mm: float = 5.0,
    max_hypotheses: int = 40000,
    ambiguity_margin: float = 1.25,
    max_refined: int = 60,
    seed: int = 0,
) -> WireRegistration:
    """Register the phantom's wire pattern to detected blobs; see the module docstring.

    Parameters
    ----------
    blobs : Blobs or ndarray, shape (k, 2)
        Blob centres (u, v), px, strongest first.
    wires : sequence of Wire
        The phantom's parallel wires (``id``, ``point``, ``direction``), any frame.
    nominal_spacing_mm : (ax, ay)
        The scanner's nominal pixel spacing, mm/px: blobs in mm are ``uv * spacing``.
    gate_mm : float
        Final matching gate: a blob farther than this from every registered wire is unmatched,
        and one with a second wire within it is ambiguous.
    coarse_gate_mm : float
        Truncation of the cost while scoring the pair hypotheses.
    scale_range : (float, float)
        Allowed overall scale of pattern -> image mm (speed of sound, nominal spacing error
        and obliquity).
    max_stretch : float
        Largest singular-value ratio of the affine refinement (an oblique plane at angle t
        stretches the pattern by 1/cos t: 1.3 allows ~40 deg).
    allow_mirror : bool
        Also try the mirrored pattern (the side the plane is seen from is unknown).
    min_matches : int
        A registration must match at least this many blobs (2 always fit a similarity).
    max_seed_blobs : int
        Hypotheses are seeded from pairs among this many strongest blobs.
    min_pair_mm : float
        Seed pairs shorter than this (in the image) are skipped: they fix rotation poorly.
    max_hypotheses : int
        Random subsample (``numpy.random.default_rng(seed)``) above this many.
    ambiguity_margin : float
        A different registration whose cost is within ``ambiguity_margin * gate_mm**2`` of the
        best makes the blobs it assigns differently ambiguous. Above 1, a registration that
        explains one blob fewer still counts: one spurious blob that happens to sit on a
        wire cannot break a symmetry of the pattern (e.g. a shift along a column of evenly
        spaced wires).
    max_refined : int
        Number of distinct coarse registrations refined.
    seed : int

    Returns
    -------
    WireRegistration
    """
    uv = np.asarray(blobs.uv if isinstance(blobs, Blobs) else blobs, dtype=float).reshape(-1, 2)
    spacing = np.asarray(nominal_spacing_mm, dtype=float).reshape(2)
    ids, pattern, _ = wire_pattern(wires)
    k = len(uv)
    out = WireRegistration(dropped=[])
    if k < min_matches:
        out.dropped = [(i, f"too few blobs to register the pattern ({k} < {min_matches})") for i in range(k)]
        return out
    B = uv * spacing
    patterns = {False: pattern}
    if allow_mirror:
        patterns[True] = pattern * np.array([1.0, -1.0])
    hyps = _pair_hypotheses(B, patterns, scale_range, max_seed_blobs, min_pair_mm)
    total = sum(len(A) for _, A in hyps)
    if total == 0:
        out.dropped = [(i, "no pair of blobs is spaced like any pair of wires") for i in range(k)]
        return out
    rng = np.random.default_rng(seed)
    if total > max_hypotheses:
        frac = max_hypotheses / total
        hyps = [(mi, A[rng.random(len(A)) < frac]) for mi, A in hyps]
    scored = _score_hypotheses(hyps, patterns, B, coarse_gate_mm)
    cands = _refined_registrations(scored[:max_refined], patterns, B, coarse_gate_mm, gate_mm, scale_range,
                                   max_stretch, min_matches)
    if not cands:
        out.dropped = [(i, f"no registration of the wire pattern matches >= {min_matches} blobs") for i in range(k)]
        return out
    cost, mirrored, A, w, d1, d2 = cands[0]
    out.transform, out.mirrored, out.cost = A, bool(mirrored), cost
    conflict, out.ambiguous_with = _ambiguity(cands, k, ambiguity_margin * gate_mm**2)
    reasons = _drop_reasons(w, d1, d2, conflict, ids, gate_mm)
    matched = [i for i in range(k) if i not in reasons]
    matched.sort(key=lambda i: int(w[i]))
    out.matches = [(ids[w[i]], uv[i].copy()) for i in matched]
    out.residual_mm = np.array([d1[i] for i in matched])
    out.blob_index = np.array(matched, dtype=int)
    out.dropped = sorted(reasons.items())
    return out


def _pair_hypotheses(B, patterns, scale_range, max_seed_blobs, min_pair_mm):
    """Similarities from (blob pair, wire pair) correspondences whose lengths agree within
    ``scale_range``: a list of (mirrored, (h, 2, 3) array), empty arrays left out."""
    pattern = patterns[False]
    k, n = len(B), len(pattern)
    m = min(k, max_seed_blobs)
    bi, bj = np.triu_indices(m, 1)
    db = np.linalg.norm(B[bi] - B[bj], axis=1)
    keep = db >= min_pair_mm
    bi, bj, db = bi[keep], bj[keep], db[keep]
    wa, wb = np.nonzero(~np.eye(n, dtype=bool))
    dw = np.linalg.norm(pattern[wa] - pattern[wb], axis=1)
    okw = dw > 1e-9
    wa, wb, dw = wa[okw], wb[okw], dw[okw]
    ratio = db[:, None] / dw[None, :]
    hb, hw = np.nonzero((ratio >= scale_range[0]) & (ratio <= scale_range[1]))
    hyps = []
    for mirrored, Pm in patterns.items():
        if len(hb) == 0:
            break
        A = _similarity_from_pairs(Pm[wa[hw]], Pm[wb[hw]], B[bi[hb]], B[bj[hb]])
        hyps.append((mirrored, A))
    return hyps


def _score_hypotheses(hyps, patterns, B, coarse_gate_mm):
    """Score each hypothesis by the truncated squared distance of every blob to its nearest
    predicted wire, keeping the best hypothesis per distinct coarse assignment so that the
    runner-up registrations (needed to detect ambiguity) are not crowded out by copies of
    the best. Returns (cost, mirrored, A) sorted by cost."""
    best_per_key: dict = {}
    for mirrored, A in hyps:
        Pm = patterns[mirrored]
        for c0 in range(0, len(A), 4000):
            Ac = A[c0 : c0 + 4000]
            pred = np.einsum("hij,nj->hni", Ac[:, :, :2], Pm) + Ac[:, None, :, 2]  # (h, n, 2)
            d2all = ((B[None, :, None, :] - pred[:, None, :, :]) ** 2).sum(-1)  # (h, k, n)
            near = d2all.argmin(-1)
            d2 = np.take_along_axis(d2all, near[..., None], -1)[..., 0]
            cost = np.minimum(d2, coarse_gate_mm**2).sum(-1)
            labels = np.where(d2 < coarse_gate_mm**2, near, -1)
            order = np.argsort(cost)[:200]
            for h in order:
                key = (mirrored, labels[h].tobytes())
                if key not in best_per_key or cost[h] < best_per_key[key][0]:
                    best_per_key[key] = (float(cost[h]), mirrored, Ac[h])
    return sorted(best_per_key.values(), key=lambda x: x[0])


def _refined_registrations(scored, patterns, B, coarse_gate_mm, gate_mm, scale_range, max_stretch, min_matches):
    """Refine the given coarse registrations, keep one per distinct final assignment:
    a list of (cost, mirrored, A, wire per blob, nearest distance, second distance), best first."""
    cands = []
    seen = set()
    gates = [coarse_gate_mm, 0.5 * (coarse_gate_mm + gate_mm), 0.5 * (coarse_gate_mm + gate_mm), gate_mm, gate_mm, gate_mm]
    for _, mirrored, A in scored:
        Pm = patterns[mirrored]
        A = _refine(A, Pm, B, gates, scale_range, max_stretch, min_matches)
        w, d1, d2 = _assign(A, Pm, B, gate_mm)
        if (w >= 0).sum() < min_matches:
            continue
        key = tuple(w.tolist())
        if key in seen:
            continue
        seen.add(key)
        cands.append((_cost(A, Pm, B, gate_mm), mirrored, A, w, d1, d2))
    cands.sort(key=lambda c: c[0])
    return cands


def _ambiguity(cands, k, margin_mm2):
    """Blobs that another registration, within ``margin_mm2`` of the best's cost, assigns
    differently: ((k,) bool, the first such registration or None)."""
    cost, w = cands[0][0], cands[0][3]
    conflict = np.zeros(k, bool)
    ambiguous_with = None
    for c2, _, A2, w2, _, _ in cands[1:]:
        if c2 > cost + margin_mm2:
            break
        # A genuinely different registration (some blob gets another wire) makes every blob
        # it does not give the same wire ambiguous, including those it leaves unmatched.
        if ((w >= 0) & (w2 >= 0) & (w != w2)).any():
            conflict |= (w >= 0) & (w2 != w)
            if ambiguous_with is None:
                ambiguous_with = A2
    return conflict, ambiguous_with


def _drop_reasons(w, d1, d2, conflict, ids, gate_mm) -> dict[int, str]:
    """Why each unmatched blob is dropped under the best registration: {blob index: reason}."""
    k = len(w)
    reasons: dict[int, str] = {}
    for i in range(k):
        if w[i] < 0:
            reasons[i] = f"no wire within {gate_mm:g} mm (nearest {d1[i]:.2f} mm)"
        elif d2[i] < gate_mm:
            reasons[i] = f"two wires within {gate_mm:g} mm ({d1[i]:.2f}, {d2[i]:.2f} mm): cannot tell them apart"
        elif conflict[i]:
            reasons[i] = "ambiguous: another registration of the pattern fits nearly as well and gives another wire"
    by_wire: dict[int, list[int]] = {}
    for i in range(k):
        if i not in reasons:
            by_wire.setdefault(int(w[i]), []).append(i)
    for wi, idx in by_wire.items():
        if len(idx) > 1:
            idx = sorted(idx, key=lambda i: d1[i])
            if d1[idx[1]] < 2.0 * d1[idx[0]] + 0.25 * gate_mm:
                for i in idx:
                    reasons[i] = f"several blobs claim wire {ids[wi]}"
            else:
                for i in idx[1:]:
                    reasons[i] = f"wire {ids[wi]} already matched by a closer blob"
    return reasons


def assign_wires(blobs, wires, nominal_spacing_mm, **kwargs) -> list:
    """Assign blobs to the phantom's wires by the wires' geometric pattern alone.

    Parameters
    ----------
    blobs : Blobs or ndarray, shape (k, 2)
        Blob centres (u, v), px, strongest first (as from :func:`detect_blobs`).
    wires : sequence of Wire
        The phantom's parallel wires.
    nominal_spacing_mm : (ax, ay)
        The scanner's nominal pixel spacing, mm/px.
    **kwargs
        Passed to :func:`register_wires` (gates, scale range, mirror, ...).

    Returns
    -------
    list of (wire_id, uv)
        ``uv`` (2,) px; unmatched and ambiguous blobs are left out (see
        :func:`register_wires` for the reasons).
    """
    return register_wires(blobs, wires, nominal_spacing_mm, **kwargs).matches
