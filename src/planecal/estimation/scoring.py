"""The measurement set RANSAC scores: input checks, ids, and the vectorised MSAC scorer.

Scoring is MSAC over **slots** ``(frame, plane)``: each slot costs the residual of the
measurement assigned to it, or ``2 threshold^2`` if none is. A slot takes at most one line
(several candidates of a frame compete for its plane) and a line at most one plane (in
multi-plane data a line is paired with each plane, but it images only one): each line
first keeps its best plane, then each slot its best remaining line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import InsufficientMeasurementsError
from planecal.estimation import scoring_kernel
from planecal.solvers.batch import COMPILED as _SOLVER_COMPILED
from planecal.solvers.batch_kernel import load_or_defer

#: Whether :meth:`Scorer.score_and_support` and :meth:`Scorer.hits` use the compiled scorer
#: (:mod:`planecal.estimation.scoring_kernel`): numba installed and ``PLANECAL_COMPILED`` not "0".
COMPILED = _SOLVER_COMPILED and scoring_kernel.AVAILABLE
if COMPILED:  # loaded at import, as the minimal solver's kernel: no timed call pays the load
    load_or_defer("scorer", scoring_kernel.load)


def group_ids(frames: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Integer ids of the distinct (frame, row) pairs."""
    key = np.concatenate([frames[:, None].astype(float), rows.reshape(len(rows), -1)], axis=1)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    return inv.ravel()


class Scorer:
    """Vectorised residuals and the slot assignment for a fixed measurement set.

    The assignment: each line first keeps only its best plane (lowest cost), then each
    (frame, plane) slot keeps its best remaining line. Both constraints hold by
    construction; with one plane per line the first step does nothing and the second is the
    plain slot-wise minimum.
    """

    def __init__(self, planes, segments, slot, line, threshold, compiled: bool | None = None):
        self.n = planes[:, :3]
        self.d = planes[:, 3]
        self.seg = segments
        self.T = float(threshold)
        self.compiled = COMPILED if compiled is None else bool(compiled)
        self.slot_order = np.argsort(slot, kind="stable")
        self.slot_starts = np.flatnonzero(np.r_[True, np.diff(slot[self.slot_order]) != 0])
        self.slot_sizes = np.diff(np.r_[self.slot_starts, len(slot)])
        self.slot_rank = np.repeat(np.arange(len(self.slot_starts)), self.slot_sizes)  # slot of each sorted entry
        pair = np.unique(np.stack([line, slot], axis=1), axis=0)
        self.shared_lines = bool(np.any(np.bincount(pair[:, 0]) > 1))
        self.line_order = np.argsort(line, kind="stable")
        self.line_starts = np.flatnonzero(np.r_[True, np.diff(line[self.line_order]) != 0])
        self.line_sizes = np.diff(np.r_[self.line_starts, len(line)])

    def errors(self, R, t, scale):
        """Residuals r (H, N) (eq. 17, px^2) and largest end-point distances e (H, N)."""
        h1 = R[:, :, 0] * scale[:, 0:1]
        h2 = R[:, :, 1] * scale[:, 1:2]
        A = h1 @ self.n.T
        B = h2 @ self.n.T
        C = t @ self.n.T + self.d
        with np.errstate(invalid="ignore", divide="ignore"):
            g = np.sqrt(A * A + B * B)
            dw = (A * self.seg[:, 0, 0] + B * self.seg[:, 0, 1] + C) / g
            dz = (A * self.seg[:, 1, 0] + B * self.seg[:, 1, 1] + C) / g
        r = dw * dw + dz * dz
        e = np.maximum(np.abs(dw), np.abs(dz))
        bad = ~np.isfinite(e)
        r[bad] = np.inf
        e[bad] = np.inf
        return r, e

    def _costs(self, r, e, T=None):
        """(H, N) costs after the one-plane-per-line step, for threshold T (default: own)."""
        T = self.T if T is None else float(T)
        out = 2.0 * T * T
        cost = np.where(e <= T, r, out)
        if self.shared_lines:
            g = cost[:, self.line_order]
            best = np.minimum.reduceat(g, self.line_starts, axis=1)
            keep = g <= np.repeat(best, self.line_sizes, axis=1)
            cost = np.empty_like(cost)
            cost[:, self.line_order] = np.where(keep, g, out)
        return cost

    def scores(self, r, e):
        """MSAC costs (H,) of the assignment."""
        cost = self._costs(r, e)
        return np.minimum.reduceat(cost[:, self.slot_order], self.slot_starts, axis=1).sum(axis=1)

    def support(self, r, e, T):
        """Slots (H,) the assignment at threshold T fills."""
        cost = self._costs(r, e, T)[:, self.slot_order]
        return (np.minimum.reduceat(cost, self.slot_starts, axis=1) < 2.0 * T * T).sum(axis=1)

    def _kernel_arrays(self):
        """The measurements and groupings as the compiled scorer takes them (contiguous copies,
        made once: ``self.n`` is a strided view of the planes)."""
        if getattr(self, "_kernel", None) is None:
            self._kernel = scoring_kernel.kernel_arrays(self.n, self.d, self.seg, self.line_order, self.line_starts,
                                                        self.slot_order, self.slot_starts)
        return self._kernel

    def score_and_support(self, R, t, scale, wide_T):
        """MSAC costs (H,) (as :meth:`scores`) and slots filled at ``wide_T`` (H,) (as
        :meth:`support`) of hypotheses ``R (H, 3, 3), t (H, 3), scale (H, 2)``: compiled when
        :attr:`compiled` (equal to rounding), else by :meth:`errors`."""
        if self.compiled:
            n, d, seg, groups = self._kernel_arrays()
            return scoring_kernel.score(R, t, scale, n, d, seg, self.T, wide_T, self.shared_lines, *groups)
        r, e = self.errors(R, t, scale)
        return self.scores(r, e), self.support(r, e, wide_T)

    def hits(self, R, t, scale, T):
        """Measurements (H,) whose largest end-point distance is at most ``T`` px."""
        if self.compiled:
            n, d, seg, _ = self._kernel_arrays()
            return scoring_kernel.hits(R, t, scale, n, d, seg, T)
        _, e = self.errors(R, t, scale)
        return (e <= T).sum(axis=1)

    def assign_model(self, R, t, scale, T=None):
        """Inlier mask (N,) and MSAC cost of one hypothesis ``R (3, 3), t (3,), scale (2,)`` at
        threshold T (default: own): :meth:`assign` of :meth:`errors`, compiled when
        :attr:`compiled` (equal to rounding)."""
        T = self.T if T is None else float(T)
        if self.compiled:
            n, d, seg, groups = self._kernel_arrays()
            return scoring_kernel.assign(R, t, scale, n, d, seg, T, self.shared_lines, *groups)
        r, e = self.errors(R[None], t[None], scale[None])
        return self.assign(r[0], e[0], T)

    def assign(self, r, e, T=None):
        """Inlier mask (N,) and MSAC cost of the assignment for one hypothesis (r, e: (N,)),
        at threshold T (default: own)."""
        T = self.T if T is None else float(T)
        cost = self._costs(r[None], e[None], T)[0]
        g = cost[self.slot_order]
        best = np.minimum.reduceat(g, self.slot_starts)
        # each filled slot's first minimum (np.argmin's choice), without a loop over slots
        pos = np.flatnonzero(g == best[self.slot_rank])
        first = np.ones(len(pos), bool)
        first[1:] = self.slot_rank[pos[1:]] != self.slot_rank[pos[:-1]]
        pos = pos[first]
        inl = np.zeros(len(r), bool)
        inl[self.slot_order[pos[best[self.slot_rank[pos]] < 2.0 * T * T]]] = True
        return inl, float(best.sum())


def cal_arrays(cal: Calibration):
    return cal.rotation[None], cal.translation[None], cal.scale[None]


@dataclass(frozen=True)
class Problem:
    """The usable measurements, normalised, with their frame, slot and line ids.

    ``idx`` indexes the caller's arrays; ``frame_idx`` (0..F-1), ``slot`` and ``line`` are
    dense ids over the usable set; ``sampleable`` marks what minimal samples may draw.
    """

    n_input: int
    idx: np.ndarray
    planes: np.ndarray
    segments: np.ndarray
    frames: np.ndarray
    frame_idx: np.ndarray
    n_frames: int
    slot: np.ndarray
    line: np.ndarray
    sampleable: np.ndarray

    def subset(self, keep) -> Problem:
        """The measurements ``keep`` (mask over the usable set), every one sampleable, their ids
        re-densified in the same order (so that the slot assignment is that of
        :func:`check_inputs` on those measurements)."""
        keep = np.asarray(keep, bool)
        dense = [np.unique(a[keep], return_inverse=True)[1].ravel() for a in (self.frame_idx, self.slot, self.line)]
        return Problem(self.n_input, self.idx[keep], self.planes[keep], self.segments[keep], self.frames[keep],
                       dense[0], int(dense[0].max()) + 1 if keep.any() else 0, dense[1], dense[2],
                       np.ones(int(keep.sum()), bool))


def check_inputs(planes, segments, threshold_px, confidence, frames, line_ids, plane_ids, sample_mask,
                  sample_size) -> Problem:
    """Validate shapes and values, drop unusable measurements, build the ids.

    Raises ValueError for malformed input and InsufficientMeasurementsError when fewer than
    ``sample_size`` usable measurements or frames remain.
    """
    P = np.asarray(planes, dtype=float)
    S = np.asarray(segments, dtype=float)
    if P.ndim != 2 or P.shape[1] != 4:
        raise ValueError(f"ransac: planes must have shape (N, 4), got {P.shape}")
    if S.shape != (len(P), 2, 2):
        raise ValueError(f"ransac: segments must have shape ({len(P)}, 2, 2), got {S.shape}")
    if not threshold_px > 0:
        raise ValueError(f"ransac: threshold_px must be > 0, got {threshold_px}")
    if not 0 < confidence < 1:
        raise ValueError(f"ransac: confidence must be in (0, 1), got {confidence}")
    N = len(P)
    fr = np.arange(N) if frames is None else np.asarray(frames)
    if fr.shape != (N,):
        raise ValueError(f"ransac: frames must have shape ({N},), got {fr.shape}")
    sm = np.ones(N, bool) if sample_mask is None else np.asarray(sample_mask, bool)
    if sm.shape != (N,):
        raise ValueError(f"ransac: sample_mask must have shape ({N},), got {sm.shape}")

    norms = np.linalg.norm(P[:, :3], axis=1) if N else np.zeros(0)
    usable = (
        np.all(np.isfinite(P), axis=1)
        & np.all(np.isfinite(S), axis=(1, 2))
        & (norms > 1e-12)
        & (np.linalg.norm(S[:, 1] - S[:, 0], axis=1) > 1e-9 if N else np.zeros(0, bool))
    )
    idx = np.flatnonzero(usable)
    if len(idx) < sample_size:
        raise InsufficientMeasurementsError(
            f"ransac: {len(idx)} usable measurements (of {N}); at least {sample_size} are needed"
        )
    Pu = P[idx] / norms[idx, None]
    Su = S[idx]
    fu = fr[idx]
    frame_vals, frame_idx = np.unique(fu, return_inverse=True)
    F = len(frame_vals)
    if F < sample_size:
        raise InsufficientMeasurementsError(
            f"ransac: measurements come from {F} distinct frames; at least {sample_size} are needed"
        )
    slot = group_ids(frame_idx, Pu) if plane_ids is None else group_ids(frame_idx, np.asarray(plane_ids)[idx, None])
    line = group_ids(frame_idx, Su) if line_ids is None else group_ids(frame_idx, np.asarray(line_ids)[idx, None])
    return Problem(N, idx, Pu, Su, fu, frame_idx, F, slot, line, sm[idx])
