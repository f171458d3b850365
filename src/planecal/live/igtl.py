"""OpenIGTLink over TCP: messages packed and parsed by ``pyigtl``, read and written here.

``pyigtl`` (by PLUS's authors) packs and unpacks the messages (IMAGE, TRANSFORM, their header
and time stamp, the version-2 metadata PlusServer sends a transform's ``TransformStatus`` in);
its socket client is not used, for three reasons measured on pyigtl 0.3.4 (docs/live.md):
it keeps only the newest message per device name (a tracker streaming faster than the video
loses the samples that the time-stamp pairing interpolates between), it does not notice that the
server closed the connection (its receive loop returns on an empty read and tries again,
forever), and its server installs process-wide SIGINT/SIGTERM handlers (and fails outside the
main thread). Here a receiver thread reads every message in order into a queue, checks each
body's CRC-64, and reports a connection the server closed, a connection lost in the middle of a message,
and malformed messages, each with what was being read.
"""

from __future__ import annotations

import queue
import socket
import struct
import threading
import time

import numpy as np

from planecal.errors import PlanecalError

__all__ = ["StreamError", "MalformedMessage", "read_message", "send_message", "IgtlReceiver", "image_message",
           "transform_message", "string_message", "image_array", "image_spacing", "HEADER_SIZE", "END_DEVICE",
           "END_PREFIX", "RECEIVE_QUEUE"]

HEADER_SIZE = 58
_HEADER = struct.Struct("> H 12s 20s II Q Q")
#: A body larger than this (bytes) is taken as a corrupt header (a 4K RGB frame is 25 MB).
MAX_BODY_BYTES = 1 << 30
#: ``planecal serve`` announces the end of its replay with a STRING message of this device name
#: whose text starts with :data:`END_PREFIX` (PlusServer announces nothing: it just closes).
END_DEVICE = "planecal"
END_PREFIX = "END_OF_REPLAY"
#: Messages the receiver thread holds before it stops reading (TCP then holds the server back):
#: at 640 x 480 about 80 MB, the bound on what waits to be taken.
RECEIVE_QUEUE = 256
_IMAGE_HEAD = struct.Struct("> H B B B B H H H 12f H H H H H H")


class StreamError(PlanecalError):
    """The stream cannot go on: no connection, the connection was lost, or it lost its framing."""


class MalformedMessage(PlanecalError):
    """One message could not be read (its body does not match its CRC or its type's layout);
    the stream goes on with the next one."""


def _recv_exact(sock, n: int, what: str, *, allow_eof: bool = False) -> bytes | None:
    buf = bytearray()
    while len(buf) < n:
        try:
            chunk = sock.recv(min(n - len(buf), 1 << 20))
        except TimeoutError:
            continue
        except OSError as exc:
            raise StreamError(f"connection lost while reading {what} ({len(buf)} of {n} bytes): {exc}") from None
        if not chunk:
            if allow_eof and not buf:
                return None
            raise StreamError(f"connection lost in the middle of {what} ({len(buf)} of {n} bytes received)")
        buf += chunk
    return bytes(buf)


def read_message(sock):
    """Read one OpenIGTLink message from ``sock``.

    Returns
    -------
    pyigtl.MessageBase, or the tuple ``(type, device name)`` for a message type pyigtl does not
    parse (STATUS, TDATA, ...: skipped), or None at the end of the stream (the server closed the
    connection between messages).

    Raises
    ------
    StreamError
        The connection was lost in the middle of a message, or its header is not an OpenIGTLink
        header (the stream cannot be resynchronised).
    MalformedMessage
        The body's CRC-64 does not match, or pyigtl cannot unpack it.
    """
    from pyigtl.messages import CRC64, MessageBase

    header = _recv_exact(sock, HEADER_SIZE, "an OpenIGTLink message header", allow_eof=True)
    if header is None:
        return None
    version, mtype, dname, _, _, size, crc = _HEADER.unpack(header)
    try:
        mtype_s = mtype.decode("ascii").rstrip(" \t\r\n\0")
        dname_s = dname.decode("utf-8").rstrip(" \t\r\n\0")
    except UnicodeDecodeError:
        raise StreamError(f"malformed OpenIGTLink header (message type {mtype!r} is not ASCII): not an OpenIGTLink "
                          "stream, or it lost its framing; stopping") from None
    if not mtype_s or not mtype_s.isprintable() or version not in (1, 2, 3) or size > MAX_BODY_BYTES:
        raise StreamError(f"malformed OpenIGTLink header (version {version}, type {mtype_s!r}, body {size} bytes): "
                          "not an OpenIGTLink stream, or it lost its framing; stopping")
    what = f"{mtype_s} message {dname_s!r}"
    body = _recv_exact(sock, size, what)
    if CRC64(body) != crc:
        raise MalformedMessage(f"{what}: CRC-64 of the body does not match its header (corrupted)")
    if mtype_s == "IMAGE":
        _check_image_body(body, version, what)
    msg = MessageBase.create_message(mtype_s)
    if msg is None:
        return (mtype_s, dname_s)
    try:
        msg.unpack(MessageBase.parse_header(header), body)
    except Exception as exc:  # pyigtl raises struct.error, ValueError, NotImplementedError, ...
        raise MalformedMessage(f"{what}: cannot unpack its {size}-byte body ({type(exc).__name__}: {exc})") from None
    return msg


def _check_image_body(body: bytes, version: int, what: str) -> None:
    """Refuse, in words, the IMAGE bodies pyigtl would fail on with a misleading message (an empty
    image is reported by it as "Subvolume receving is not implemented")."""
    off = 0
    if version >= 2 and len(body) >= 12:  # version 2/3: extended header, content, metadata
        ext = struct.unpack("> H", body[:2])[0]
        off = ext if 12 <= ext <= len(body) else 0
    if len(body) - off < _IMAGE_HEAD.size:
        raise MalformedMessage(f"{what}: a {len(body)}-byte body is shorter than an IMAGE header ({_IMAGE_HEAD.size} bytes)")
    v = _IMAGE_HEAD.unpack_from(body, off)
    size, sub0, sub = v[5:8], v[20:23], v[23:26]
    if 0 in size:
        raise MalformedMessage(f"{what}: an empty image ({size[0]} x {size[1]} x {size[2]} pixels)")
    if tuple(sub0) != (0, 0, 0) or tuple(sub) != tuple(size):
        raise MalformedMessage(f"{what}: a part ({sub[0]} x {sub[1]} x {sub[2]} pixels from {tuple(sub0)}) of a "
                               f"{size[0]} x {size[1]} x {size[2]} image; only whole images are taken")


def send_message(sock, message) -> None:
    """Pack a pyigtl message and send it whole."""
    sock.sendall(message.pack())


def image_message(image, timestamp: float, name: str = "Image", spacing=(1.0, 1.0)):
    """An IMAGE message of a (h, w) uint8 frame as PlusServer sends it: i along the columns, j
    along the rows, one slice (``ijk_to_world`` holds the pixel spacing)."""
    import pyigtl

    M = np.diag([float(spacing[0]), float(spacing[1]), 1.0, 1.0])
    return pyigtl.ImageMessage(np.ascontiguousarray(np.asarray(image, np.uint8)[None]), ijk_to_world_matrix=M,
                               timestamp=float(timestamp), device_name=name)


def transform_message(matrix, timestamp: float, name: str = "ProbeToReference", status: str = "OK"):
    """A TRANSFORM message with PLUS's version-2 metadata ``TransformStatus`` (``OK``, ``INVALID``, ...)."""
    import pyigtl

    M = np.asarray(matrix, float)
    msg = pyigtl.TransformMessage(np.where(np.isfinite(M), M, 0.0), timestamp=float(timestamp), device_name=name)
    msg.header_version = 2
    msg.metadata = {"TransformStatus": status, "TransformValid": "true" if status == "OK" else "false"}
    return msg


def string_message(text: str, name: str = END_DEVICE, timestamp: float | None = None):
    """A STRING message (``planecal serve`` announces the end of its replay with one)."""
    import pyigtl

    return pyigtl.StringMessage(str(text), timestamp=timestamp, device_name=name)


def image_spacing(msg) -> tuple[float, float]:
    """The pixel spacing (i, j) an IMAGE message states (the norms of its matrix's first two
    columns; PlusServer sends 1, 1 unless its video device states one)."""
    M = np.asarray(msg.ijk_to_world_matrix, float)
    return float(np.linalg.norm(M[:3, 0])), float(np.linalg.norm(M[:3, 1]))


def image_array(msg) -> np.ndarray:
    """The (h, w) uint8 frame of an IMAGE message (one slice; colour to grey by ITU-R BT.601 luma,
    16-bit to its high byte, as :func:`planecal.io.plus.read_sequence` reads a recording)."""
    a = np.asarray(msg.image)
    if a.size == 0:
        raise MalformedMessage(f"IMAGE message {msg.device_name!r}: an empty image ({a.shape})")
    if a.ndim == 4:
        if a.shape[3] not in (3, 4):
            raise MalformedMessage(f"IMAGE message {msg.device_name!r}: {a.shape[3]} components per pixel; expected 1, 3 or 4")
        a = np.rint(a[..., 0] * 0.299 + a[..., 1] * 0.587 + a[..., 2] * 0.114).astype(a.dtype)
    if a.ndim != 3 or a.shape[0] != 1:
        raise MalformedMessage(f"IMAGE message {msg.device_name!r}: a volume of {a.shape[0]} slices, expected one frame")
    a = a[0]
    if a.dtype == np.uint8:
        return np.ascontiguousarray(a)
    if a.dtype.newbyteorder("=") == np.uint16:
        return np.ascontiguousarray((a.astype(np.uint16) >> 8).astype(np.uint8))
    raise MalformedMessage(f"IMAGE message {msg.device_name!r}: pixel type {a.dtype}; expected unsigned 8 or 16 bit")


class IgtlReceiver:
    """A connection to an OpenIGTLink server whose messages a thread reads into :attr:`queue`.

    Items are ``(kind, item, t)`` with ``t`` the local ``time.monotonic()`` when the message was
    read: ``("message", msg)``, ``("other", (type, name))`` (a type pyigtl does not parse),
    ``("malformed", text)``, and last ``("end", None)`` (the server closed the connection between
    messages) or ``("error", StreamError)`` (lost in the middle of a message, or the framing). The
    queue holds at most ``max_queued`` items; when it is full the thread waits (TCP then holds
    the server back), so the memory is bounded whatever the stream's rate.

    With ``start=False`` the connection is made but nothing is read until :meth:`start` (TCP
    holds the server back meanwhile): a caller can check that the server is there before it
    spends time getting ready, and not come back to a backlog.

    Raises
    ------
    StreamError
        If the connection cannot be made.
    """

    def __init__(self, host: str, port: int, *, connect_timeout_s: float = 5.0, max_queued: int = RECEIVE_QUEUE,
                 start: bool = True):
        self.where = f"{host}:{port}"
        try:
            self.sock = socket.create_connection((host, int(port)), timeout=connect_timeout_s)
        except (OSError, ValueError) as exc:
            raise StreamError(f"cannot connect to an OpenIGTLink server at {self.where}: {exc} (is PlusServer, "
                              "3D Slicer's OpenIGTLinkIF server or 'planecal serve' running there?)") from None
        self.sock.settimeout(0.5)
        self.queue: queue.Queue = queue.Queue(maxsize=max(1, int(max_queued)))
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="igtl-receiver", daemon=True)
        if start:
            self.thread.start()

    def start(self) -> None:
        """Start reading (once; a no-op when reading already)."""
        if self.thread.ident is None:
            self.thread.start()

    def _put(self, kind, item) -> None:
        entry = (kind, item, time.monotonic())
        while not self._stop.is_set():
            try:
                self.queue.put(entry, timeout=0.2)
                return
            except queue.Full:
                continue

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = read_message(self.sock)
            except MalformedMessage as exc:
                self._put("malformed", str(exc))
                continue
            except StreamError as exc:
                self._put("error", exc if not self._stop.is_set() else None)
                return
            if msg is None:
                self._put("end", None)
                return
            self._put("other", msg) if isinstance(msg, tuple) else self._put("message", msg)

    def close(self) -> None:
        self._stop.set()
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()
        if self.thread.ident is not None:
            self.thread.join(timeout=2.0)
