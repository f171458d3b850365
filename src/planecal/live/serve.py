"""``planecal serve RECORDING --port P [--speed X]``: replay a recording as an OpenIGTLink server.

Streams the way PlusServer does: per tracked frame an IMAGE (device name ``Image``) and a
TRANSFORM (``ProbeToReference``, or as named) with the frame's time stamp, the transform's
status in PLUS's version-2 metadata (``TransformStatus``: ``OK``, or ``INVALID`` for a pose the
recording marks invalid), at the recorded rate times ``speed`` (``0``: as fast as the client
reads). The recording is a PLUS sequence file (``.mha``, ``.igs.mha``, ``.nrrd``), or a dataset
folder: its first calibration sequence, from its PLUS file or its frames' poses (tracker mode) or
the camera-tracked poses (camera mode, tracked first); frames without time stamps are sent at
``rate_hz``. One client is served, from the first frame to the last; then the end of the replay
is announced (a STRING message, device :data:`planecal.live.igtl.END_DEVICE`, text
``END_OF_REPLAY <n> frames``: PlusServer announces nothing) and the connection is closed.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planecal.errors import DatasetError
from planecal.live.igtl import END_PREFIX, image_message, send_message, string_message, transform_message

log = logging.getLogger(__name__)

__all__ = ["Replay", "load_replay", "Server", "serve_in_thread"]

PLUS_SUFFIXES = (".mha", ".mhd", ".nrrd", ".nhdr")


@dataclass(frozen=True, eq=False)
class Replay:
    """What is streamed: ``images`` (F, h, w) uint8, ``poses`` (F, 4, 4), ``valid`` (F,) bool,
    ``timestamps`` (F,) s, and the image spacing (mm/px) put in the IMAGE messages."""

    images: np.ndarray
    poses: np.ndarray
    valid: np.ndarray
    timestamps: np.ndarray
    spacing: tuple = (1.0, 1.0)
    source: str = ""

    @property
    def n_frames(self) -> int:
        return int(len(self.images))


def _timestamps(ts, n: int, rate_hz: float) -> np.ndarray:
    ts = np.asarray(ts, float) if ts is not None else np.full(n, np.nan)
    if not np.all(np.isfinite(ts)) or np.any(np.diff(ts) < 0):
        ts = np.arange(n) / float(rate_hz)
    if ts.size and ts[0] < 0:  # OpenIGTLink time stamps are unsigned seconds
        ts = ts - ts[0]
    return ts


def load_replay(path, transform: str | None = None, *, rate_hz: float = 10.0) -> Replay:
    """The frames of a PLUS sequence file or a dataset folder, ready to stream.

    Raises
    ------
    DatasetError
        If the file or folder cannot be read, has no images, or has no such transform.
    """
    p = Path(path)
    if not p.exists():
        raise DatasetError(f"{p}: no such file or folder")
    if p.is_file() and p.suffix.lower() in PLUS_SUFFIXES:
        from planecal.io.plus import read_sequence
        from planecal.io.plus_transforms import DEFAULT_TRANSFORM, resolve_transform

        seq = read_sequence(p)
        if seq.images.size == 0:
            raise DatasetError(f"{p}: the file has no images (a tracker-only buffer?): nothing to stream")
        poses, valid, _, _ = resolve_transform(seq, transform or DEFAULT_TRANSFORM)
        valid = np.asarray(valid, bool) & np.asarray(seq.image_valid, bool)
        return Replay(seq.images, np.asarray(poses, float), valid, _timestamps(seq.timestamps, seq.n_frames, rate_hz),
                      source=str(p))
    if p.is_dir():
        return _dataset_replay(p, rate_hz)
    raise DatasetError(f"{p}: not a PLUS sequence file (.mha, .igs.mha, .nrrd) nor a dataset folder")


def _dataset_replay(root: Path, rate_hz: float) -> Replay:
    from planecal.dataset import load
    from planecal.dataset.frames import ultrasound_frames
    from planecal.tracking import track_dataset

    ds = load(root)
    name = next(iter(ds.sequences))
    seq = ds.sequences[name]
    if seq.plus is not None and seq.plus.tracker is None and seq.plus.tracker_lag_s is None and seq.plus.frames == "all":
        return load_replay(seq.plus.file, seq.plus.transform, rate_hz=rate_hz)
    track = track_dataset(ds).sequences[name]
    poses = {int(f.id): np.asarray(f.camera_from_marker, float) for f in track.frames}
    images, P, ok = [], [], []
    for fid, img in ultrasound_frames(ds, name):
        images.append(img)
        P.append(poses.get(int(fid), np.full((4, 4), np.nan)))
        ok.append(int(fid) in poses)
    if not images:
        raise DatasetError(f"{ds.file}: sequence {name} has no frames to stream")
    sp = tuple(float(x) for x in ds.ultrasound.nominal_spacing_mm)
    return Replay(np.stack(images), np.stack(P), np.asarray(ok, bool), _timestamps(None, len(images), rate_hz), sp,
                  f"{ds.file} ({name})")


class Server:
    """Serve a :class:`Replay` to one OpenIGTLink client (see the module docstring).

    Parameters
    ----------
    replay : Replay
    host : str
        Default ``127.0.0.1`` (this machine only).
    port : int
        0 chooses a free one (:attr:`port` tells which).
    speed : float
        Recorded rate times this; 0 sends as fast as the client reads.
    image_name, transform_name : str
    frames : sequence of int, optional
        The order (and subset) of the recording's frames to stream, default all in order; the
        time stamps are then re-laid at the recording's median interval, so that they increase.
    """

    def __init__(self, replay: Replay, *, host: str = "127.0.0.1", port: int = 18944, speed: float = 1.0,
                 image_name: str = "Image", transform_name: str = "ProbeToReference", frames=None):
        self.replay = replay
        self.speed = float(speed)
        self.image_name, self.transform_name = image_name, transform_name
        self.order = np.arange(replay.n_frames) if frames is None else np.asarray(frames, int)
        self.listener = socket.create_server((host, int(port)))
        self.host, self.port = self.listener.getsockname()[:2]
        self.sent = 0
        self.announced = False
        self._stop = threading.Event()

    def times(self) -> np.ndarray:
        ts = self.replay.timestamps
        if np.array_equal(self.order, np.arange(self.replay.n_frames)):
            return ts[self.order]
        step = float(np.median(np.diff(ts))) if len(ts) > 1 else 0.1
        return ts[0] + step * np.arange(len(self.order))

    def serve(self, accept_timeout_s: float | None = None) -> int:
        """Wait for a client, stream to it, close. Returns the number of frames sent."""
        self.listener.settimeout(accept_timeout_s)
        try:
            conn, addr = self.listener.accept()
        except TimeoutError:
            raise DatasetError(f"serve: no client connected to {self.host}:{self.port} within "
                               f"{accept_timeout_s:g} s") from None
        finally:
            self.listener.close()
        log.info("client %s:%d connected", *addr[:2])
        with conn:
            return self._stream(conn)

    def _stream(self, conn) -> int:
        r = self.replay
        ts = self.times()
        t0, w0 = ts[0] if len(ts) else 0.0, time.perf_counter()
        try:
            for k, i in enumerate(self.order):
                if self._stop.is_set():
                    break
                if self.speed > 0:
                    wait = w0 + (ts[k] - t0) / self.speed - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)
                send_message(conn, image_message(r.images[i], ts[k], self.image_name, r.spacing))
                send_message(conn, transform_message(r.poses[i], ts[k], self.transform_name,
                                                     "OK" if r.valid[i] else "INVALID"))
                self.sent += 1
            if not self._stop.is_set():
                send_message(conn, string_message(f"{END_PREFIX} {self.sent} frames",
                                                  timestamp=float(ts[-1]) if len(ts) else 0.0))
                self.announced = True
        except (BrokenPipeError, ConnectionResetError) as exc:
            log.warning("the client closed the connection after %d frames (%s)", self.sent, exc)
        return self.sent

    def stop(self) -> None:
        self._stop.set()


def serve_in_thread(server: Server, accept_timeout_s: float = 30.0) -> threading.Thread:
    """Run :meth:`Server.serve` in a daemon thread (tests, demos); returns the thread."""
    t = threading.Thread(target=server.serve, kwargs={"accept_timeout_s": accept_timeout_s}, daemon=True,
                         name="planecal-serve")
    t.start()
    return t
