"""An independent OpenIGTLink server for the live tests: pyigtl's own server and messages
(``pyigtl.OpenIGTLinkServer``, ``ImageMessage``, ``TransformMessage``, ``StringMessage``), not
planecal's ``serve`` nor its packing helpers; and, for what pyigtl's server cannot send (half a
message, a server killed mid-stream), a bare socket or a child process running pyigtl.

pyigtl's server installs SIGINT/SIGTERM handlers and must be built in the main thread:
:class:`PyigtlPeer` builds it there and restores the handlers when it stops.
"""

from __future__ import annotations

import signal
import socket
import threading
import time

import numpy as np
import pyigtl


def image_msg(img, t, name="Image", spacing=(1.0, 1.0)):
    """A pyigtl IMAGE of a (h, w) uint8 frame, one slice, as PlusServer sends it."""
    M = np.diag([float(spacing[0]), float(spacing[1]), 1.0, 1.0])
    return pyigtl.ImageMessage(np.asarray(img, np.uint8)[None], ijk_to_world_matrix=M, timestamp=float(t),
                               device_name=name)


def transform_msg(T, t, name="ProbeToReference", status="OK"):
    """A pyigtl TRANSFORM with PLUS's version-2 metadata TransformStatus."""
    m = pyigtl.TransformMessage(np.asarray(T, float), timestamp=float(t), device_name=name)
    m.header_version = 2
    m.metadata = {"TransformStatus": status}
    return m


class PyigtlPeer:
    """``pyigtl.OpenIGTLinkServer`` on a free port of 127.0.0.1 (see the module docstring)."""

    def __init__(self):
        handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        self.server = pyigtl.OpenIGTLinkServer(port=0, local_server=True)
        for s, h in handlers.items():  # pyigtl replaced them; the test process keeps its own
            signal.signal(s, h)
        self.port = self.server.server_address[1]

    def wait_client(self, timeout=30.0) -> None:
        t0 = time.monotonic()
        while not self.server.is_connected():
            if time.monotonic() - t0 > timeout:
                raise TimeoutError("no client connected to the pyigtl peer")
            time.sleep(0.01)

    def send(self, msg) -> None:
        self.server.send_message(msg, wait=True)

    def stream(self, frames, *, rate_hz=None, close=True, announce=None, extra=None):
        """Send ``frames`` (a list of lists of messages, one list per tick) at ``rate_hz`` (None:
        as fast as sent), then optionally a STRING ``announce`` (device 'planecal') and close."""
        self.wait_client()
        t0 = time.perf_counter()
        for k, msgs in enumerate(frames):
            if rate_hz:
                wait = t0 + k / rate_hz - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
            for m in msgs:
                self.send(m)
        if announce is not None:
            self.send(pyigtl.StringMessage(announce, device_name="planecal"))
        if close:
            time.sleep(0.05)
            self.stop()

    def in_thread(self, *args, **kwargs) -> threading.Thread:
        th = threading.Thread(target=self.stream, args=args, kwargs=kwargs, daemon=True)
        th.start()
        return th

    def stop(self) -> None:
        try:
            self.server.stop()
        except Exception:
            pass


def raw_server(payload_fn):
    """A one-client bare-socket server thread sending what ``payload_fn(conn)`` sends, then
    closing (for half messages and garbage, which pyigtl's server cannot send); returns the port."""
    lst = socket.create_server(("127.0.0.1", 0))
    port = lst.getsockname()[1]

    def run():
        conn, _ = lst.accept()
        with conn:
            payload_fn(conn)
        lst.close()

    threading.Thread(target=run, daemon=True).start()
    return port


def frames_of(images, poses, timestamps, *, image_name="Image", transform_name="ProbeToReference", spacing=(1.0, 1.0)):
    """PlusServer's ticks: per frame an IMAGE and a TRANSFORM with the same time stamp."""
    return [[image_msg(im, t, image_name, spacing), transform_msg(T, t, transform_name)]
            for im, T, t in zip(images, poses, timestamps)]


#: A child process streaming with pyigtl until it is killed (SIGKILL: no announcement, no FIN
#: from Python code; the kernel closes the socket).
KILLABLE = r'''
import sys, time, numpy as np, pyigtl
port_file, rate = sys.argv[1], float(sys.argv[2])
srv = pyigtl.OpenIGTLinkServer(port=0, local_server=True)
open(port_file + ".tmp", "w").write(str(srv.server_address[1]))
import os; os.replace(port_file + ".tmp", port_file)
while not srv.is_connected():
    time.sleep(0.01)
rng = np.random.default_rng(0)
k = 0
while True:
    img = rng.integers(0, 60, (120, 160), dtype=np.uint8)  # speckle only: no line, no calibration work
    T = np.eye(4); T[:3, 3] = [k * 1.0, 0.0, 100.0]
    srv.send_message(pyigtl.ImageMessage(img[None], timestamp=k / rate, device_name="Image"), wait=True)
    srv.send_message(pyigtl.TransformMessage(T, timestamp=k / rate, device_name="ProbeToReference"), wait=True)
    k += 1
    time.sleep(1.0 / rate)
'''
