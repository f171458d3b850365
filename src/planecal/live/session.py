"""The state of a live calibration session: frames kept, recalibrations, guidance, when to stop.

Per frame (the foreground, which must keep up with the stream): the pose is checked, the frame is
dropped when it repeats a kept one (:class:`planecal.live.selection.FrameSelector`), its line
candidates are detected (:func:`planecal.segmentation.detect_segments`), it is turned into the
mode's measurement (:mod:`planecal.live.modes`) and matched against the current estimate (which
candidate is the plane's line: the closest to the predicted line, within the RANSAC threshold).

In the background (a worker process, so that the foreground keeps its core): the frames kept so
far are recalibrated (:mod:`planecal.live.recalibrate`), again as soon as one finishes and new
frames are there, and the guidance (:func:`planecal.trust.guidance.advise`) is computed on the
frames the result explains (its inliers), starting from the last frame's pose. The session is
done (the stop rule) when the calibration is ``confident`` and its least determined direction,
as the written calibration states it (the misfit-aware jackknife std,
:meth:`planecal.live.recalibrate.Recalibration.stated`), is at most the target.

Memory is bounded on an endless stream: at most ``max_kept`` frames are kept (with their images,
for the recording; then the session ends, ``max_kept``), and the per-frame logs keep the last
:data:`LOG_FRAMES` entries with running counts.
"""

from __future__ import annotations

import logging
import time
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np

# ``import planecal.trust`` before ``planecal.estimation`` runs into the trust -> estimation ->
# trust cycle of the package __init__ files; importing estimation first resolves it.
import planecal.estimation  # noqa: F401
from planecal.live.defaults import DEFAULT_TARGET_MM, GUIDANCE_FRACTION, MAX_KEPT
from planecal.live.selection import FrameSelector

log = logging.getLogger(__name__)

__all__ = ["LiveSession", "FrameRecord", "DEFAULT_TARGET_MM", "MAX_KEPT", "LOG_FRAMES"]

#: Per-frame log entries kept (drop reasons, latencies): the last this many, counts of all.
LOG_FRAMES = 5000


@dataclass(eq=False)
class FrameRecord:
    """A kept frame: ``index`` (its id, and its index in the saved recording), the image's time
    stamp, the image (None in simulations without images), the pose, the candidates (as
    :func:`planecal.segmentation.detect_segments` returns them, or segments and points), the mode's
    measurement, and which image of the stream it was (``received``)."""

    index: int
    timestamp: float
    image: np.ndarray | None
    pose: np.ndarray
    cands: list
    frame: object
    received: int


@dataclass(frozen=True)
class _Lines:
    """Candidates given as segments and points (simulations), shaped like ``Candidate``."""

    segment: np.ndarray
    points: np.ndarray
    score: float = 1.0
    line: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rms_px: float = 0.0
    contrast: float = 0.0


def _ignore_sigint():  # in the worker: Ctrl-C is the session's to handle
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _call(job):
    fn, args, kwargs = job
    return fn(*args, **kwargs)


def _recalibrate_and_advise(job, poses, lines, guidance: dict):
    """The recalibration of ``job`` and the guidance on its result, in one call (the worker's:
    the foreground then only takes the result).

    ``poses`` (4, 4) and ``lines`` (each frame's candidates' points) of the frames given, in order;
    ``guidance``: ``plane_unknown``, ``image_size``, ``mask``, ``target_mm``. Returns
    ``(Recalibration, Advice or None)``; the advice starts from the last frame's pose."""
    from planecal.trust.guidance import GuidanceModel, advise

    recal = _call(job)
    if recal.calibration is None:
        return recal, None
    ids = [k for k in sorted(recal.inliers) if k < len(poses)]
    if len(ids) < 3:
        return recal, None
    model = GuidanceModel(recal.calibration, recal.plane, guidance["plane_unknown"], guidance["image_size"],
                          guidance["mask"])
    adv = advise(model, [poses[k] for k in ids], [np.asarray(lines[k][recal.inliers[k]], float) for k in ids],
                 target_mm=guidance["target_mm"], base_pose=poses[-1])
    return recal, adv


class LiveSession:
    """A live calibration in progress (see the module docstring).

    Parameters
    ----------
    mode : UnknownPlaneMode or KnownPlaneMode
    target_mm : float
        The stated least determined direction's std (mm of mapped points) at most this to stop
        (and confident).
    selector : FrameSelector, optional
    segmentation : dict, optional
        ``segmentation`` options (the schema's defaults otherwise), checked by :meth:`prepare`
        (the segmentation's compiled kernels load then, not when the session is made).
    background : bool
        Recalibrate in a worker process (True) or in-line after every ``recalibrate_every`` kept
        frames (False: deterministic, for simulations and tests).
    recalibrate_every : int
        In-line mode only.
    max_kept : int
        Kept frames at most; the session then ends (``stop_key`` ``"max_kept"``).
    """

    def __init__(self, mode, *, target_mm: float = DEFAULT_TARGET_MM, selector: FrameSelector | None = None,
                 segmentation: dict | None = None, background: bool = True, recalibrate_every: int = 1,
                 max_kept: int = MAX_KEPT):
        self.mode = mode
        self._sized = False  # the first image's size given to the mode (a dataset's refuses another)
        self.target_mm = float(target_mm)
        self.selector = selector if selector is not None else FrameSelector()
        self.segmentation = segmentation
        self.seg_options = None  # made by prepare(): importing the segmentation loads its compiled kernels
        self.background = bool(background)
        self.recalibrate_every = max(1, int(recalibrate_every))
        self.max_kept = max(int(max_kept), int(mode.min_frames))
        self.records: list[FrameRecord] = []
        self.dropped: deque = deque(maxlen=LOG_FRAMES)  # (received index, reason): the last ones
        self.n_dropped = 0
        self.dropped_by_reason: Counter = Counter()
        self.received = 0
        self.recal = None  # the last Recalibration
        self.advice = None
        self.matched: dict[int, int] = {}  # frames matched to the estimate since it was computed
        self.history: list[dict] = []
        self.frame_cpu_s: deque = deque(maxlen=LOG_FRAMES)
        self.frame_wall_s: deque = deque(maxlen=LOG_FRAMES)
        self.latency_s: deque = deque(maxlen=LOG_FRAMES)  # receive to status (planecal.live.client)
        self.stop_reason: str | None = None
        self.stop_key: str | None = None
        self._submitted = 0
        self._future = None
        self._executor = None
        self._rebuild = False

    def prepare(self) -> None:
        """Load the line detection (its compiled kernels: seconds, tens of seconds the first time
        after an install) and check the ``segmentation`` options; the first image does it if
        this was not called."""
        if self.seg_options is None:
            from planecal.segmentation import SegmentationOptions

            self.seg_options = SegmentationOptions.from_config(self.segmentation)

    def spawn(self, mode) -> LiveSession:
        """A new session with this one's settings on ``mode`` (a new segment of the stream)."""
        return LiveSession(mode, target_mm=self.target_mm, selector=FrameSelector(self.selector.min_motion_mm,
                                                                                  self.selector.lever_mm),
                           segmentation=self.segmentation, background=self.background,
                           recalibrate_every=self.recalibrate_every, max_kept=self.max_kept)

    # ------------------------------------------------------------------ frames
    def add_image(self, image, pose, timestamp: float, reason: str = "") -> dict:
        """Take one streamed image with its pose (None with ``reason``: the pose could not be had).

        Returns ``{"kept": bool, "reason": str, "record": FrameRecord | None, "chosen": int | None}``.
        """
        from planecal.segmentation import detect_segments

        self.prepare()
        c0, w0 = time.process_time(), time.perf_counter()
        image = np.asarray(image)
        if not self._sized:  # a dataset's mode refuses (DatasetError) images of another size than its own
            self.mode.set_image_size((image.shape[1], image.shape[0]))
            self._sized = True
        elif tuple(self.mode.image_size) != (image.shape[1], image.shape[0]):
            # planecal.live.client starts a new segment (a new session) for a new geometry
            raise ValueError(f"an image of {image.shape[1]}x{image.shape[0]} px in a session of "
                             f"{self.mode.image_size[0]}x{self.mode.image_size[1]} px images")
        out = self._take(pose, timestamp, reason, image, lambda: detect_segments(image, self.mode.mask,
                                                                                 params=self.seg_options))
        self.frame_cpu_s.append(time.process_time() - c0)
        self.frame_wall_s.append(time.perf_counter() - w0)
        return out

    def add_measured(self, pose, segments, points, timestamp: float, reason: str = "") -> dict:
        """Take one frame given as line candidates (simulations without images)."""
        cands = [_Lines(np.asarray(s, float), np.asarray(p, float)) for s, p in zip(segments, points)]
        return self._take(pose, timestamp, reason, None, lambda: cands)

    def _take(self, pose, timestamp, reason, image, detect) -> dict:
        i = self.received
        self.received += 1
        if pose is None:
            return self._drop(i, reason or "no pose")
        if len(self.records) >= self.max_kept:
            return self._drop(i, f"the session holds its bound of {self.max_kept} kept frames")
        est = self.recal.calibration if self.recal is not None else None
        dup = self.selector.duplicate_of(pose, est, self.mode.image_size)
        if dup is not None:
            return self._drop(i, f"near-duplicate of kept frame {dup[0]} (the image moved {dup[1]:.2f} mm)")
        cands = detect()
        if not cands:
            return self._drop(i, "no line candidate found")
        k = len(self.records)
        if image is not None and self.mode.observe(image):
            self._rebuild = True
        rec = FrameRecord(k, float(timestamp), image, np.asarray(pose, float), list(cands),
                          self.mode.frame(k, pose, cands), i)
        self.records.append(rec)
        self.selector.keep(pose)
        chosen = self._match(rec)
        if chosen is not None:
            self.matched[k] = chosen
        self._maybe_submit()
        if len(self.records) >= self.max_kept and not self.done:
            self.stop_key = "max_kept"
            self.stop_reason = f"the session holds its bound of {self.max_kept} kept frames (--max-kept)"
        return {"kept": True, "reason": "", "record": rec, "chosen": chosen}

    def skip(self, why: str) -> None:
        """An image of the stream not processed (the foreground fell behind; see
        :mod:`planecal.live.schedule`)."""
        i = self.received
        self.received += 1
        self._drop(i, why)

    def _drop(self, i, why) -> dict:
        self.dropped.append((i, why))
        self.n_dropped += 1
        self.dropped_by_reason[_reason_key(why)] += 1
        return {"kept": False, "reason": why, "record": None, "chosen": None}

    def _match(self, rec: FrameRecord) -> int | None:
        """The candidate of ``rec`` on the estimate's predicted line (largest end-point distance
        within the RANSAC threshold), or None."""
        r = self.recal
        if r is None or r.calibration is None:
            return None
        from planecal.estimation.options import RansacOptions
        from planecal.unknown_plane.model import image_lines

        line = image_lines(r.calibration, r.plane, rec.pose[None])[0]
        if not np.all(np.isfinite(line)):
            return None
        segs, _ = self.mode.lines(rec.frame)
        d = [float(np.max(np.abs(np.asarray(s) @ line[:2] + line[2]))) for s in segs]
        k = int(np.argmin(d)) if d else -1
        return k if k >= 0 and d[k] <= RansacOptions().threshold_px else None

    def predicted_line(self, pose):
        """The estimate's image line of the plane in a frame with ``pose`` (or None)."""
        r = self.recal
        if r is None or r.calibration is None:
            return None
        from planecal.unknown_plane.model import image_lines

        line = image_lines(r.calibration, r.plane, np.asarray(pose, float)[None])[0]
        return line if np.all(np.isfinite(line)) else None

    # ------------------------------------------------------------------ recalibration
    def _frames(self, n=None):
        recs = self.records if n is None else self.records[:n]
        if self._rebuild:
            for r in self.records:
                r.frame = self.mode.frame(r.index, r.pose, r.cands)
            self._rebuild = False
        return [r.frame for r in recs]

    def _maybe_submit(self) -> None:
        n = len(self.records)
        if n < self.mode.min_frames or n <= self._submitted:
            return
        if not self.background:
            if n - self._submitted >= self.recalibrate_every:
                self._submitted = n
                self._done(*_recalibrate_and_advise(*self._job()))
            return
        if self._future is not None:
            return
        if self._executor is None:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self._executor = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"),
                                                 initializer=_ignore_sigint)
        self._submitted = n
        self._future = self._executor.submit(_recalibrate_and_advise, *self._job())

    def _job(self, n=None):
        frames = self._frames(n)
        recs = self.records[: len(frames)]
        guidance = {"plane_unknown": self.mode.plane_unknown, "image_size": self.mode.image_size,
                    "mask": self.mode.mask, "target_mm": GUIDANCE_FRACTION * self.target_mm}
        return (self.mode.job(frames), [r.pose for r in recs], [self.mode.lines(r.frame)[1] for r in recs], guidance)

    def poll(self, wait: bool = False):
        """Take a finished background recalibration (waiting for it with ``wait``) and submit the
        next one; returns the new Recalibration or None."""
        f = self._future
        if f is None or (not wait and not f.done()):
            return None
        self._future = None
        recal, advice = f.result()
        self._done(recal, advice)
        self._maybe_submit()
        return recal

    def _done(self, recal, advice) -> None:
        self.recal = recal
        self.matched = {k: c for k, c in self.matched.items() if k >= recal.n_frames}
        for rec in self.records[recal.n_frames:]:
            c = self._match(rec)
            if c is not None:
                self.matched[rec.index] = c
        self.advice = advice
        entry = {"frames_received": self.received, "frames_kept": len(self.records), "frames_calibrated": recal.n_frames,
                 "frames_used": len(recal.inliers), "confident": recal.confident, "provisional": recal.provisional,
                 "error": recal.error, "cpu_s": recal.cpu_s, "wall_s": recal.wall_s,
                 "advice": None if self.advice is None else self.advice.to_dict()}
        stated = recal.stated()
        entry["stated"] = stated
        entry["matrix"] = None if recal.calibration is None else np.asarray(recal.calibration.matrix).tolist()
        self.history.append(entry)
        if self.stop_rule_met() and self.stop_key is None:
            self.stop_key = "stop_rule"
            self.stop_reason = (f"the calibration is confident and its least determined direction "
                                f"({stated['worst_mm']:.2f} mm) is within the target {self.target_mm:g} mm")

    def stop_rule_met(self) -> bool:
        """The last recalibration is confident and its stated worst direction is within the target."""
        r = self.recal
        st = r.stated() if r is not None else None
        return bool(r is not None and r.confident and st is not None and st["worst_mm"] is not None
                    and st["worst_mm"] <= self.target_mm)

    def explained(self) -> dict[int, int]:
        """``{kept index: candidate}`` of the frames the current estimate explains."""
        if self.recal is None:
            return {}
        out = {k: c for k, c in self.recal.inliers.items() if k < self.recal.n_frames}
        out.update(self.matched)
        return dict(sorted(out.items()))

    @property
    def done(self) -> bool:
        return self.stop_reason is not None

    # ------------------------------------------------------------------ end
    def finish(self, wait: bool = True):
        """The final calibration of every kept frame (the library's result, exactly what the
        offline calibration of the saved recording computes), or a Recalibration with ``error``.
        ``wait=False`` (after Ctrl-C): the background recalibration in flight is abandoned (it may
        have been interrupted while its worker started) and the final one runs here."""
        from planecal.live.recalibrate import Recalibration

        if self._future is not None and wait:
            try:
                self.poll(wait=True)
            except Exception as exc:  # a broken worker: the final calibration runs here anyway
                log.warning("the last background recalibration failed: %s", exc)
                self._future = None
        self._future = None
        self.close()
        n = len(self.records)
        if n < self.mode.min_frames:
            return Recalibration(n, error=f"only {n} frames with a line candidate were kept; at least "
                                          f"{self.mode.min_frames} are needed to calibrate")
        if self.recal is not None and self.recal.n_frames == n and not self._rebuild:
            return self.recal
        self._done(*_recalibrate_and_advise(*self._job()))
        return self.recal

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None

    def summary(self) -> dict:
        """JSON-ready: counts, drop reasons, per-frame latency, the recalibrations."""
        stat = (lambda a: {"median_s": float(np.median(a)), "p95_s": float(np.percentile(a, 95)),
                           "max_s": float(np.max(a)), "frames": len(a)} if len(a) else None)
        return {"frames_received": self.received, "frames_kept": len(self.records), "frames_dropped": self.n_dropped,
                "dropped_by_reason": dict(self.dropped_by_reason),
                "dropped": [[int(i), str(w)] for i, w in self.dropped],
                "dropped_listed": f"the last {len(self.dropped)} of {self.n_dropped}",
                "per_frame_wall": stat(np.asarray(self.frame_wall_s, float)),
                "per_frame_cpu": stat(np.asarray(self.frame_cpu_s, float)),
                "latency_receive_to_status": stat(np.asarray(self.latency_s, float)),
                "recalibrations": self.history, "session_stop": self.stop_reason, "target_mm": self.target_mm,
                "max_kept": self.max_kept}


def _reason_key(why: str) -> str:
    """A drop reason without its numbers (the key it is counted under)."""
    return why.split(" (")[0].split(":")[0]
