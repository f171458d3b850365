"""planecal live end to end over OpenIGTLink on localhost (ephemeral ports, no display): the
PLUS single-wall sweep and simulated sessions served by planecal serve, the live result against
the offline calibration, the saved recording, guidance, and the error paths."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from igtl_peer import raw_server

from planecal.live.client import run_live
from planecal.live.igtl import image_message, send_message, transform_message
from planecal.live.modes import KnownPlaneMode, UnknownPlaneMode
from planecal.live.serve import Replay, Server, load_replay, serve_in_thread
from planecal.live.session import LiveSession

# one worker runs this module, so that its module-scoped fixtures are built once
pytestmark = [pytest.mark.xdist_group("live_e2e"), pytest.mark.usefixtures("memoised_segmentation")]  # offline routes re-segment the live frames

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ROOT / "data" / "plus-single-wall" / "SingleWallCalibrationTest.mha"
NOMINAL = (0.1024590163934426, 0.1123595505617978)


def _grid_rms(c1, c2, size):
    from planecal.trust.metric import image_grid

    g = image_grid(size)
    return float(np.sqrt(np.mean(np.sum((c1.image_to_marker(g) - c2.image_to_marker(g)) ** 2, axis=1))))


def _live(replay_or_server, session, out, **kw):
    server = replay_or_server if isinstance(replay_or_server, Server) else Server(replay_or_server, port=0, speed=0)
    serve_in_thread(server)
    return run_live(session, port=server.port, out_dir=out, every_frame=True, timeout_s=30.0, **kw), server


# --------------------------------------------------------------------------- the PLUS single-wall sweep
@pytest.fixture(scope="module")
def sweep_run(tmp_path_factory):
    """Every other frame of the sweep (50), served as fast as read, calibrated live (plane
    unknown), the viewer data recorded to a file."""
    import io

    from planecal.live.display import RerunDisplay, TerminalDisplay

    out = tmp_path_factory.mktemp("live") / "sweep_live"
    replay = load_replay(SWEEP)
    server = Server(replay, port=0, speed=0, frames=np.arange(0, 100, 2))
    rrd = out.parent / "sweep_live.rrd"
    disp = RerunDisplay(rrd)
    log = io.StringIO()  # not a terminal: one status line per recalibration
    res, _ = _live(server, LiveSession(UnknownPlaneMode(nominal_spacing_mm=NOMINAL)), out,
                   displays=[disp, TerminalDisplay(log)])
    disp.close()
    res.status_log = log.getvalue().splitlines()
    return res, out, rrd, replay


def test_sweep_live_result_equals_the_offline_calibration_of_its_recording(sweep_run, tmp_path):
    from planecal.cli import main

    res, out, _, _ = sweep_run
    assert res.error is None and res.ending.key == "end_of_replay" and "announced the end" in res.stop_reason
    assert res.session.received == 50 and len(res.session.records) == 50  # a moving sweep: nothing dropped
    doc = json.loads((out / "calibration.json").read_text())
    assert (out / "calibration_plus.xml").exists() and (out / "live.json").exists()
    # the saved recording, calibrated offline as a PLUS file: the same result, to the last bit
    off = tmp_path / "off.json"
    assert main(["calibrate", str(out / "recording.igs.mha"), "--out", str(off), "--nominal-spacing", *map(str, NOMINAL)]) == 0
    o = json.loads(off.read_text())
    assert o["matrix"] == doc["matrix"] and o["warnings"] == doc["warnings"]
    assert o["diagnostics"]["confident"] == doc["diagnostics"]["confident"]
    # ... and as the dataset folder the session wrote (candidates rounded to 1e-4 px there)
    off2 = tmp_path / "off2.json"
    assert main(["calibrate", str(out), "--out", str(off2)]) == 0
    o2 = json.loads(off2.read_text())
    from planecal.calibration import Calibration

    assert _grid_rms(Calibration.from_dict(o2), Calibration.from_dict(doc), (488, 356)) < 1e-3
    assert o2["warnings"] == doc["warnings"]


def test_sweep_live_result_equals_the_offline_calibration_of_the_frames_it_kept(sweep_run):
    """The same 50 frames from the original file (float64 poses; OpenIGTLink's TRANSFORM carries
    float32): within 0.01 mm of mapped points, 1/200 of the calibration's own jackknife spread."""
    from planecal.calibration import Calibration
    from planecal.io.plus import read_sequence
    from planecal.unknown_plane import calibrate_unknown_plane
    from planecal.unknown_plane.plus_recording import frames_from_plus

    res, out, _, _ = sweep_run
    rec = read_sequence(out / "recording.igs.mha")
    orig = read_sequence(SWEEP)
    frames, _, _ = frames_from_plus(orig)
    kept = list(range(0, 100, 2))  # the served frames, in order; all were kept (checked above)
    sub = [f for f in frames if f.id in set(kept)]
    # moved to the scanner's display as the live calibration records it (its imaging model)
    from planecal.imaging.model import ImagingModel
    from planecal.unknown_plane.dataset_run import displayed_frames

    doc = json.loads((out / "calibration.json").read_text())
    imaging = ImagingModel.from_dict(doc["imaging_model"])
    up = calibrate_unknown_plane(displayed_frames(sub, imaging), nominal_spacing_mm=NOMINAL, image_size=(488, 356),
                                 imaging=imaging)
    live = Calibration.from_dict(doc)
    d = _grid_rms(up.calibration, live, (488, 356))
    assert d < 0.01, d
    assert d < up.outcome.uncertainty["mapped_point_std_mm"]["rms_mm"] / 200
    # the poses saved are the float32 ones received
    assert np.abs(rec.transforms["ProbeToReference"] - orig.transforms["ProbeToReference"][kept]).max() < 1e-3


def test_sweep_guidance_names_the_missing_tilt_early(sweep_run):
    """The sweep's tilts are small (7.2, 2.3, 1.2 deg RMS): from the first advice on, live asks for
    a tilt, and it never declares the calibration done."""
    res, _, _, _ = sweep_run
    adv = [h["advice"] for h in res.session.history if h["advice"]]
    assert adv, res.session.history
    assert adv[0]["motion"] in ("tilt_front_back", "tilt_sideways")
    assert all(a["motion"] in ("tilt_front_back", "tilt_sideways") for a in adv)
    assert not res.session.done and adv[-1]["determinacy"]["directions"][0]["std_mm"] > 0.5


def test_every_status_states_the_uncertainty_the_written_calibration_states(sweep_run):
    """Each status line after a recalibration the library accepted states its Error (PLUS's, the
    mapped points' p50), p95, the verdict and, when not confident, the first reason; the last
    one the figures written in calibration_plus.xml and calibration.json."""
    import re

    res, out, _, _ = sweep_run
    doc = json.loads((out / "calibration.json").read_text())
    xml = (out / "calibration_plus.xml").read_text()
    written = float(re.search(r'Error="([0-9.]+)"', xml).group(1))
    accepted = [h for h in res.session.history if h["stated"]]
    lines = [x for x in res.status_log if "Error" in x]
    assert accepted and len(lines) >= len(accepted), res.status_log
    for x in lines:
        assert re.search(r"Error \d+\.\d\d mm, p95 \d+\.\d\d \| (confident|not confident: \w+)", x), x
    last = res.status_log[-1]
    pe = doc["uncertainty"]["point_error_mm"]
    assert f"Error {written:.2f} mm, p95 {pe['p95']:.2f}" in last and f"{pe['p50']:.2f}" == f"{written:.2f}"
    assert f"worst direction {doc['uncertainty']['worst_direction_std_mm']:.2f} mm" in last
    if not doc["diagnostics"]["confident"]:
        from planecal.live.display import short_reason

        assert "not confident: " + short_reason(doc["diagnostics"]["reasons"][0], 20)[:12] in last


def test_the_status_fits_80_columns_and_never_wraps_on_a_narrower_terminal(sweep_run):
    """The status written to a pseudo-terminal of 80, then 44 columns: a small terminal
    emulator replays the bytes; no character reaches the last column (no wrap), the two lines
    are redrawn in place, and the 80-column one holds the whole first line."""
    import fcntl
    import os
    import pty
    import re
    import struct
    import termios

    from planecal.live.display import TerminalDisplay, status_lines

    res, _, _, _ = sweep_run
    for cols in (80, 44):
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, cols, 0, 0))
        stream = os.fdopen(slave, "w")
        d = TerminalDisplay(stream)
        assert d.tty
        for _ in range(3):
            d.state(res.session)
            d.note("segment 2: images now 244x178 px (were 488x356): a new segment, calibrated on its own")
            d.frame(res.session, {})
        width = d.width()
        d.close()
        stream.close()
        data = b""
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            data += chunk
        os.close(master)
        col, widest, text, row = 0, 0, data.decode(), 0
        for tok in re.findall(r"\x1b\[\d*[A-Za-z]|.|\n", text, flags=re.S):
            if tok == "\r":
                col = 0
            elif tok == "\n":
                row += 1
            elif tok.startswith("\x1b"):
                row -= int(tok[2:-1] or 1) if tok.endswith("A") else 0
            else:
                col += 1
                widest = max(widest, col)
        assert widest <= cols - 1, (cols, widest)
        import textwrap

        note_rows = len(textwrap.wrap("segment 2: images now 244x178 px (were 488x356): a new segment, calibrated on "
                                      "its own", width))
        assert row <= 3 * note_rows + 2  # redrawn in place: the notes scroll, the two status lines do not
        if cols == 80:
            assert status_lines(res.session)[0] in text


def test_sweep_viewer_recording_holds_the_image_candidates_bars_and_advice(sweep_run):
    import rerun.chunk as rc

    _, _, rrd, _ = sweep_run
    store = rc.RrdReader(str(rrd)).store()
    paths = {str(p) for p in _entity_paths(store)}
    for e in ("/live/image", "/live/image/candidates", "/live/determinacy", "/live/advice", "/world/probe",
              "/world/frames"):
        assert e in paths, sorted(paths)


def _entity_paths(store):
    for attr in ("entity_paths", "entities"):
        if hasattr(store, attr):
            v = getattr(store, attr)
            return v() if callable(v) else v
    schema = store.schema()
    return {c.entity_path for c in schema.component_columns()}


# --------------------------------------------------------------------------- a simulated session, plane known
@pytest.fixture(scope="module")
def sim_dataset(tmp_path_factory):
    from planecal.simulate.tracked import write_tracked_session

    return write_tracked_session(tmp_path_factory.mktemp("simtr") / "sim_tracked", seed=0, n_frames=24)


def test_simulated_session_known_plane_live_equals_offline_and_truth(sim_dataset, tmp_path):
    from planecal.calibration import Calibration
    from planecal.cli import main
    from planecal.simulate.tracked import truth

    out = tmp_path / "sim_live"
    res, _ = _live(load_replay(sim_dataset), LiveSession(KnownPlaneMode(sim_dataset)), out)
    assert res.error is None
    doc = json.loads((out / "calibration.json").read_text())
    off = tmp_path / "off.json"
    assert main(["calibrate", str(out), "--out", str(off)]) == 0  # the saved recording as a dataset folder
    o = json.loads(off.read_text())
    assert o["matrix"] == doc["matrix"] and o["warnings"] == doc["warnings"]
    # the estimate is the display grid at the scanner's own speed (the scan-geometry model), judged against
    # the truth for that speed; the calibration for the water it was made in against the water's truth
    assert doc["imaging_model"]["estimated_for_speed_m_s"] == 1540.0
    err = _grid_rms(Calibration.from_dict(doc), truth(sim_dataset, 1540.0), (640, 480))
    assert err < 1.0, err
    err = _grid_rms(Calibration.from_dict(doc["media"]["calibration_medium"]), truth(sim_dataset), (640, 480))
    assert err < 1.0, err
    ds = yaml.safe_load((out / "dataset.yaml").read_text())
    assert ds["tracking"] == "tracker" and (out / ds["ultrasound"]["mask"]).exists()


# --------------------------------------------------------------------------- guidance over the stream
def _floor_dataset(root: Path, scene, states, rng):
    """A tracker-mode dataset of a FloorScene: images, tracked poses, the floor's pose known."""
    from planecal.io.plus import write_sequence

    imgs, poses = [], []
    for s in states:
        pose, _, _ = scene.measure(s, rng)
        imgs.append(scene.image(s, rng))
        poses.append(pose)
    root.mkdir(parents=True)
    write_sequence(root / "recording.igs.mha", np.stack(imgs), {"ProbeToReference": np.stack(poses)},
                   timestamps=np.arange(len(imgs)) * 0.05)
    w, h = scene.image_size
    doc = {"format_version": 1, "tracking": "tracker",
           "ultrasound": {"image_size": [w, h], "nominal_spacing_mm": [float(x) for x in scene.calibration.scale],
                          "depth_mm": float(scene.calibration.scale[1] * h)},
           "speed_of_sound_m_s": {"scanner": 1540, "calibration_medium": 1540},
           "phantoms": {"floor": {"pose": scene.reference_from_station.tolist(), "planes": [[0.0, 0.0, 1.0, 0.0]]}},
           "sequences": {"sweep": {"phantom": "floor", "plus": {"file": "recording.igs.mha",
                                                                "transform": "ProbeToReference"}}}}
    (root / "dataset.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return root


def test_guidance_names_the_missing_rotation_and_stops_naming_it_once_it_arrives(tmp_path):
    """A session streamed in a chosen order: 24 frames that barely tilt front-to-back (+-1 deg),
    then 16 that do (15-30 deg). Once the first are enough to calibrate from (12 and more; from 4
    and 8 the estimate is too rough to tell), live advises tilting front-to-back in most
    recalibrations and in the last before the others arrive; once some of the others have arrived
    it does not (here it stops by itself: confident and determined to the target)."""
    from dataclasses import replace

    from planecal.simulate.operator import FloorScene, ProbeState

    rng = np.random.default_rng(3)
    scene = FloorScene.random(rng)
    first, second = [], []
    while len(first) < 24 or len(second) < 16:
        s = ProbeState(heading_deg=rng.uniform(-40, 40), sideways_deg=rng.uniform(-20, 20),
                       front_back_deg=rng.uniform(-1, 1), depth_px=rng.uniform(150, 400),
                       x_mm=rng.uniform(-60, 60), y_mm=rng.uniform(-60, 60))
        if len(first) >= 24:
            s = replace(s, front_back_deg=rng.choice([-1.0, 1.0]) * rng.uniform(15, 30))
        if scene.visible(s):
            (first if len(first) < 24 else second).append(s)
    root = _floor_dataset(tmp_path / "floor", scene, first + second, rng)
    session = LiveSession(KnownPlaneMode(root), background=False, recalibrate_every=4)
    res, _ = _live(load_replay(root), session, tmp_path / "out")
    hist = [h for h in res.session.history if h["advice"]]
    early = [h["advice"]["motion"] for h in hist if 12 <= h["frames_calibrated"] <= 24]
    late = hist[-1]["advice"]["motion"]
    seen = [(h["frames_calibrated"], h["advice"]["motion"]) for h in hist]
    assert early and early[-1] == "tilt_front_back" and early.count("tilt_front_back") > len(early) / 2, seen
    assert late != "tilt_front_back", hist[-1]
    assert hist[-1]["frames_calibrated"] > 24
    assert res.session.done or hist[-1]["frames_calibrated"] == 40


# --------------------------------------------------------------------------- errors keep what was collected
def _fast_replay(n=16, seed=0):
    from planecal.simulate.operator import FloorScene, careless_operator

    rng = np.random.default_rng(seed)
    scene = FloorScene.random(rng)
    op = careless_operator(scene, rng)
    states = [next(op) for _ in range(n)]
    imgs = np.stack([scene.image(s, rng) for s in states])
    poses = np.stack([scene.pose(s) for s in states])
    return Replay(imgs, poses, np.ones(n, bool), np.arange(n) * 0.1)


def test_lost_connection_is_an_error_and_keeps_the_frames(tmp_path):
    rp = _fast_replay(14)

    def send(conn):
        for i in range(rp.n_frames):
            send_message(conn, image_message(rp.images[i], rp.timestamps[i]))
            send_message(conn, transform_message(rp.poses[i], rp.timestamps[i]))
        conn.sendall(image_message(rp.images[0], 99.0).pack()[:5000])  # then the line goes dead

    port = raw_server(send)
    res = run_live(LiveSession(UnknownPlaneMode(), background=False), port=port, out_dir=tmp_path / "o",
                   every_frame=True, timeout_s=20)
    assert res.error and "connection lost in the middle of IMAGE message 'Image'" in res.error
    from planecal.io.plus import read_sequence

    assert read_sequence(tmp_path / "o" / "recording.igs.mha").n_frames == len(res.session.records) == 14
    log = json.loads((tmp_path / "o" / "live.json").read_text())
    assert log["error"] == res.error


def test_malformed_messages_are_dropped_with_a_warning_and_the_stream_goes_on(tmp_path):
    rp = _fast_replay(6)

    def send(conn):
        for i in range(rp.n_frames):
            msg = bytearray(image_message(rp.images[i], rp.timestamps[i]).pack())
            if i == 2:
                msg[100] ^= 0xFF  # corrupt frame 2's image
            conn.sendall(bytes(msg))
            send_message(conn, transform_message(rp.poses[i], rp.timestamps[i]))

    res = run_live(LiveSession(UnknownPlaneMode(), background=False), port=raw_server(send), out_dir=tmp_path / "o",
                   every_frame=True, timeout_s=20)
    assert res.error is None and len(res.malformed) == 1 and "CRC" in res.malformed[0]
    assert res.session.received == 5  # frame 2's image was dropped, the others arrived
    assert res.final.error and "at least 12" in res.final.error  # too few to calibrate: said so, recording kept
    assert (tmp_path / "o" / "recording.igs.mha").exists()


def test_a_stream_without_the_named_transform_is_refused_clearly(tmp_path):
    server = Server(_fast_replay(14), port=0, speed=0, transform_name="ProbeToTracker")
    res, _ = _live(server, LiveSession(UnknownPlaneMode(), background=False), tmp_path / "o")
    assert res.error and "no TRANSFORM 'ProbeToReference'" in res.error and "TRANSFORM 'ProbeToTracker'" in res.error
    assert "--transform" in res.error
    assert (tmp_path / "o" / "live.json").exists() and len(res.session.records) == 0


def test_cli_serve_and_live(tmp_path, capsys):
    """``planecal serve`` in its own process on a free port, ``planecal live`` against it; then a
    second ``live`` against the closed port fails clearly (exit 2)."""
    from planecal.cli import main
    from planecal.io.plus import write_sequence

    rp = _fast_replay(16, seed=2)
    rec = write_sequence(tmp_path / "rec.igs.mha", rp.images, {"ProbeToReference": rp.poses}, timestamps=rp.timestamps)
    env = {**__import__("os").environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.Popen([sys.executable, "-m", "planecal", "serve", str(rec), "--port", "0", "--speed", "0",
                             "--accept-timeout", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        port = int(proc.stdout.readline())  # the port alone on stdout (issue 28)
        code = main(["live", "--port", str(port), "--plane", "unknown", "--out", str(tmp_path / "out"), "--every-frame",
                     "--timeout", "30"])
        proc.wait(timeout=60)
    finally:
        proc.kill()
    err = capsys.readouterr().err
    assert "the server announced the end of its stream" in err and "16 images received" in err
    assert code == 4 and (tmp_path / "out" / "recording.igs.mha").exists()  # end_of_replay
    assert "server closed" not in err
    assert main(["live", "--port", str(port), "--plane", "unknown", "--out", str(tmp_path / "out2")]) == 2
    assert "cannot connect to an OpenIGTLink server" in capsys.readouterr().err
