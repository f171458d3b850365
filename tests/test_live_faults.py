"""planecal live against streams that misbehave as scanners and trackers do (issue 29), each sent
by an independent OpenIGTLink peer written here (pyigtl's own server and messages, tests/igtl_peer.py;
a bare socket or a killed child process where pyigtl's server cannot misbehave): a change of
image size, spacing or device name mid-stream, a tracker slower than the video, a stream faster
than the processing, every ending, and the misleading messages the issue lists."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from builders import library_under_ctrl_c, python_sigint_handler
from igtl_peer import KILLABLE, PyigtlPeer, frames_of, image_msg, raw_server, transform_msg

from planecal.live.client import run_live
from planecal.live.modes import UnknownPlaneMode
from planecal.live.session import LiveSession

ROOT = Path(__file__).resolve().parents[1]


def _scene_frames(n, size=(320, 240), seed=0):
    """n frames of a careless operator over a floor: images (small, so that tests are quick),
    poses, time stamps at 10 Hz."""
    from planecal.simulate.operator import FloorScene, careless_operator

    rng = np.random.default_rng(seed)
    scene = FloorScene.random(rng, size)
    op = careless_operator(scene, rng)
    states = [next(op) for _ in range(n)]
    return [scene.image(s, rng) for s in states], [scene.pose(s) for s in states], np.arange(n) * 0.1


def _session():
    return LiveSession(UnknownPlaneMode(), background=False, recalibrate_every=10**6)


def _log(out):
    return json.loads((Path(out) / "live.json").read_text())


# --------------------------------------------------------------------------- nothing collected is lost
def test_a_change_of_image_size_starts_a_new_segment_and_both_are_saved(tmp_path):
    """14 frames of 320x240, then 13 of 160x120 (the user zoomed): two segments, each recorded
    in its own folder with its own dataset, the user told; nothing fails on the mixed sizes."""
    im1, P1, t1 = _scene_frames(14, (320, 240), seed=1)
    im2, P2, t2 = _scene_frames(13, (160, 120), seed=2)
    peer = PyigtlPeer()
    peer.in_thread(frames_of(im1, P1, t1) + frames_of(im2, P2, t2 + 2.0), announce="END_OF_REPLAY 27 frames")

    class Notes:
        text = []

        def note(self, t):
            self.text.append(t)

        def frame(self, *a):
            pass

        def state(self, *a):
            pass

    notes = Notes()
    res = run_live(_session(), port=peer.port, out_dir=tmp_path / "o", every_frame=True, timeout_s=20, displays=[notes])
    from planecal.io.plus import read_sequence

    assert res.ending.key == "end_of_replay", res.ending
    assert [len(s.session.records) + s.session.n_dropped for s in res.segments] == [14, 13]
    r1 = read_sequence(tmp_path / "o" / "segment-1" / "recording.igs.mha")
    r2 = read_sequence(tmp_path / "o" / "segment-2" / "recording.igs.mha")
    assert r1.images.shape[1:] == (240, 320) and r2.images.shape[1:] == (120, 160)
    d2 = yaml.safe_load((tmp_path / "o" / "segment-2" / "dataset.yaml").read_text())
    assert d2["ultrasound"]["image_size"] == [160, 120]
    log = _log(tmp_path / "o")
    assert [s["geometry"]["image_size"] for s in log["segments"]] == [[320, 240], [160, 120]]
    assert "160x120" in log["segments"][1]["began"] and any("segment 2" in t for t in notes.text)


def test_a_change_of_spacing_or_of_the_image_device_starts_a_new_segment(tmp_path):
    im, P, t = _scene_frames(12, (160, 120), seed=3)
    frames = (frames_of(im[:4], P[:4], t[:4], spacing=(0.2, 0.2))
              + frames_of(im[4:8], P[4:8], t[4:8], spacing=(0.3, 0.3))        # the depth changed
              + frames_of(im[8:], P[8:], t[8:], image_name="Image_Probe2", spacing=(0.3, 0.3)))  # renamed
    peer = PyigtlPeer()
    peer.in_thread(frames)
    res = run_live(_session(), port=peer.port, out_dir=tmp_path / "o", every_frame=True, timeout_s=20)
    keys = [s.key for s in res.segments]
    assert [k[0] for k in keys] == ["Image", "Image", "Image_Probe2"] and [k[3] for k in keys] == [0.2, 0.3, 0.3]
    assert [s.session.received for s in res.segments] == [4, 4, 4]  # no image of the new name was lost
    assert res.ending.key == "server_closed"
    for k in (1, 2, 3):
        assert (tmp_path / "o" / f"segment-{k}" / "recording.igs.mha").exists() or \
            not res.segments[k - 1].session.records


def test_an_error_after_the_first_frame_writes_what_was_collected(tmp_path):
    """A failure inside planecal (here a display that raises at the 8th frame) ends the session
    with 'internal_error' (exit 1): the recording, its dataset and live.json with the traceback
    are written."""
    im, P, t = _scene_frames(12, seed=4)
    peer = PyigtlPeer()
    peer.in_thread(frames_of(im, P, t), close=False)

    class Breaks:
        n = 0

        def frame(self, session, ev, image=None):
            self.n += 1
            if self.n == 8:
                raise RuntimeError("a display failed")

        def state(self, *a):
            pass

    res = run_live(_session(), port=peer.port, out_dir=tmp_path / "o", every_frame=True, timeout_s=20,
                   displays=[Breaks()])
    peer.stop()
    from planecal.io.plus import read_sequence

    assert res.ending.key == "internal_error" and res.ending.exit_status == 1
    assert read_sequence(tmp_path / "o" / "recording.igs.mha").n_frames == len(res.session.records) >= 7
    log = _log(tmp_path / "o")
    assert log["stop_reason"] == "internal_error" and "a display failed" in log["traceback"]
    assert (tmp_path / "o" / "dataset.yaml").exists()


def test_memory_stays_bounded_on_an_endless_stream():
    """The pairing forgets tracker samples no image can need, holds a bounded number of waiting
    images, and the session's per-frame logs keep the last entries with full counts."""
    from planecal.live.pairing import MAX_SAMPLES, PosePairer
    from planecal.live.session import LOG_FRAMES

    p = PosePairer(max_pending=16)
    T = np.eye(4)
    for k in range(6000):
        p.add_pose(k * 0.01, T)
        if k % 3 == 0:
            p.add_image(k * 0.01, None)
        if k % 7 == 0:
            p.ready()
    assert len(p.times) <= MAX_SAMPLES and len(p.times) < 200  # the waiting images need the last few
    q = PosePairer(max_pending=16)
    for k in range(100):  # the tracker stopped: images wait, the oldest are dropped with the reason
        q.add_image(k * 0.01, None)
    out = q.ready()
    assert len(q.pending) == 16 and len(out) == 84 and "still unpaired" in out[0].reason
    s = _session()
    for k in range(LOG_FRAMES + 100):
        s.skip("skipped: test")
    assert len(s.dropped) == LOG_FRAMES and s.n_dropped == LOG_FRAMES + 100
    assert s.summary()["dropped_by_reason"] == {"skipped": LOG_FRAMES + 100}


# --------------------------------------------------------------------------- keeping up
def test_a_slow_tracker_releases_bursts_that_are_not_a_backlog(tmp_path):
    """A 5 Hz tracker with 20 Hz video, in real time: each tracker sample releases four images at
    once; none is skipped as 'fell behind'. The foreground's work is made small (every frame after
    the first a near-duplicate: no segmentation), so that it keeps up even on a loaded machine and
    the test is about the release, not the machine's speed."""
    im, P, _ = _scene_frames(48, (128, 96), seed=5)
    t = np.arange(48) / 20.0
    ticks = []
    for k in range(48):
        msgs = [image_msg(im[k], t[k])]
        if k % 4 == 0:
            msgs.append(transform_msg(P[k], t[k]))
        ticks.append(msgs)
    ticks.append([transform_msg(P[-1], t[-1] + 0.05)])
    peer = PyigtlPeer()
    peer.in_thread(ticks, rate_hz=20.0)
    from planecal.live.selection import FrameSelector

    session = LiveSession(UnknownPlaneMode(), background=False, recalibrate_every=10**6,
                          selector=FrameSelector(min_motion_mm=1e9))
    res = run_live(session, port=peer.port, out_dir=None, timeout_s=20)  # every_frame off: the default
    s = res.session
    assert s.received == 48
    assert not any(why.startswith("skipped") for _, why in s.dropped), s.dropped_by_reason


def test_a_stream_faster_than_the_processing_keeps_the_newest_and_counts_the_rest(tmp_path):
    """80 Hz (PlusServer-like: an IMAGE and a TRANSFORM per tick) while each image takes 40 ms
    (a display that sleeps): the newest ready image is processed and the older ready ones are
    skipped, counted; when the stream ends every image is accounted for, and the processed ones
    were taken within a few frame periods of their arrival (no unbounded queue)."""
    im, P, t = _scene_frames(100, (160, 120), seed=6)
    t = np.arange(100) / 80.0

    class Slow:
        def frame(self, *a):
            time.sleep(0.04)

        def state(self, *a):
            pass

    peer = PyigtlPeer()
    peer.in_thread(frames_of(im, P, t), rate_hz=80.0, announce="END_OF_REPLAY 100 frames")
    res = run_live(_session(), port=peer.port, out_dir=None, timeout_s=20, displays=[Slow()])
    s = res.session
    skipped = s.dropped_by_reason.get("skipped", 0)
    assert s.received == 100 and res.frames == 100
    assert 40 <= skipped <= 80, s.dropped_by_reason  # ~ 1 - 12.5 / 40 of them
    lat = np.asarray(s.latency_s)
    assert len(lat) == 100 - skipped and np.median(lat) < 0.2, np.percentile(lat, [50, 95])


def test_the_receive_queue_is_bounded_and_loses_nothing():
    """A foreground that does not read for a second: the receiver holds at most its bound (TCP
    holds the server back), then every message arrives, in order."""
    from planecal.live.igtl import IgtlReceiver

    peer = PyigtlPeer()
    msgs = [[transform_msg(np.eye(4), k * 0.01)] for k in range(300)]
    peer.in_thread(msgs)
    rx = IgtlReceiver("127.0.0.1", peer.port, max_queued=8)
    time.sleep(1.0)
    assert rx.queue.qsize() <= 8
    kind, got = _read_to_the_end(rx)
    assert kind == "end" and np.allclose(got, np.arange(300) * 0.01, atol=1e-6)


def _read_to_the_end(rx):
    """(the kind of the last item, the time stamps of the messages before it); closes ``rx``."""
    got = []
    while True:
        kind, item, _ = rx.queue.get(timeout=10)
        if kind != "message":
            break
        got.append(item.timestamp)
    rx.close()
    return kind, got


def test_a_receiver_not_started_reads_nothing_until_started():
    """``start=False``: the connection is made (the server is there) but nothing is read, TCP
    holding the server back, until ``start()``; then every message arrives, in order."""
    from planecal.live.igtl import IgtlReceiver

    peer = PyigtlPeer()
    peer.in_thread([[transform_msg(np.eye(4), k * 0.01)] for k in range(50)])
    rx = IgtlReceiver("127.0.0.1", peer.port, start=False)
    peer.wait_client(30)
    time.sleep(0.5)
    assert rx.queue.qsize() == 0 and not rx.thread.is_alive()
    rx.start()
    rx.start()  # once
    kind, got = _read_to_the_end(rx)
    assert kind == "end" and np.allclose(got, np.arange(50) * 0.01, atol=1e-6)


@pytest.mark.parametrize("library", ["converts", "swallows", "no_ctrl_c"])
def test_a_ctrl_c_that_a_library_converts_or_swallows_is_still_the_interruption(tmp_path, library):
    """A Ctrl-C while the line detection loads (a fresh install's first session compiles it) does
    not always reach planecal as a KeyboardInterrupt: numba's compiler raises a RuntimeError instead
    ("converts"), and one raised inside llvmlite's ctypes callback, while a cached kernel loads, is
    printed and dropped ("swallows"; the session then waited for images and ended as no_frames,
    7). Either way the session ends as interrupted (exit 130, what was collected written). The
    switch: the same error with no Ctrl-C is an error inside planecal (exit 1)."""
    session = _session()
    session.prepare = library_under_ctrl_c(library)
    peer = PyigtlPeer()
    with python_sigint_handler():
        res = run_live(session, port=peer.port, out_dir=tmp_path / "o", timeout_s=5)
    peer.stop()
    assert res.ending.key == ("internal_error" if library == "no_ctrl_c" else "interrupted"), res.ending
    assert res.ending.exit_status == (1 if library == "no_ctrl_c" else 130)
    assert _log(tmp_path / "o")["stop_reason"] == res.ending.key


# --------------------------------------------------------------------------- endings
def _cli(args, tmp_path, name="o"):
    from planecal.cli import main

    return main(["live", "--port", str(args.pop(0)), "--out", str(tmp_path / name), *args])


class _Queued:
    """A receiver whose messages are all queued before the session reads (a replay served faster
    than the session starts: the end arrives in the same read as the images)."""

    def __init__(self, messages, end=True):
        import queue

        self.queue = queue.Queue(maxsize=len(messages) + 1)
        for m in messages:
            self.queue.put(("message", m, time.monotonic()))
        if end:
            self.queue.put(("end", None, time.monotonic()))

    def start(self):
        pass

    def close(self):
        pass


@pytest.mark.parametrize("n", [3, 14])
def test_a_stream_that_ends_without_the_named_transform_is_refused_for_it(tmp_path, n):
    """A replay whose poses come under another name (ProbeToTracker for ProbeToReference) that
    ends before the refusal's ten images, or in the same read as them, is refused for the missing
    transform (exit 2, naming what came and --transform), not ended as a replay whose frames had no
    pose. The switch: the same stream with the named transform ends as a replay."""
    from planecal.live.igtl import END_PREFIX, string_message

    im, P, t = _scene_frames(n, (160, 120), seed=3)
    for name, key in (("ProbeToTracker", "refused"), ("ProbeToReference", "end_of_replay")):
        msgs = [m for pair in frames_of(im, P, t, transform_name=name) for m in pair]
        msgs.append(string_message(f"{END_PREFIX} {n} frames"))
        res = run_live(_session(), receiver=_Queued(msgs), out_dir=tmp_path / name, timeout_s=5, every_frame=True)
        assert res.ending.key == key, res.ending
        if key == "refused":
            assert res.ending.exit_status == 2 and f"sent {n} IMAGE 'Image' messages but no TRANSFORM 'ProbeToReference'" \
                in res.error and "TRANSFORM 'ProbeToTracker'" in res.error and "--transform" in res.error, res.error
            assert _log(tmp_path / name)["stop_reason"] == "refused"


@pytest.mark.parametrize("every_frame", [True, False])
def test_max_frames_stops_at_that_many_images_however_fast_they_come(tmp_path, every_frame):
    """A replay served at once (30 images and the end queued before the session reads, as
    ``serve --speed 0`` gives them): ``max_frames=10`` takes 10 images, no more, and ends as
    max_frames (exit 9), not at the end of the replay. The switch: without it, the replay's end."""
    from planecal.live.igtl import END_PREFIX, string_message

    im, P, t = _scene_frames(30, (160, 120), seed=5)
    msgs = [m for pair in frames_of(im, P, t) for m in pair] + [string_message(f"{END_PREFIX} 30 frames")]
    for cap, key, n in ((10, "max_frames", 10), (None, "end_of_replay", 30)):
        out = tmp_path / f"cap{cap}"
        res = run_live(_session(), receiver=_Queued(msgs), out_dir=out, timeout_s=5, every_frame=every_frame,
                       max_frames=cap)
        assert res.ending.key == key, res.ending
        assert res.frames == n and _log(out)["segments"][0]["frames_received"] == n, (res.frames, _log(out)["segments"])
        if cap:
            assert res.ending.exit_status == 9 and "10 images received (--max-frames)" in res.ending.text


def test_the_end_of_a_replay_the_server_closing_and_a_lost_connection_are_told_apart(tmp_path, capsys):
    im, P, t = _scene_frames(6, (160, 120), seed=7)
    peer = PyigtlPeer()
    peer.in_thread(frames_of(im, P, t), announce="END_OF_REPLAY 6 frames")
    assert _cli([peer.port, "--plane", "unknown", "--every-frame"], tmp_path, "a") == 4
    err = capsys.readouterr().err
    assert "announced the end of its stream" in err and _log(tmp_path / "a")["stop_reason"] == "end_of_replay"

    peer = PyigtlPeer()
    peer.in_thread(frames_of(im, P, t))  # PlusServer stops: it just closes
    assert _cli([peer.port, "--plane", "unknown", "--every-frame"], tmp_path, "b") == 5
    err = capsys.readouterr().err
    assert "the server closed the connection after 6 images" in err and "end of the stream" not in err
    assert _log(tmp_path / "b")["stop_reason"] == "server_closed"

    def half(conn):
        for msgs in frames_of(im, P, t):
            for m in msgs:
                conn.sendall(m.pack())
        conn.sendall(image_msg(im[0], 9.0).pack()[:3000])  # then the line goes dead

    assert _cli([raw_server(half), "--plane", "unknown", "--every-frame"], tmp_path, "c") == 6
    err = capsys.readouterr().err
    assert "connection lost in the middle of IMAGE message 'Image' (2942 of" in err
    log = _log(tmp_path / "c")
    assert log["stop_reason"] == "connection_lost" and log["segments"][0]["frames_received"] == 6


def test_a_server_killed_mid_stream_is_not_the_end_of_a_stream(tmp_path, capsys):
    port_file = tmp_path / "port"
    proc = subprocess.Popen([sys.executable, "-c", KILLABLE, str(port_file), "30"])
    try:
        t0 = time.monotonic()
        while not port_file.exists():
            assert time.monotonic() - t0 < 60 and proc.poll() is None
            time.sleep(0.05)
        import threading

        def kill_later():
            time.sleep(1.5)
            proc.send_signal(signal.SIGKILL)

        threading.Thread(target=kill_later, daemon=True).start()
        code = _cli([int(port_file.read_text()), "--plane", "unknown"], tmp_path)
    finally:
        proc.kill()
    err = capsys.readouterr().err
    assert code in (5, 6) and "end of the stream" not in err, err
    assert _log(tmp_path / "o")["stop_reason"] in ("server_closed", "connection_lost")


def test_the_stop_rule_ends_with_status_0(tmp_path):
    """A simulated session whose plane is known, streamed by the pyigtl peer: confident and its
    stated worst direction within a (loose) target: the stop rule, exit 0."""
    from planecal.io.plus import read_sequence
    from planecal.simulate.tracked import write_tracked_session

    root = write_tracked_session(tmp_path / "sim", seed=0, n_frames=20)
    rec = read_sequence(root / "recording.igs.mha")
    peer = PyigtlPeer()
    peer.in_thread(frames_of(rec.images, rec.transforms["ProbeToReference"], rec.timestamps), close=False)
    code = _cli([peer.port, "--dataset", str(root), "--target-mm", "5", "--every-frame", "--timeout", "120"], tmp_path)
    peer.stop()
    log = _log(tmp_path / "o")
    assert code == 0 and log["stop_reason"] == "stop_rule", log["stop"]
    assert log["segments"][0]["final"]["confident"]


def test_no_frame_ever_says_what_arrived_not_to_name_the_image_stream(tmp_path, capsys):
    peer = PyigtlPeer()  # accepts the connection, sends nothing
    code = _cli([peer.port, "--plane", "unknown", "--timeout", "1"], tmp_path)
    peer.stop()
    err = capsys.readouterr().err
    assert code == 7 and "sent nothing" in err and "--image" not in err, err
    assert _log(tmp_path / "o")["stop_reason"] == "no_frames"


def _default_sigint():  # the child of a test worker may inherit SIGINT ignored: a terminal's child does not
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _live_process(port, out, *extra):
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    return subprocess.Popen([sys.executable, "-m", "planecal", "live", "--port", str(port), "--plane", "unknown",
                             "--out", str(out), *extra], stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=_default_sigint)


def test_ctrl_c_exits_130_with_the_summary_and_a_second_one_at_once(tmp_path):
    """Three sessions side by side, each with its own peer: (a) Ctrl-C before any image arrived,
    (b) Ctrl-C 2 s into a 10 Hz stream, (c) Ctrl-C while the final calibration of 40 frames sent
    as fast as read runs, then Ctrl-C again: it ends at once."""
    im, P, t = _scene_frames(40, (160, 120), seed=8)
    peers = [PyigtlPeer() for _ in range(3)]  # (a) sends nothing: Ctrl-C is not "name the image stream"
    # (c) is a replay served as fast as read: --every-frame, or the scheduler skips the images that
    # wait while the first ones are processed (they arrive at once: the session connects before
    # it loads the line detection, and reads once it has)
    procs = [_live_process(peer.port, tmp_path / name, *(("--every-frame",) if name == "c" else ()))
             for peer, name in zip(peers, "abc")]
    try:
        peers[1].in_thread(frames_of(im, P, t), rate_hz=10.0, close=False)
        peers[2].in_thread(frames_of(im, P, t), close=False)
        for peer in peers:
            peer.wait_client(60)
        connected = time.monotonic()
        for k, after_s in ((0, 0.5), (1, 2.0), (2, 4.0)):
            time.sleep(max(0.0, connected + after_s - time.monotonic()))
            procs[k].send_signal(signal.SIGINT)
        time.sleep(0.3)
        t0 = time.monotonic()
        procs[2].send_signal(signal.SIGINT)
        err_c = procs[2].communicate(timeout=60)[1]
        assert procs[2].returncode == 130 and time.monotonic() - t0 < 15.0, err_c
        assert "Ctrl-C again" in err_c or "stopped: interrupted" in err_c, err_c
        err_a, err_b = (proc.communicate(timeout=120)[1] for proc in procs[:2])
    finally:
        for proc in procs:  # none is left running when an assertion fails
            if proc.poll() is None:
                proc.kill()
        for peer in peers:
            peer.stop()  # a streaming peer's thread is a daemon blocked on the closed connection: not joined
    assert procs[0].returncode == 130 and "before any image arrived" in err_a and "--image" not in err_a, err_a
    log = _log(tmp_path / "b")
    assert procs[1].returncode == 130 and "stopped: interrupted (Ctrl-C)" in err_b and "images received" in err_b, err_b
    assert log["stop_reason"] == "interrupted" and log["exit_status"] == 130


# --------------------------------------------------------------------------- misleading messages
def test_a_wrong_transform_is_one_clear_error(tmp_path, capsys):
    im, P, t = _scene_frames(12, (160, 120), seed=9)
    peer = PyigtlPeer()
    peer.in_thread(frames_of(im, P, t, transform_name="ProbeToTracker"), close=False)
    code = _cli([peer.port, "--plane", "unknown", "--every-frame"], tmp_path)
    peer.stop()
    err = capsys.readouterr().err
    assert code == 2 and "no TRANSFORM 'ProbeToReference'" in err and "TRANSFORM 'ProbeToTracker'" in err
    assert "only 0 frames" not in err and "no calibration" not in err, err
    log = _log(tmp_path / "o")
    reasons = log["segments"][0]["dropped_by_reason"]
    assert "skipped" not in reasons and reasons.get("no TRANSFORM 'ProbeToReference' in the stream") == 10, reasons


def test_an_empty_image_and_unknown_messages_are_named_and_counted(tmp_path, capsys):
    import pyigtl

    im, P, t = _scene_frames(4, (160, 120), seed=10)
    ticks = frames_of(im, P, t)
    ticks[1].append(pyigtl.ImageMessage(np.zeros((1, 0, 0), np.uint8), timestamp=0.15, device_name="Image"))
    for k in range(4):
        ticks[k].append(transform_msg(np.eye(4), t[k], "ReferenceToTracker"))
    ticks[2].append(pyigtl.PointMessage(positions=[[1.0, 2.0, 3.0]], names=["p"], device_name="Fiducials"))
    ticks[3].append(pyigtl.StringMessage("hello", device_name="Status"))
    peer = PyigtlPeer()
    peer.in_thread(ticks)
    _cli([peer.port, "--plane", "unknown", "--every-frame"], tmp_path)
    err = capsys.readouterr().err
    log = _log(tmp_path / "o")
    assert len(log["malformed_messages"]) == 1 and "an empty image" in log["malformed_messages"][0]
    assert "Subvolume" not in err
    assert log["ignored_messages"] == {"TRANSFORM 'ReferenceToTracker'": 4, "POINT 'Fiducials'": 1,
                                       "STRING 'Status'": 1}
    assert "6 messages ignored" in err


def test_serve_names_a_missing_file_and_prints_its_port_on_stdout(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    r = subprocess.run([sys.executable, "-m", "planecal", "serve", str(tmp_path / "nope.mha")], capture_output=True,
                       text=True, env=env, timeout=60)
    assert r.returncode == 2 and "nope.mha: no such file" in r.stderr, r.stderr


def test_the_medium_is_water_by_default_and_as_given(tmp_path, capsys):
    im, P, t = _scene_frames(3, (160, 120), seed=11)
    for name, extra, want in (("a", [], 1482.0), ("b", ["--calibration-speed", "1450"], 1450.0)):
        peer = PyigtlPeer()
        peer.in_thread(frames_of(im, P, t))
        _cli([peer.port, "--plane", "unknown", "--every-frame", "--min-motion-mm", "0", *extra], tmp_path, name)
        ds = yaml.safe_load((tmp_path / name / "dataset.yaml").read_text())
        assert ds["speed_of_sound_m_s"]["calibration_medium"] == want
        err = capsys.readouterr().err
        assert ("water at 20 C (1482 m/s)" in err) == (not extra)


def test_the_status_line_says_why_the_calibration_is_not_determined_not_whose_it_is():
    """A real refusal (frames of a probe that only translated) begins with the sequence it names,
    ``live (unknown plane): ``; the status line shows the reason after it, whole words, within
    the terminal's width."""
    from planecal.live.display import WIDTH, status_lines

    im, P, t = _scene_frames(14, (160, 120), seed=3)
    P = np.array(P, float)
    P[:, :3, :3] = P[0, :3, :3]  # one orientation throughout
    session = LiveSession(UnknownPlaneMode(), background=False, recalibrate_every=1)
    for k in range(len(im)):
        session.add_image(im[k], P[k], t[k], None)
    session.poll()
    assert session.recal.error.startswith("live (unknown plane): the probe's motion cannot determine the calibration")
    line = status_lines(session)[0]
    assert line.startswith("14 kept of 14 | no calibration yet | not determined: the probe's motion"), line
    assert len(line) <= WIDTH and not line.endswith("cann..."), line  # cut at a word, inside the width


def test_a_stream_of_another_image_size_than_the_datasets_is_refused_not_a_bug(tmp_path):
    """`--dataset` names a session of W x H images; a stream of smaller ones (another depth
    setting) is refused (exit 2) naming the dataset's file and both sizes, not ended as an error
    inside planecal (exit 1, a traceback); what was collected is written."""
    from planecal.io.plus import read_sequence
    from planecal.live.modes import KnownPlaneMode
    from planecal.simulate.tracked import write_tracked_session

    root = write_tracked_session(tmp_path / "sim", seed=0, n_frames=4)
    rec = read_sequence(root / "recording.igs.mha")
    h, w = rec.images.shape[1:]
    small = np.ascontiguousarray(rec.images[:, : h - 16, : w - 24])
    msgs = [m for pair in frames_of(small, rec.transforms["ProbeToReference"], rec.timestamps) for m in pair]
    res = run_live(LiveSession(KnownPlaneMode(root), background=False), receiver=_Queued(msgs), out_dir=tmp_path / "o",
                   timeout_s=5, every_frame=True)
    assert res.ending.key == "refused" and res.ending.exit_status == 2, res.ending
    assert f"the stream's images are {w - 24}x{h - 16} px, the dataset's ultrasound.image_size is {w}x{h} px" \
        in res.error and "dataset.yaml" in res.error, res.error
    log = _log(tmp_path / "o")
    assert log["stop_reason"] == "refused" and "internal" not in json.dumps(log).lower(), log["stop"]


def test_the_saved_dataset_records_the_scanners_spacing_for_the_estimate_or_says_it_has_none(tmp_path, caplog):
    """With no --nominal-spacing, the saved dataset.yaml records the spacing a scanner set for
    1540 m/s shows for the estimated scales in the medium: the lateral scale as estimated, the
    axial one x 1540 / medium (the lateral one was scaled too, 3.9 % off). With no calibration
    reached, the file says its spacing is a placeholder and the session warns."""
    from planecal.live.defaults import SCANNER_M_S, WATER_20C_M_S
    from planecal.live.igtl import END_PREFIX, string_message

    for n in (30, 6):
        im, P, t = _scene_frames(n, (160, 120), seed=5)
        msgs = [m for pair in frames_of(im, P, t) for m in pair] + [string_message(f"{END_PREFIX} {n} frames")]
        out = tmp_path / f"n{n}"
        caplog.clear()
        res = run_live(_session(), receiver=_Queued(msgs), out_dir=out, timeout_s=5, every_frame=True)
        text = (out / "dataset.yaml").read_text()
        nominal = yaml.safe_load(text)["ultrasound"]["nominal_spacing_mm"]
        final = res.segments[0].final
        if n == 30:
            ax, ay = final.calibration.scale
            np.testing.assert_allclose(nominal, [ax, ay * SCANNER_M_S / WATER_20C_M_S], rtol=1e-12)
            assert "placeholder" not in text
        else:
            assert final is None or final.calibration is None
            assert "placeholders (1 mm/px), not the scanner's" in text and nominal == [1.0, 1.0]
            assert any("nominal_spacing_mm is a placeholder" in r.getMessage() for r in caplog.records)
