"""Which paired image the foreground processes next, and which it skips because it fell behind.

Contract: the images the pairing released (:mod:`planecal.live.pairing`, by their time stamps)
wait here, in time-stamp order, and :meth:`FrameScheduler.take` hands out the next one to
process and the ones to skip, each skipped one with its reason. The rule (docs/live.md, "Keeping
up with the stream"):

- while the foreground keeps up (its median time per image over the last :data:`WINDOW` images is
  at most the stream's median interval between images), every ready image is processed, oldest
  first: a burst released at once by one tracker sample is not a backlog;
- when it is slower than the stream, the newest ready image is processed and the older ready ones
  are skipped ("processing N ms per image is slower than the stream, M ms between images");
- whatever the rates, an image that has waited more than ``max_wait_s`` since it became ready
  while a newer one is ready is skipped (the status would lag by more than that);
- with ``every_frame`` (replays) nothing is skipped; at the end of the stream (``final``) what is
  ready is processed in order. At most :data:`MAX_READY` images wait (then the oldest is skipped).
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

__all__ = ["FrameScheduler", "WINDOW", "MAX_WAIT_S", "MAX_READY"]

#: Images over which the processing time and the stream's interval are medians.
WINDOW = 20
#: A ready image is skipped when it has waited longer than this (s) and a newer one is ready.
MAX_WAIT_S = 0.5
#: Ready images held at most.
MAX_READY = 64


class FrameScheduler:
    """See the module docstring.

    Parameters
    ----------
    every_frame : bool
        Process every image, however far behind (replays served as fast as read).
    max_wait_s : float
    """

    def __init__(self, every_frame: bool = False, max_wait_s: float = MAX_WAIT_S):
        self.every_frame = bool(every_frame)
        self.max_wait_s = float(max_wait_s)
        self.ready: deque = deque()  # (Paired, time it became ready)
        self.proc_s: deque = deque(maxlen=WINDOW)
        self.stamps: deque = deque(maxlen=WINDOW + 1)

    def received(self, timestamp: float) -> None:
        """An image of the stream arrived (its time stamp, for the stream's rate)."""
        self.stamps.append(float(timestamp))

    def add(self, paired, now: float | None = None) -> list:
        """Images the pairing released; returns those skipped at once because too many wait."""
        now = time.monotonic() if now is None else now
        for p in paired:
            self.ready.append((p, now))
        out = []
        while len(self.ready) > MAX_READY and not self.every_frame:
            out.append((self.ready.popleft()[0], f"skipped: more than {MAX_READY} images were waiting to be processed"))
        return out

    def processed(self, seconds: float) -> None:
        """The foreground's wall time on the image it took last."""
        self.proc_s.append(float(seconds))

    def interval_s(self) -> float:
        """The stream's median interval between images (s; inf before two images)."""
        t = np.asarray(self.stamps, float)
        d = np.diff(t)
        d = d[d > 0]
        return float(np.median(d)) if d.size else float("inf")

    def per_image_s(self) -> float:
        return float(np.median(self.proc_s)) if self.proc_s else 0.0

    def take(self, now: float | None = None, final: bool = False):
        """``(Paired or None, [(Paired, reason), ...] skipped)``."""
        if not self.ready:
            return None, []
        if self.every_frame or final:
            return self.ready.popleft()[0], []
        now = time.monotonic() if now is None else now
        skipped = []
        p, d = self.per_image_s(), self.interval_s()
        if len(self.ready) > 1 and p > d:
            why = (f"skipped: processing ({1e3 * p:.0f} ms per image) is slower than the stream "
                   f"({1e3 * d:.0f} ms between images)")
            while len(self.ready) > 1:
                skipped.append((self.ready.popleft()[0], why))
        while len(self.ready) > 1 and now - self.ready[0][1] > self.max_wait_s:
            waited = now - self.ready[0][1]
            skipped.append((self.ready.popleft()[0], f"skipped: waited {waited:.2f} s to be processed while newer "
                                                     "images were ready"))
        return self.ready.popleft()[0], skipped
