"""``planecal live``: calibrate while the user scans, from an OpenIGTLink stream.

Connects to an OpenIGTLink server (PlusServer, 3D Slicer's OpenIGTLinkIF, ``planecal serve``),
pairs each IMAGE with the probe's TRANSFORM (:mod:`planecal.live.pairing`), hands the paired
images to the foreground as :mod:`planecal.live.schedule` decides (the newest when it falls
behind), feeds them to a :class:`planecal.live.session.LiveSession` and shows its state
(:mod:`planecal.live.display`), until one of the endings of :mod:`planecal.live.endings`. Then it
writes the outputs (:mod:`planecal.live.outputs`): after every ending but a failed connection,
what was collected is kept.

A change of the images' geometry mid-stream (their size, the spacing the IMAGE message states,
or the image device's name: a new name whose images arrive while the old name's stop) starts a
new *segment*: a new session, calibrated on its own, told to the user, saved in its own folder.
"""

from __future__ import annotations

import logging
import os
import queue
import signal
import sys
import threading
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field

from planecal.errors import PlanecalError
from planecal.live.endings import Ending, ending
from planecal.live.igtl import END_DEVICE, END_PREFIX, IgtlReceiver, MalformedMessage, image_array, image_spacing
from planecal.live.pairing import PosePairer
from planecal.live.schedule import FrameScheduler

log = logging.getLogger(__name__)

__all__ = ["LiveResult", "Segment", "run_live", "MISSING_TRANSFORM_IMAGES", "NAME_SWITCH_IMAGES"]

#: Images received without any TRANSFORM of the named transform before the stream is refused.
MISSING_TRANSFORM_IMAGES = 10
#: Consecutive images of another device name (none of the current one among them) that make the
#: stream's image device that name (a new segment).
NAME_SWITCH_IMAGES = 3


@dataclass
class Segment:
    """A part of the stream with one image geometry: ``index`` (1, 2, ...), ``key`` (device
    name, width, height, spacing), its session, why it began, and its first image's index."""

    index: int
    key: tuple
    session: object
    why: str
    first_image: int
    final: object = None


@dataclass
class LiveResult:
    """What a live session ended with: the :class:`~planecal.live.endings.Ending`, the segments
    (each with its final Recalibration), the files written, malformed and ignored messages."""

    ending: Ending
    segments: list
    files: dict = field(default_factory=dict)
    malformed: list = field(default_factory=list)
    ignored: dict = field(default_factory=dict)
    frames: int = 0

    @property
    def session(self):  # the last segment's (the only one, usually)
        return self.segments[-1].session

    @property
    def final(self):
        return self.segments[-1].final

    @property
    def stop_reason(self) -> str:
        return self.ending.text

    @property
    def error(self) -> str | None:
        return self.ending.error


def _geometry_key(name, image, spacing) -> tuple:
    return (name, int(image.shape[1]), int(image.shape[0]), round(spacing[0], 6), round(spacing[1], 6))


def _describe_change(old: tuple, new: tuple) -> str:
    parts = []
    if old[0] != new[0]:
        parts.append(f"the images now come as {new[0]!r} (were {old[0]!r})")
    if old[1:3] != new[1:3]:
        parts.append(f"images now {new[1]}x{new[2]} px (were {old[1]}x{old[2]})")
    if old[3:] != new[3:]:
        parts.append(f"spacing now {new[3]:g} x {new[4]:g} (was {old[3]:g} x {old[4]:g})")
    return "; ".join(parts)


class _Run:
    """The state of one ``run_live`` (see the module docstring)."""

    def __init__(self, session, receiver, *, image_name, transform_name, tracker_lag_s, timeout_s, every_frame,
                 max_frames, displays, where):
        self.receiver, self.displays, self.where = receiver, list(displays), where
        self.image_name, self.pinned = image_name, image_name is not None
        self.transform_name = transform_name
        self.timeout_s, self.max_frames = float(timeout_s), max_frames
        self.pairer = PosePairer(tracker_lag_s)
        self.scheduler = FrameScheduler(every_frame)
        self.segments = [Segment(1, None, session, "the first image", 0)]
        self.malformed: list = []
        self.ignored: Counter = Counter()
        self.images_seen = 0
        self.named_poses = 0
        self.announced = None
        self.other_run: dict = {}  # device name -> buffered images since the last one of the current name
        self.last_msg = time.monotonic()

    @property
    def session(self):
        return self.segments[-1].session

    def received(self) -> int:
        return sum(s.session.received for s in self.segments)

    # ------------------------------------------------------------------ messages
    def drain(self, block_s: float):
        """Take every queued message (waiting up to ``block_s`` for the first); returns an
        Ending when the stream ended, else None."""
        q = self.receiver.queue
        try:
            items = [q.get(timeout=block_s) if block_s > 0 else q.get_nowait()]
        except queue.Empty:
            items = []
        while len(items) < 4 * q.maxsize:
            try:
                items.append(q.get_nowait())
            except queue.Empty:
                break
        for kind, item, t in items:
            self.last_msg = time.monotonic()
            if kind == "end":  # a stream that ended without the named transform is refused as one that goes on
                return self._missing_transform(1) or self._closed()
            if kind == "error":
                text = str(item) if item is not None else "the connection was closed"
                return ending("connection_lost", f"{text} (after {self.images_seen} images)", text)
            if kind == "malformed":
                self.malformed.append(item)
                log.warning("dropped a malformed message: %s", item)
            elif kind == "other":
                self.ignored[f"{item[0]} {item[1]!r}"] += 1
            else:
                self._message(item, t)
                if self.max_frames is not None and self.images_seen >= self.max_frames:
                    # the rest of this read is left unread: what came after the Nth image, the end too
                    return ending("max_frames", f"{self.max_frames} images received (--max-frames)")
        if not items and time.monotonic() - self.last_msg > self.timeout_s:
            if self.images_seen == 0:
                return ending("no_frames", f"no IMAGE message in {self.timeout_s:g} s ({self._seen()})",
                              self._no_image_text(f"in {self.timeout_s:g} s"))
            return ending("timeout", f"no message for {self.timeout_s:g} s (after {self.images_seen} images)")
        return self._missing_transform(MISSING_TRANSFORM_IMAGES)

    def _missing_transform(self, images: int) -> Ending | None:
        """The refusal of a stream that has sent ``images`` or more images and no named transform."""
        if self.images_seen < images or self.named_poses:
            return None
        text = (f"the stream has sent {self.images_seen} IMAGE {self.image_name!r} messages but no TRANSFORM "
                f"{self.transform_name!r} ({self._seen()}); name the probe's transform with --transform")
        return ending("refused", "the stream lacks the named transform", text)

    def _seen(self) -> str:
        if not self.ignored:
            return "no other message either"
        return "seen: " + ", ".join(f"{k} ({n})" for k, n in self.ignored.most_common(6))

    def _no_image_text(self, when: str) -> str:
        images = [k for k in self.ignored if k.startswith("IMAGE ")]
        if images:
            return (f"no IMAGE {self.image_name!r} message arrived {when}; the stream sends "
                    f"{', '.join(images)}: name the image stream with --image")
        if not self.ignored:
            return (f"the server at {self.where} sent nothing {when} (the connection was accepted): is its "
                    "OpenIGTLink output started (PlusServer's <PlusOpenIGTLinkServer>, Slicer's connector active)?")
        return f"no IMAGE message arrived {when} ({self._seen()})"

    def _closed(self) -> Ending:
        if self.announced is not None:
            return ending("end_of_replay", f"the server announced the end of its stream ({self.announced}) after "
                                           f"{self.images_seen} images")
        if self.images_seen == 0:
            return ending("no_frames", "the server closed the connection before sending any image",
                          self._no_image_text("before the server closed the connection"))
        return ending("server_closed", f"the server closed the connection after {self.images_seen} images, "
                                       "without announcing an end")

    def _message(self, msg, t: float) -> None:
        mt, dn = msg.message_type, msg.device_name
        if mt == "TRANSFORM" and dn == self.transform_name:
            self.named_poses += 1
            self.pairer.add_pose(msg.timestamp, msg.matrix, str((msg.metadata or {}).get("TransformStatus", "OK")))
        elif mt == "IMAGE":
            self._image(msg, t)
        elif mt == "STRING" and dn == END_DEVICE and str(msg.string).startswith(END_PREFIX):
            self.announced = str(msg.string)
        else:
            self.ignored[f"{mt} {dn!r}"] += 1

    def _image(self, msg, t: float) -> None:
        name = msg.device_name
        if self.image_name is None:
            self.image_name = name
        if name == self.image_name:
            for other, buf in self.other_run.items():
                self.ignored[f"IMAGE {other!r}"] += len(buf)
            self.other_run = {}
            self._accept(msg, t)
            return
        if self.pinned:
            self.ignored[f"IMAGE {name!r}"] += 1
            return
        buf = self.other_run.setdefault(name, [])
        buf.append((msg, t))
        if len(buf) >= NAME_SWITCH_IMAGES:
            log.info("the stream's images now come as %r (were %r)", name, self.image_name)
            self.image_name = name
            for other, b in self.other_run.items():
                if other != name:
                    self.ignored[f"IMAGE {other!r}"] += len(b)
            self.other_run = {}
            for m, tm in buf:
                self._accept(m, tm)

    def _accept(self, msg, t: float) -> None:
        if self.max_frames is not None and self.images_seen >= self.max_frames:
            return  # images buffered before a name switch beyond --max-frames
        try:
            img = image_array(msg)
        except MalformedMessage as exc:
            self.malformed.append(str(exc))
            log.warning("dropped a malformed message: %s", exc)
            return
        self.images_seen += 1
        self.scheduler.received(msg.timestamp)
        self.pairer.add_image(msg.timestamp, img, info=(t, _geometry_key(msg.device_name, img, image_spacing(msg))))

    # ------------------------------------------------------------------ frames
    def step(self, final: bool = False) -> None:
        """Release what the pairing can pair and process the next image (all of them with ``final``)."""
        ready = self.pairer.ready(final=final)
        if final and self.named_poses == 0:
            ready = [p if p.pose is not None else type(p)(p.timestamp, p.image, None,
                                                          f"no TRANSFORM {self.transform_name!r} in the stream",
                                                          info=p.info) for p in ready]
        for p, why in self.scheduler.add(ready):
            self._segment_for(p).session.skip(why)
        while True:
            p, skipped = self.scheduler.take(final=final)
            for s, why in skipped:
                self._segment_for(s).session.skip(why)
            if p is None:
                return
            self._process(p)
            if not final or self.session.done:
                return

    def _segment_for(self, p):
        seg = self.segments[-1]
        key = p.info[1]
        if seg.key is None:
            seg.key = key
        elif key != seg.key:
            mode = seg.session.mode.for_geometry((key[1], key[2]))
            why = _describe_change(seg.key, key)
            seg = Segment(seg.index + 1, key, seg.session.spawn(mode), why, self.received())
            self.segments.append(seg)
            self.note(f"segment {seg.index}: {why}: a new segment, calibrated on its own (the first is kept)")
        return seg

    def _process(self, p) -> None:
        session = self._segment_for(p).session
        w0 = time.perf_counter()
        ev = session.add_image(p.image, p.pose, p.timestamp, p.reason)
        for d in self.displays:
            d.frame(session, ev, p.image)
        self.scheduler.processed(time.perf_counter() - w0)
        session.latency_s.append(time.monotonic() - p.info[0])

    def poll(self) -> None:
        for seg in self.segments:
            if seg.session.poll() is not None and seg is self.segments[-1]:
                for d in self.displays:
                    d.state(seg.session)

    def note(self, text: str) -> None:
        for d in self.displays:
            if hasattr(d, "note"):
                d.note(text)

    def settle(self, end: Ending) -> None:
        """Process (or drop, when interrupted or stopped) what the pairing still holds."""
        if end.key in ("interrupted", "stop_rule", "max_kept", "internal_error"):
            why = {"interrupted": "not processed: interrupted (Ctrl-C)", "internal_error": "not processed: an error"}
            self.drop_pending(why.get(end.key, "not processed: the session had stopped"))
            return
        self.step(final=True)

    def drop_pending(self, why: str) -> None:
        """Skip, with ``why``, every image the pairing and the scheduler still hold."""
        for p in self.pairer.ready(final=True) + [x for x, _ in self.scheduler.ready]:
            self._segment_for(p).session.skip(why)
        self.scheduler.ready.clear()


def run_live(session, *, host: str = "127.0.0.1", port: int = 18944, image_name: str | None = None,
             transform_name: str = "ProbeToReference", tracker_lag_s: float = 0.0, timeout_s: float = 10.0,
             out_dir=None, displays=(), every_frame: bool = False, max_frames: int | None = None,
             source: str | None = None, calibration_speed_m_s: float | None = None,
             receiver: IgtlReceiver | None = None) -> LiveResult:
    """Run a live session on a stream (see the module docstring).

    Parameters
    ----------
    session : LiveSession
        The first segment's (later segments get one like it, :meth:`LiveSession.spawn`).
    receiver : IgtlReceiver, optional
        A connection already made to ``host:port``, reading or not yet (taken over: started once
        the session is prepared, closed when it ends); default: made here.
    image_name : str, optional
        The image device's name; default: the stream's first IMAGE device (and a new name that
        takes over is followed, as a new segment). Given, only that name is taken.
    every_frame : bool
        Process every image however far behind (replays); see :mod:`planecal.live.schedule`.
    max_frames : int, optional
        Stop after this many images received.
    calibration_speed_m_s : float, optional
        The speed of sound in the medium scanned (written into the saved dataset).

    Raises
    ------
    StreamError
        Only when the connection cannot be made (nothing was collected); every later ending
        returns, with the outputs written.
    """
    if receiver is None:
        receiver = IgtlReceiver(host, port)
    run = _Run(session, receiver, image_name=image_name, transform_name=transform_name, tracker_lag_s=tracker_lag_s,
               timeout_s=timeout_s, every_frame=every_frame, max_frames=max_frames, displays=displays,
               where=f"{host}:{port}")
    end, guard, ctrl_c = None, None, _CtrlC()
    try:
        with ctrl_c:
            # the line detection loaded before reading: images that came meanwhile would be a
            # backlog to skip (a Ctrl-C here ends the session as any other)
            session.prepare()
            ctrl_c.check()
            receiver.start()
            run.last_msg = time.monotonic()
            while end is None:
                ctrl_c.check()
                end = run.drain(0.0 if run.scheduler.ready else 0.05)
                run.step()
                run.poll()
                if end is None and run.session.done:
                    end = ending(run.session.stop_key, run.session.stop_reason)
            run.settle(end)
    except PlanecalError as exc:  # the stream refused for what it is (images of another size than the dataset's)
        if ctrl_c.pressed:
            guard, end = _interrupted(run)
        else:
            end = ending("refused", "the stream was refused", str(exc))
            run.drop_pending("not processed: the stream was refused")
    except Exception as exc:
        if ctrl_c.pressed:  # a Ctrl-C that a library turned into another error (numba's compiler does)
            guard, end = _interrupted(run)
        else:  # a bug: keep what was collected, say where
            end = ending("internal_error", f"an error inside planecal: {type(exc).__name__}: {exc}",
                         f"{type(exc).__name__}: {exc}")
            log.error("planecal live: %s", traceback.format_exc())
            run.internal_traceback = traceback.format_exc()
    except KeyboardInterrupt:
        guard, end = _interrupted(run)
    finally:
        receiver.close()
    with second_interrupt_exits():
        res = LiveResult(end, run.segments, malformed=run.malformed, ignored=dict(run.ignored),
                         frames=run.images_seen)
        for seg in run.segments:
            try:
                seg.final = seg.session.finish(wait=end.key != "interrupted")
            except Exception as exc:  # the final recalibration failed: the recording is still written
                from planecal.live.recalibrate import Recalibration

                seg.final = Recalibration(len(seg.session.records), error=f"the final calibration failed: {exc}")
        for d in displays:
            d.state(run.session)
        if out_dir is not None:
            from planecal.live.outputs import write_all

            res.files = write_all(out_dir, res, transform_name=transform_name,
                                  source=source or f"OpenIGTLink {host}:{port}",
                                  calibration_speed_m_s=calibration_speed_m_s,
                                  traceback_text=getattr(run, "internal_traceback", None))
    if guard is not None:
        guard.__exit__(None, None, None)
    return res


def _interrupted(run):
    """End ``run`` as interrupted; returns (the guard that makes a second Ctrl-C exit at once, the ending)."""
    guard = second_interrupt_exits().__enter__()  # from the first Ctrl-C on, a second one exits at once
    end = ending("interrupted", "interrupted (Ctrl-C)" if run.images_seen else
                 "interrupted (Ctrl-C) before any image arrived")
    run.settle(end)
    return guard, end


class _CtrlC:
    """While entered (main thread, Python's own SIGINT handler in place), records that Ctrl-C was
    pressed and raises KeyboardInterrupt as that handler does. Libraries do not always let it
    through: numba's compiler turns it into a RuntimeError, which is then still taken as the
    interruption, and a KeyboardInterrupt raised inside a ctypes callback (llvmlite's, while numba
    loads a cached kernel) is printed and dropped, which :meth:`check` then raises again. (The
    kernel loads have the same guard, ``solvers.batch_kernel._interruptible``; importing that
    module loads the solver's kernel, which this module must not do before the connection.)"""

    pressed = False

    def __enter__(self):
        self.prev = None
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
            self.prev = signal.signal(signal.SIGINT, self._on_sigint)
        return self

    def _on_sigint(self, signum, frame):
        self.pressed = True
        raise KeyboardInterrupt

    def check(self):
        """Raise KeyboardInterrupt if Ctrl-C was pressed (for one a library swallowed)."""
        if self.pressed:
            raise KeyboardInterrupt

    def __exit__(self, *exc):
        if self.prev is not None:
            signal.signal(signal.SIGINT, self.prev)
        return False


class second_interrupt_exits:
    """While the outputs are written, Ctrl-C exits at once (status 130): every file written is
    complete (atomic), the rest is not written. Main thread only (signal handlers live there)."""

    def __enter__(self):
        self.prev = None
        if threading.current_thread() is threading.main_thread():
            self.prev = signal.signal(signal.SIGINT, self._exit)
        return self

    @staticmethod
    def _exit(signum, frame):
        sys.stderr.write("\nplanecal live: Ctrl-C again: exiting at once; the files written so far are complete, "
                         "the others were not written\n")
        sys.stderr.flush()
        import multiprocessing

        for child in multiprocessing.active_children():  # the recalibration worker: it holds our stderr
            child.kill()
        os._exit(130)

    def __exit__(self, *exc):
        if self.prev is not None:
            signal.signal(signal.SIGINT, self.prev)
        return False
