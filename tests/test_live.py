"""planecal live, without a network: pairing by time stamp, frame selection, the OpenIGTLink
framing and its errors, the session's stop rule (simulated operator)."""

from __future__ import annotations

import socket

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from planecal.live.igtl import (
    MalformedMessage,
    StreamError,
    image_array,
    image_message,
    read_message,
    send_message,
    transform_message,
)
from planecal.live.pairing import PosePairer
from planecal.live.selection import FrameSelector
from planecal.tracking.interpolate import interpolate_poses


def _pose(t):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.3 * np.sin(t), 0.2 * t, -0.1]).as_matrix()
    T[:3, 3] = [10 * t, 5 * np.cos(t), 100.0]
    return T


# --------------------------------------------------------------------------- pairing
def test_pairing_exact_and_interpolated_as_the_offline_tracking_stage():
    """With a lag the pose is interpolated on SO(3) between the samples around t + lag, exactly as
    :func:`planecal.tracking.interpolate.interpolate_poses` does over the whole stream offline."""
    ts = np.arange(0, 2, 0.02)  # a 50 Hz tracker
    lag = 0.013
    p = PosePairer(tracker_lag_s=lag)
    p0 = PosePairer()
    for t in ts:
        p.add_pose(t, _pose(t))
        p0.add_pose(t, _pose(t))
    q = ts[5:-5:5]  # image stamps that are sample stamps too
    for t in q:
        p.add_image(t, np.zeros((2, 2), np.uint8))
        p0.add_image(t, np.zeros((2, 2), np.uint8))
    out = p.ready()
    T, ok, _ = interpolate_poses(ts, np.stack([_pose(t) for t in ts]), q + lag)
    assert [o.how for o in out] == ["interpolated"] * len(q) and ok.all()
    assert np.allclose(np.stack([o.pose for o in out]), T, atol=1e-12)
    exact = p0.ready()  # no lag: the sample stamped with the image's time, as PlusServer sends them
    assert all(o.how == "exact" for o in exact)
    assert np.array_equal(np.stack([o.pose for o in exact]), np.stack([_pose(t) for t in q]))


def test_pairing_waits_drops_and_settles_with_reasons():
    p = PosePairer()
    p.add_pose(1.0, _pose(1.0))
    p.add_image(0.5, "early")
    p.add_image(1.5, "waiting")
    out = p.ready()
    assert len(out) == 1 and out[0].pose is None and "before the first valid tracker sample" in out[0].reason
    assert [x[1] for x in p.pending] == ["waiting"]  # no sample after it yet: it waits
    p.add_pose(2.0, _pose(2.0), status="OK")
    p.add_pose(3.0, _pose(3.0), status="INVALID")
    p.add_image(3.0, "invalid")
    out = p.ready()
    assert out[0].image == "waiting" and out[0].how == "interpolated"
    assert out[1].image == "invalid" and out[1].pose is None and "TransformStatus INVALID" in out[1].reason
    p.add_image(5.0, "never")
    assert p.ready() == []
    out = p.ready(final=True)
    assert out[0].pose is None and "stream ended" in out[0].reason
    # a gap longer than 5 median intervals is not bridged
    g = PosePairer()
    for t in (0.0, 0.1, 0.2, 0.3, 2.0):
        g.add_pose(t, _pose(t))
    g.add_image(1.0, "gap")
    assert "gap" in g.ready()[0].reason
    # a pose that is not rigid is invalid
    h = PosePairer()
    bad = _pose(0.0)
    bad[:3, :3] *= 1.1
    h.add_pose(0.0, bad)
    h.add_image(0.0, "x")
    assert h.ready()[0].pose is None


# --------------------------------------------------------------------------- selection
def test_static_frames_are_dropped_moving_ones_kept():
    rng = np.random.default_rng(0)
    s = FrameSelector(min_motion_mm=0.5)
    T = _pose(0.3)
    s.keep(T)
    jitter = T.copy()
    jitter[:3, 3] += rng.normal(0, 0.05, 3)  # a static probe: tracker jitter
    assert s.duplicate_of(jitter) is not None
    moved = T.copy()
    moved[:3, 3] += [2.0, 0, 0]
    assert s.duplicate_of(moved) is None
    turned = T.copy()
    turned[:3, :3] = Rotation.from_rotvec([0, 0, np.radians(1.0)]).as_matrix() @ T[:3, :3]  # 1 deg at 150 mm
    assert s.duplicate_of(turned) is None
    # with a calibration the image's corners are what must move
    from planecal.simulate.instances import realistic_calibration

    cal = realistic_calibration()
    assert s.duplicate_of(jitter, cal, (640, 480)) is not None
    assert s.duplicate_of(moved, cal, (640, 480)) is None


# --------------------------------------------------------------------------- OpenIGTLink framing
def _pair():
    a, b = socket.socketpair()
    b.settimeout(5.0)
    return a, b


def test_messages_round_trip_with_time_stamps_and_status():
    a, b = _pair()
    img = np.random.default_rng(1).integers(0, 255, (48, 64), dtype=np.uint8)
    T = _pose(0.7)
    send_message(a, image_message(img, 1700000000.25))
    send_message(a, transform_message(T, 1700000000.25, status="INVALID"))
    a.close()
    m = read_message(b)
    assert m.message_type == "IMAGE" and m.device_name == "Image" and m.timestamp == pytest.approx(1700000000.25, abs=1e-6)
    assert np.array_equal(image_array(m), img)
    m = read_message(b)
    assert m.device_name == "ProbeToReference" and m.metadata["TransformStatus"] == "INVALID"
    assert np.allclose(m.matrix, T, atol=1e-4)  # TRANSFORM is float32 on the wire
    assert read_message(b) is None  # the end of the stream


def test_corrupt_message_is_reported_and_the_stream_goes_on():
    a, b = _pair()
    good = transform_message(_pose(0.1), 1.0).pack()
    bad = bytearray(transform_message(_pose(0.2), 2.0).pack())
    bad[-30] ^= 0xFF  # a flipped byte in the body
    a.sendall(bytes(bad) + good)
    a.close()
    with pytest.raises(MalformedMessage, match="CRC"):
        read_message(b)
    assert read_message(b).timestamp == pytest.approx(1.0)


def test_garbage_and_truncation_end_the_stream_with_what_was_being_read():
    a, b = _pair()
    a.sendall(b"\xff" * 58)
    a.close()
    with pytest.raises(StreamError, match="malformed OpenIGTLink header"):
        read_message(b)
    a, b = _pair()
    msg = image_message(np.zeros((40, 50), np.uint8), 3.0).pack()
    a.sendall(msg[:-100])
    a.close()
    with pytest.raises(StreamError, match=r"connection lost in the middle of IMAGE message 'Image'"):
        read_message(b)


# --------------------------------------------------------------------------- session and stop rule
def test_session_stops_when_confident_and_determined():
    """A guided simulated operator (plane unknown) with the default target (0.75 mm, the stated
    worst direction): the session stops by itself, confident, its stated worst direction within
    the target, and the true error is within the stated p95 (seed 1 of the in-process study in
    docs/live.md)."""
    from planecal.live.modes import UnknownPlaneMode
    from planecal.live.operator_study import run
    from planecal.live.session import DEFAULT_TARGET_MM

    r = run("guided", 1, max_frames=400, every=10)
    assert r["stopped"] and r["confident"], r
    assert r["frames"] < 400 and r["stated"]["worst_mm"] <= DEFAULT_TARGET_MM
    assert r["true_error_mm"] < r["stated"]["p95_mm"]
    assert UnknownPlaneMode.min_frames == 12


# --------------------------------------------------------------------------- keeping up (no network)
def test_scheduler_processes_bursts_and_skips_only_when_slower_than_the_stream():
    """Four images released at once (a 5 Hz tracker, 20 Hz video) are all processed while the
    foreground takes 28 ms per image; at 80 Hz with 40 ms per image the newest ready one is
    processed and the older ones skipped; a ready image waiting over 0.5 s behind a newer one is
    skipped whatever the rates."""
    from planecal.live.pairing import Paired
    from planecal.live.schedule import FrameScheduler

    def imgs(ts):
        return [Paired(t, None, np.eye(4)) for t in ts]

    s = FrameScheduler()
    for t in np.arange(0, 1, 0.05):
        s.received(t)
    s.processed(0.028)
    s.add(imgs([0.05, 0.10, 0.15, 0.20]), now=10.0)
    got = [s.take(now=10.0 + 0.028 * k) for k in range(4)]
    assert [p.timestamp for p, _ in got] == [0.05, 0.10, 0.15, 0.20] and all(not sk for _, sk in got)

    f = FrameScheduler()
    for t in np.arange(0, 1, 1 / 80):
        f.received(t)
    f.processed(0.040)
    f.add(imgs([1.0, 1.0125, 1.025]), now=5.0)
    p, skipped = f.take(now=5.0)
    assert p.timestamp == 1.025 and [x.timestamp for x, _ in skipped] == [1.0, 1.0125]
    assert "slower than the stream (12 ms between images)" in skipped[0][1]

    w = FrameScheduler()
    for t in np.arange(0, 1, 0.05):
        w.received(t)
    w.add(imgs([0.0, 0.05]), now=0.0)
    p, skipped = w.take(now=0.7)
    assert p.timestamp == 0.05 and "waited 0.70 s" in skipped[0][1]
    e = FrameScheduler(every_frame=True)
    e.processed(1.0)
    e.add(imgs([0.0, 0.05]), now=0.0)
    p, skipped = e.take(now=9.0)
    assert p.timestamp == 0.0 and not skipped


def test_the_operator_reads_the_advice_live_prints():
    """The closed-loop study's operator parses the status lines as planecal live prints them
    (planecal.live.display): the motion of the last line, None when there is no advice."""
    import io

    from planecal.live.closed_loop import _AdviceReader
    from planecal.live.display import SHORT_MOTION

    lines = [f"28 kept of 30 | Error 2.10 mm, p95 3.00 | not confident: weakly determined | worst direction "
             f"2.00 mm (stop at 0.75) | next: {SHORT_MOTION[k]}\n" for k in ("tilt_front_back", "raise_lower")]
    lines.append("38 kept of 40 | Error 0.60 mm, p95 0.80 | confident | worst direction 0.50 mm (stop at 0.75)\n")
    r = _AdviceReader(io.StringIO(lines[0]))
    r.thread.join(5)
    assert r() == "tilt_front_back"
    r = _AdviceReader(io.StringIO("".join(lines[:2])))
    r.thread.join(5)
    assert r() == "raise_lower" and not r.done
    r = _AdviceReader(io.StringIO("".join(lines) + "planecal live: stopped: the calibration is confident\n"))
    r.thread.join(5)
    assert r() is None and r.done
