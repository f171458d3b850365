"""``planecal live``: calibrate while the user scans, from an OpenIGTLink stream.

Connects to an OpenIGTLink server (PlusServer, 3D Slicer's OpenIGTLinkIF, ``planecal serve``),
pairs each IMAGE with the probe's TRANSFORM (:mod:`planecal.live.pairing`), feeds the frames to a
:class:`planecal.live.session.LiveSession` and shows its state (:mod:`planecal.live.display`),
until the calibration is confident and determined to the target, the stream ends, no message
arrives for ``timeout_s``, or the user presses Ctrl-C. Then it writes the outputs
(:mod:`planecal.live.outputs`), also after an error (a lost connection, a malformed stream, a
stream without the named transform): what was collected is kept.
"""

from __future__ import annotations

import logging
import queue
import time
from dataclasses import dataclass, field
from pathlib import Path

from planecal.live.igtl import IgtlReceiver, image_array
from planecal.live.pairing import PosePairer

log = logging.getLogger(__name__)

__all__ = ["LiveResult", "run_live", "MISSING_TRANSFORM_IMAGES"]

#: Images received without any TRANSFORM of the named transform before the stream is refused.
MISSING_TRANSFORM_IMAGES = 10


@dataclass
class LiveResult:
    """What a live session ended with: ``final`` (Recalibration or None), ``stop_reason``,
    ``error`` (a StreamError's text, or None), the files written, and the session."""

    final: object
    stop_reason: str
    error: str | None
    files: dict = field(default_factory=dict)
    session: object = None
    malformed: list = field(default_factory=list)


def run_live(session, *, host: str = "127.0.0.1", port: int = 18944, image_name: str = "Image",
             transform_name: str = "ProbeToReference", tracker_lag_s: float = 0.0, timeout_s: float = 10.0,
             out_dir=None, displays=(), every_frame: bool = False, max_frames: int | None = None,
             source: str | None = None) -> LiveResult:
    """Run a live session on a stream (see the module docstring).

    Parameters
    ----------
    session : LiveSession
    every_frame : bool
        Process every image even when the foreground falls behind the stream (replays); by
        default, when several images are ready at once only the newest is processed and the
        others are dropped as skipped.
    max_frames : int, optional
        Stop after this many images received.

    Raises
    ------
    StreamError
        Only when the connection cannot be made (nothing was collected); every later error ends
        the session with the outputs written and :attr:`LiveResult.error` set.
    """
    receiver = IgtlReceiver(host, port)
    pairer = PosePairer(tracker_lag_s)
    stop, error, malformed = None, None, []
    images_seen, named_poses, other_names = 0, 0, set()
    last_msg = time.monotonic()
    try:
        while stop is None:
            try:
                kind, item = receiver.queue.get(timeout=0.05)
            except queue.Empty:
                kind, item = None, None
            if kind is None:
                if time.monotonic() - last_msg > timeout_s:
                    stop = f"no message for {timeout_s:g} s"
            else:
                last_msg = time.monotonic()
            if kind == "end":
                stop = "the server closed the connection (end of the stream)"
            elif kind == "error":
                stop, error = "stream error", str(item) if item is not None else "connection closed"
            elif kind == "malformed":
                malformed.append(item)
                log.warning("dropped a malformed message: %s", item)
            elif kind == "other":
                other_names.add(f"{item[0]} {item[1]!r}")
            elif kind == "message":
                msg = item
                if msg.message_type == "TRANSFORM" and msg.device_name == transform_name:
                    named_poses += 1
                    pairer.add_pose(msg.timestamp, msg.matrix, str((msg.metadata or {}).get("TransformStatus", "OK")))
                elif msg.message_type == "IMAGE" and msg.device_name == image_name:
                    try:
                        pairer.add_image(msg.timestamp, image_array(msg))
                        images_seen += 1
                    except Exception as exc:  # MalformedMessage from the pixel layout
                        malformed.append(str(exc))
                else:
                    other_names.add(f"{msg.message_type} {msg.device_name!r}")
            if images_seen >= MISSING_TRANSFORM_IMAGES and named_poses == 0:
                error = (f"the stream has sent {images_seen} IMAGE {image_name!r} messages but no TRANSFORM "
                         f"{transform_name!r} (also seen: {', '.join(sorted(other_names)) or 'nothing else'}); name "
                         "the probe's transform with --transform")
                stop = "stream error"
            if not session.done:
                _process(session, pairer.ready(final=stop is not None), every_frame, displays)
            recal = session.poll()
            if recal is not None:
                for d in displays:
                    d.state(session)
            if session.done:
                stop = session.stop_reason
            if max_frames is not None and session.received >= max_frames:
                stop = stop or f"{max_frames} frames received"
    except KeyboardInterrupt:
        stop = "interrupted (Ctrl-C)"
    finally:
        receiver.close()
    if images_seen == 0 and error is None:
        error = (f"no IMAGE {image_name!r} message arrived (seen: {', '.join(sorted(other_names)) or 'nothing'}); "
                 "name the image stream with --image")
    final = session.finish()
    for d in displays:
        d.state(session)
    res = LiveResult(final, stop, error, session=session, malformed=malformed)
    if out_dir is not None:
        res.files = write_all(out_dir, session, final, transform_name=transform_name,
                              source=source or f"OpenIGTLink {host}:{port}", stop_reason=stop, error=error,
                              malformed=malformed)
    return res


def _process(session, ready, every_frame: bool, displays) -> None:
    if not every_frame and len(ready) > 1:
        for p in ready[:-1]:
            session.received += 1
            session.dropped.append((session.received - 1, "skipped: processing fell behind the stream"))
        ready = ready[-1:]
    for p in ready:
        ev = session.add_image(p.image, p.pose, p.timestamp, p.reason)
        for d in displays:
            d.frame(session, ev, p.image)


def write_all(out_dir, session, final, *, transform_name: str, source: str, stop_reason, error, malformed) -> dict:
    """Every output of a live session (see :mod:`planecal.live.outputs`); returns the paths written."""
    from planecal.live.outputs import (
        RECORDING,
        write_dataset,
        write_live_calibration,
        write_recording,
        write_session_log,
    )

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    if session.records and session.records[0].image is not None:
        files["recording"] = write_recording(out / RECORDING, session.records, transform_name)
        files["dataset"] = write_dataset(out, session.mode, transform=transform_name, final=final,
                                         description=f"Recorded live by planecal from {source}: the frames kept")
    cal = write_live_calibration(out, final, session.mode, transform=transform_name, source=source)
    if cal is not None:
        files["calibration"] = cal
    summary = session.summary()
    summary.update(source=source, stop=stop_reason, error=error, malformed_messages=malformed,
                   final={"frames": final.n_frames, "confident": final.confident, "error": final.error,
                          "written": cal is not None})
    files["log"] = write_session_log(out, summary)
    return files
