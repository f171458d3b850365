"""Pairing streamed images with tracker poses by time stamp.

An OpenIGTLink IMAGE stamped ``t`` gets the probe pose at ``t + tracker_lag_s`` (PLUS's
convention: positive when the tracker stamps an event later than the video; docs/dataset_format.md):
the TRANSFORM sample stamped exactly then (PlusServer sends both with the tracked frame's time
stamp), or else the interpolation between the valid samples around that time, rotation on SO(3)
(:func:`planecal.tracking.interpolate.interpolate_poses`, as the offline tracking stage does for a
separate tracker stream). Samples whose status is not OK are left out. An image waits until a
valid sample at or after its time has arrived; it is dropped, with the reason, when its time is
before the first sample, falls in a gap of more than 5 median sample intervals, or its exact
sample is invalid (PLUS: the tool was out of view), or when the stream ends before it is paired.

Images are released by their time stamps: each as soon as the sample it needs has arrived,
however many one sample releases at once (a 5 Hz tracker with 20 Hz video releases four images
per sample: none of them is late). Memory is bounded on an endless stream: the samples older
than every image still waiting (less :data:`KEEP_SAMPLES_BEFORE` samples) are forgotten, at
most :data:`MAX_SAMPLES` are kept, and at most ``max_pending`` images wait for their pose (a
tracker that stopped: the oldest is then dropped with the reason).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from planecal.geometry import pose_problem
from planecal.tracking.interpolate import default_max_gap_s, interpolate_poses

__all__ = ["Paired", "PosePairer", "MAX_PENDING", "MAX_SAMPLES"]

#: Images waiting for their pose at most (then the oldest is dropped, with the reason).
MAX_PENDING = 64
#: Valid tracker samples kept at most (the newest), and kept before the oldest waiting image.
MAX_SAMPLES = 2000
KEEP_SAMPLES_BEFORE = 50


@dataclass(frozen=True, eq=False)
class Paired:
    """An image with its pose (or the reason it has none).

    Attributes
    ----------
    timestamp : float
        The image's time stamp, s.
    image : ndarray (h, w) uint8
    pose : ndarray (4, 4) or None
        ``reference_from_marker`` at ``timestamp + lag``.
    reason : str
        Why ``pose`` is None (``""`` otherwise).
    how : str
        ``"exact"`` (a sample at that time) or ``"interpolated"``.
    info : object
        What the caller gave with the image (``planecal live``: when it was received, its spacing).
    """

    timestamp: float
    image: np.ndarray
    pose: np.ndarray | None
    reason: str = ""
    how: str = ""
    info: object = None


class PosePairer:
    """Buffers TRANSFORM samples and IMAGEs and pairs them (see the module docstring).

    Parameters
    ----------
    tracker_lag_s : float
        The constant by which the tracker lags the video (s).
    max_gap_s : float, optional
        The longest gap between samples bridged (default: 5 median intervals of the samples so far).
    """

    def __init__(self, tracker_lag_s: float = 0.0, max_gap_s: float | None = None, max_pending: int = MAX_PENDING):
        self.lag = float(tracker_lag_s)
        self.max_gap_s = max_gap_s
        self.max_pending = max(1, int(max_pending))
        self.times: list[float] = []  # valid samples, sorted
        self.poses: list[np.ndarray] = []
        self.invalid: dict[float, str] = {}  # time -> status of samples that were not OK
        self.pending: list[tuple] = []  # (time, image, info)
        self.n_samples = 0
        self.overflow: list[Paired] = []  # images dropped because too many waited

    def add_pose(self, timestamp: float, matrix, status: str = "OK") -> None:
        """A TRANSFORM sample; ``status`` other than ``OK`` (PLUS's ``TransformStatus``) marks it invalid."""
        t = float(timestamp)
        self.n_samples += 1
        T = np.asarray(matrix, float)
        why = "" if status.upper() == "OK" else f"TransformStatus {status}"
        if not why:
            why = pose_problem(T)
        if why:
            self.invalid[t] = why
            if len(self.invalid) > MAX_SAMPLES:
                self.invalid.pop(next(iter(self.invalid)))
            return
        k = bisect.bisect_left(self.times, t)
        if k < len(self.times) and self.times[k] == t:
            self.poses[k] = T  # a repeated time stamp: the newer sample wins
            return
        self.times.insert(k, t)
        self.poses.insert(k, T)
        self.invalid.pop(t, None)

    def add_image(self, timestamp: float, image, info=None) -> None:
        self.pending.append((float(timestamp), image, info))
        if len(self.pending) > self.max_pending:
            t, img, inf = self.pending.pop(0)
            self.overflow.append(Paired(t, img, None, f"no tracker pose: still unpaired when {self.max_pending} newer "
                                                      "images were waiting for theirs", info=inf))

    def ready(self, final: bool = False) -> list[Paired]:
        """Images that can be paired now (or dropped), in time-stamp order; with ``final`` (the
        stream ended) every pending image is settled."""
        out, keep = self.overflow, []
        self.overflow = []
        gap = self.max_gap_s if self.max_gap_s is not None else max(default_max_gap_s(self.times[-200:]), 1e-9)
        for t, img, info in self.pending:
            p = self._pair(t, img, final, gap, info)
            (keep.append((t, img, info)) if p is None else out.append(p))
        self.pending = keep
        self._prune()
        return sorted(out, key=lambda p: p.timestamp)

    def _prune(self) -> None:
        """Forget the samples no waiting or later image can need (see the module docstring)."""
        if not self.times:
            return
        oldest = min([t for t, _, _ in self.pending], default=np.inf) + self.lag
        k = bisect.bisect_left(self.times, oldest) - KEEP_SAMPLES_BEFORE
        k = max(k, len(self.times) - MAX_SAMPLES)
        if k > 0:
            del self.times[:k], self.poses[:k]

    def _pair(self, t: float, img, final: bool, gap: float, info=None) -> Paired | None:
        q = t + self.lag
        if q in self.invalid and (self.lag == 0.0 or not self.times):
            return Paired(t, img, None, f"invalid pose: {self.invalid[q]}", info=info)
        k = bisect.bisect_left(self.times, q)
        if k < len(self.times) and self.times[k] == q:
            return Paired(t, img, self.poses[k], "", "exact", info)
        if k == len(self.times):  # no sample at or after q yet
            if final:
                last = f"{self.times[-1]:.4f} s" if self.times else "none"
                return Paired(t, img, None, f"no tracker pose: the stream ended before a sample at or after "
                                            f"{q:.4f} s (last valid sample: {last})", info=info)
            return None
        if k == 0:
            return Paired(t, img, None, f"no tracker pose: time {q:.4f} s is before the first valid tracker sample "
                                        f"({self.times[0]:.4f} s)", info=info)
        T, ok, why = interpolate_poses([self.times[k - 1], self.times[k]], [self.poses[k - 1], self.poses[k]], [q],
                                       max_gap_s=gap)
        if not ok[0]:
            return Paired(t, img, None, f"no tracker pose: {why[0]}", info=info)
        return Paired(t, img, T[0], "", "interpolated", info)
