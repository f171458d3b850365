"""Temporal calibration: a known clock offset recovered from synthetic streams, the sign
convention, SO(3) pose interpolation, the real tracker-only PLUS buffer, the CLI and the dataset
path (poses interpolated at the corrected video times)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from planecal.errors import DatasetError
from planecal.geometry import invert_rigid
from planecal.io.plus import read_sequence, write_sequence
from planecal.io.plus_transforms import resolve_transform
from planecal.temporal import (
    PositionSignal,
    estimate_lag,
    split_half_lags,
    split_lags,
    temporal_calibration,
    tracker_position_signal,
)
from planecal.tracking.interpolate import interpolate_poses

# one worker runs this module, so that its module-scoped fixtures are built once
# the temporal calibrations of one recording segment the same frames: memoised for the module
pytestmark = [pytest.mark.xdist_group("temporal"), pytest.mark.usefixtures("memoised_segmentation")]

WATER = Path(__file__).resolve().parents[1] / "data" / "plus-water-tank"
TRACKER_FILE = WATER / "WaterTankBottomTranslationTrackerBuffer-trimmed.igs.mha"
VIDEO_FILE = WATER / "WaterTankBottomTranslationVideoBuffer.igs.mha"

SPACING_MM = 0.25  # synthetic depth pixel spacing
W, H = 256, 192


# --------------------------------------------------------------------------- synthetic streams
def _motion(t):
    """True probe state at true time t (s): height above the plane z (mm), tilt (rad), drift x, y.

    Two incommensurate frequencies so that the motion is not periodic (a periodic motion lets a
    sign-flipped signal half a period away fit as well)."""
    t = np.asarray(t, float)
    z = 30.0 + 8.0 * np.sin(2 * np.pi * 0.7 * t) + 3.0 * np.sin(2 * np.pi * 1.13 * t + 0.4)
    tilt = 0.05 * np.sin(2 * np.pi * 0.31 * t)
    x = 2.0 * np.sin(2 * np.pi * 0.17 * t)
    y = 1.0 * np.cos(2 * np.pi * 0.23 * t)
    return z, tilt, x, y


def _reference_from_probe(t):
    """(N, 4, 4) probe poses at true times t: tilted about x, translated; the plane is z = 0."""
    z, tilt, x, y = _motion(t)
    T = np.tile(np.eye(4), (np.size(t), 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(np.stack([tilt, 0.3 * tilt, np.zeros_like(tilt)], 1)).as_matrix()
    T[:, :3, 3] = np.stack([x, y, z], 1)
    return T


def _image(t, rng):
    """A B-mode-like frame at true time t: a bright line at the plane's depth, speckle around."""
    z, tilt, _, _ = _motion(t)
    img = rng.rayleigh(6.0, size=(H, W))
    u = np.arange(W) - 0.5 * (W - 1)
    depth = z / SPACING_MM + u * np.tan(tilt)  # 76..164 px
    v = np.arange(H)[:, None]
    img += 170.0 * np.exp(-0.5 * ((v - depth[None, :]) / 1.5) ** 2) * (np.abs(u) < 0.4 * W)[None, :]
    return np.clip(img, 0, 255).astype(np.uint8)


def _streams(lag_s, *, seed=0, duration=10.0, video_hz=12.0, tracker_hz=50.0, clock_epoch=100.0):
    """Video (images, stamps) and tracker (poses, stamps) of one motion; the tracker's stamps lag by lag_s.

    An event at true time s is stamped s by the video (plus a 2 ms jitter) and s + lag_s by
    the tracker (PLUS's convention for a positive tracker lag). Returns the video's stamps;
    the true frame times are ``arange(n) / video_hz``."""
    rng = np.random.default_rng(seed)
    n = int(duration * video_hz)
    t_true = np.arange(n) / video_hz
    images = np.stack([_image(t, rng) for t in t_true])
    tv = t_true + rng.normal(0, 0.002, n)  # stamp jitter
    s = np.arange(-1.5, duration + 1.5, 1.0 / tracker_hz)  # the tracker runs longer, as in PLUS buffers
    poses = _reference_from_probe(s)
    return images, tv + clock_epoch, poses, s + lag_s + clock_epoch


@pytest.fixture(scope="module")
def stream_files(tmp_path_factory):
    """PLUS files of the synthetic streams (lag +0.137 s): video (images only) and tracker
    (no images, ProbeToTracker + ReferenceToTracker, a few INVALID samples)."""
    lag = 0.137
    images, tv, poses, tt = _streams(lag)
    root = tmp_path_factory.mktemp("streams")
    video = write_sequence(root / "video.igs.mha", images, timestamps=tv)
    rng = np.random.default_rng(1)
    ref_to_tracker = np.eye(4)
    ref_to_tracker[:3, :3] = Rotation.from_rotvec([0.2, -0.4, 1.0]).as_matrix()
    ref_to_tracker[:3, 3] = [100.0, -20.0, 300.0]
    probe_to_tracker = ref_to_tracker @ poses
    valid = np.ones(len(tt), bool)
    valid[rng.choice(len(tt), 12, replace=False)] = False
    tracker = write_sequence(
        root / "tracker.igs.mha", np.zeros((len(tt), 0, 0), np.uint8),
        transforms={"ProbeToTracker": probe_to_tracker, "ReferenceToTracker": np.repeat(ref_to_tracker[None], len(tt), 0)},
        valid={"ProbeToTracker": valid}, timestamps=tt, image_valid=np.zeros(len(tt), bool))
    return {"video": video, "tracker": tracker, "lag": lag, "root": root, "poses": poses, "tt": tt, "tv": tv}


# --------------------------------------------------------------------------- recovery and sign
def test_known_offset_is_recovered_from_images_and_poses(stream_files):
    """Rendered frames + tracker poses with a 0.137 s lag: recovered within 1 ms.

    1 ms: the video stamps carry 2 ms of jitter, which averages down over 120 frames to
    ~0.2 ms (the line detector's sub-pixel noise adds far less); 1 ms is 5x that, and still
    catches a one-tracker-sample (20 ms) or a sign error."""
    v = read_sequence(stream_files["video"])
    t = read_sequence(stream_files["tracker"])
    est, how = temporal_calibration(v, t)
    assert how == "inv(ReferenceToTracker) @ ProbeToTracker"
    assert abs(est.tracker_lag_s - stream_files["lag"]) < 1e-3, est.tracker_lag_s
    assert abs(est.correlation) > 0.99
    assert est.lag_std_s < 1e-3
    assert est.video_dropped == [] and est.n_video_used == v.n_frames  # no outliers in clean frames
    # the direction found is the plane normal (z of the reference), the motion's main axis
    assert abs(est.tracker.direction[2]) > 0.95
    # the fitted scale is the synthetic depth sampling, 1 / 0.25 mm = 4 px/mm, within 5 %
    assert abs(est.scale - 1 / SPACING_MM) < 0.05 / SPACING_MM
    # the 12 INVALID tracker samples were dropped, and said so
    assert len(est.tracker_dropped) == 12 and all("status INVALID" in r for _, r in est.tracker_dropped)
    halves = split_half_lags(est.video, est.tracker)
    assert all(abs(h - stream_files["lag"]) < 2e-3 for h in halves)  # half the frames: sqrt(2) x the error
    assert split_lags(est.video, est.tracker, 2) == halves
    assert len(split_lags(est.video, est.tracker, 3)) == 3


def _signals(lag_s, seed=3):
    """Noise-free 1-D signals of the synthetic motion (no images): video depth in px, tracker in mm."""
    rng = np.random.default_rng(seed)
    tv = np.sort(rng.uniform(0, 15, 180))
    z, *_ = _motion(tv)
    video = PositionSignal(tv, -z / SPACING_MM + rng.normal(0, 0.3, tv.size), "px", np.arange(tv.size))
    s = np.arange(-1, 16, 0.02)
    poses = _reference_from_probe(s)
    tracker = tracker_position_signal(s + lag_s, poses)
    return video, tracker


@pytest.mark.parametrize("lag", [0.137, -0.08, 0.0])
def test_sign_convention_positive_when_tracker_lags(lag):
    """A tracker stamping events lag_s late gives tracker_lag_s = +lag_s (PLUS: video(t) matches
    tracker(t + lag)); a leading tracker a negative lag."""
    video, tracker = _signals(lag)
    est = estimate_lag(video, tracker)
    assert abs(est.tracker_lag_s - lag) < 1e-3
    # independent check of the convention: the misfit of video(t) vs tracker(t + lag) is smallest there
    x = lambda L: np.interp(video.times + L, tracker.times, tracker.values)
    misfit = lambda L: np.polyfit(x(L), video.values, 1, full=True)[1][0]
    assert misfit(est.tracker_lag_s) < misfit(est.tracker_lag_s - 0.02)
    assert misfit(est.tracker_lag_s) < misfit(est.tracker_lag_s + 0.02)


def _plus_style_lag(video, tracker, max_lag=0.5, resolution=0.001):
    """A second implementation, after vtkPlusTemporalCalibrationAlgo: the tracker resampled at
    the video times + offset, both normalised (mean 0, std 1), score -SSD; a coarse grid at the
    video frame period, then a 1 ms grid over +-3 periods; both signs of the tracker signal,
    the smaller |lag| adopted."""
    tv, yv = video.times, video.values
    norm = lambda x: (x - x.mean()) / x.std(ddof=1)
    period = (tv[-1] - tv[0]) / (tv.size - 1)
    best = []
    for sign in (1.0, -1.0):
        yt = sign * tracker.values
        score = lambda off, yt=yt: -np.sum((norm(yv) - norm(np.interp(tv + off, tracker.times, yt))) ** 2)
        coarse = np.arange(-max_lag, max_lag + 1e-9, period)
        c = coarse[np.argmax([score(o) for o in coarse])]
        fine = np.arange(c - 3 * period, c + 3 * period + 1e-9, resolution)
        best.append(fine[np.argmax([score(o) for o in fine])])
    return min(best, key=abs)


@pytest.mark.parametrize("lag", [0.137, -0.211])
def test_agrees_with_a_plus_style_implementation(lag):
    """Same signals, PLUS's alignment (normalised SSD, 1 ms grid): the lags agree within its 1 ms grid."""
    video, tracker = _signals(lag, seed=11)
    video = PositionSignal(video.times, -video.values, "px", video.indices)  # PLUS handles either sign
    assert abs(estimate_lag(video, tracker).tracker_lag_s - _plus_style_lag(video, tracker)) <= 1e-3


def test_given_direction_is_used():
    video, tracker = _signals(0.1)
    s = np.arange(-1, 16, 0.02)
    along_z = tracker_position_signal(s + 0.1, _reference_from_probe(s), direction=[0, 0, 2.0])
    np.testing.assert_allclose(along_z.direction, [0, 0, 1])
    assert abs(estimate_lag(video, along_z).tracker_lag_s - 0.1) < 1e-3
    with pytest.raises(ValueError, match="non-zero 3-vector"):
        tracker_position_signal(s, _reference_from_probe(s), direction=[0, 0, 0])


def test_outlier_frames_are_rejected_and_named():
    video, tracker = _signals(0.05)
    vals = video.values.copy()
    bad = [10, 50, 90]
    vals[bad] += 60.0  # a wrong line picked in three frames
    video = PositionSignal(video.times, vals, "px", video.indices)
    est = estimate_lag(video, tracker)
    assert abs(est.tracker_lag_s - 0.05) < 1e-3
    flagged = {i for i, r in est.video_dropped if "off the aligned tracker signal" in r}
    assert flagged == set(bad)


def test_refusals_edge_of_range_no_overlap_no_motion():
    from planecal.errors import CalibrationFailedError, InsufficientMeasurementsError

    video, tracker = _signals(0.3)
    with pytest.raises(CalibrationFailedError, match="edge of the searched range"):
        estimate_lag(video, tracker, max_lag_s=0.2)
    far = PositionSignal(tracker.times + 1000.0, tracker.values, "mm", tracker.indices)
    with pytest.raises(DatasetError, match="overlap in time by too little"):
        estimate_lag(video, far)
    rng = np.random.default_rng(0)
    noise = PositionSignal(video.times, rng.normal(0, 20, video.times.size), "px", video.indices)
    with pytest.raises(CalibrationFailedError, match="do not follow each other"):
        estimate_lag(noise, tracker)
    still = PositionSignal(tracker.times, 0.01 * tracker.values, "mm", tracker.indices)
    with pytest.raises(InsufficientMeasurementsError, match="move it up and down"):
        estimate_lag(video, still)


# --------------------------------------------------------------------------- SO(3) interpolation
def test_pose_interpolation_against_closed_form():
    rng = np.random.default_rng(5)
    n = 6
    t = np.cumsum(rng.uniform(0.01, 0.03, n))
    R = Rotation.random(n, random_state=7).as_matrix()
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = rng.normal(0, 50, (n, 3))
    q = np.concatenate([t, rng.uniform(t[0], t[-1], 20)])
    out, ok, why = interpolate_poses(t, T, q, max_gap_s=np.inf)
    assert ok.all() and why == [""] * q.size
    np.testing.assert_allclose(out[:n], T, atol=1e-12)  # samples reproduce themselves
    for k in range(n, q.size):
        j = np.searchsorted(t, q[k]) - 1
        w = (q[k] - t[j]) / (t[j + 1] - t[j])
        # geodesic: R_j exp(w log(R_j^T R_j+1)), translation linear
        rel = Rotation.from_matrix(R[j].T @ R[j + 1]).as_rotvec()
        Rw = R[j] @ Rotation.from_rotvec(w * rel).as_matrix()
        np.testing.assert_allclose(out[k, :3, :3], Rw, atol=1e-10)
        np.testing.assert_allclose(out[k, :3, 3], (1 - w) * T[j, :3, 3] + w * T[j + 1, :3, 3], atol=1e-9)
        np.testing.assert_allclose(out[k, 3], [0, 0, 0, 1])


def test_pose_interpolation_refuses_outside_gaps_and_bad_times():
    t = np.array([0.0, 0.02, 0.04, 0.5, 0.52])
    T = np.tile(np.eye(4), (5, 1, 1))
    out, ok, why = interpolate_poses(t, T, [-0.01, 0.03, 0.3, 0.6])
    assert ok.tolist() == [False, True, False, False]
    assert "outside the tracker's time range" in why[0] and "gap" in why[2] and "outside" in why[3]
    assert np.isnan(out[0]).all()
    with pytest.raises(ValueError, match="strictly increasing"):
        interpolate_poses([0.0, 0.0, 1.0], np.tile(np.eye(4), (3, 1, 1)), [0.5])


# --------------------------------------------------------------------------- the real buffers
def test_tracker_only_plus_file_reads():
    """The vendored tracker buffer: DimSize = 0 0 801, MET_OTHER, every ImageStatus INVALID."""
    header = TRACKER_FILE.read_bytes()[:2000].decode("ascii", "replace")
    assert "DimSize = 0 0 801" in header and "ElementType = MET_OTHER" in header
    seq = read_sequence(TRACKER_FILE)
    assert seq.n_frames == 801 and seq.images.shape == (801, 0, 0)
    assert not seq.image_valid.any()
    assert set(seq.transforms) == {"ProbeToTracker", "ReferenceToTracker", "StylusToTracker"}
    assert np.all(np.diff(seq.timestamps) > 0)
    # frame 0's ProbeToTracker, typed from the file's text
    np.testing.assert_allclose(seq.transforms["ProbeToTracker"][0, 0], [0.0087153, -0.161504, 0.986973, 194.556])
    T, ok, how, _ = resolve_transform(seq)
    assert how == "inv(ReferenceToTracker) @ ProbeToTracker" and ok.sum() == 801
    ref = invert_rigid(seq.transforms["ReferenceToTracker"][5]) @ seq.transforms["ProbeToTracker"][5]
    np.testing.assert_allclose(T[5], ref, atol=1e-9)


def test_video_buffer_with_three_letter_orientation_reads():
    """``UltrasoundImageOrientation = MFA`` (PLUS's 3-D code; the A is the frame axis) is MF."""
    seq = read_sequence(VIDEO_FILE)
    assert seq.images.shape == (201, 616, 820) and seq.orientation_in_file == "MFA"
    assert seq.transforms == {}


# --------------------------------------------------------------------------- CLI
def _cli(*argv):
    from planecal.cli import main

    return main(list(argv))


def test_cli_writes_lag_json_and_png(stream_files, tmp_path, capsys):
    out = tmp_path / "lag.json"
    assert _cli("temporal", str(stream_files["video"]), str(stream_files["tracker"]), "--out", str(out)) == 0
    doc = json.loads(out.read_text())
    assert abs(doc["tracker_lag_s"] - stream_files["lag"]) < 2e-3
    assert doc["transform"] == "inv(ReferenceToTracker) @ ProbeToTracker"
    assert doc["searched_range_s"] == [-0.5, 0.5]
    assert doc["samples"]["video_frames"] == read_sequence(stream_files["video"]).n_frames
    assert doc["samples"]["tracker_samples"] == len(stream_files["tt"])
    assert abs(doc["correlation"]) > 0.99 and len(doc["halves_lag_s"]) == 2 and len(doc["quarters_lag_s"]) == 4
    assert 0 < doc["quarters_std_error_s"] < 2e-3
    png = out.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_refuses_bad_inputs(stream_files, tmp_path, capsys):
    v, t = str(stream_files["video"]), str(stream_files["tracker"])
    out = str(tmp_path / "lag.json")
    assert _cli("temporal", t, t, "--out", out) == 2
    assert "no images" in capsys.readouterr().err
    assert _cli("temporal", v, t, "--transform", "NeedleToReference", "--out", out) == 2
    err = capsys.readouterr().err
    assert "NeedleToReference" in err and "ProbeToTracker" in err  # names the available ones
    # a tracker recorded an hour later: no common time
    seq = read_sequence(t)
    late = write_sequence(tmp_path / "late.igs.mha", seq.images, transforms=seq.transforms,
                          valid=seq.valid, timestamps=seq.timestamps + 3600.0, image_valid=seq.image_valid)
    assert _cli("temporal", v, str(late), "--out", out) == 2
    assert "overlap" in capsys.readouterr().err
    assert not Path(out).exists()


# --------------------------------------------------------------------------- dataset path
def _tracker_dataset(root: Path, files, lag):
    doc = {
        "format_version": 1,
        "name": "streams",
        "tracking": "tracker",
        "ultrasound": {"image_size": [W, H], "nominal_spacing_mm": [0.25, 0.25], "depth_mm": 48},
        "speed_of_sound_m_s": {"scanner": 1540, "calibration_medium": 1540},
        "phantoms": {"floor": {"pose": np.eye(4).tolist(), "planes": [[0, 0, 1, 0]]}},
        "sequences": {"tank": {"phantom": "floor", "plus": {
            "file": files["video"].name, "tracker": files["tracker"].name, "transform": "ProbeToReference",
            "tracker_lag_s": lag}}},
    }
    root.mkdir(parents=True, exist_ok=True)
    for k in ("video", "tracker"):
        (root / files[k].name).write_bytes(files[k].read_bytes())
    (root / "dataset.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return root


def test_dataset_poses_interpolated_at_corrected_times(stream_files, tmp_path):
    from planecal.tracking import track_dataset

    lag = stream_files["lag"]
    root = _tracker_dataset(tmp_path / "ds", stream_files, lag)
    res = track_dataset(root)
    seq = res.sequences["tank"]
    assert seq.tracker_lag_s == pytest.approx(lag)
    tv = stream_files["tv"] - 100.0  # the video's stamps: with the true lag, the tracker's pose there
    truth = _reference_from_probe(tv)
    # linear interpolation error <= max|acceleration| * gap^2 / 8, with the longest gap between
    # valid tracker samples (INVALID ones are left out) and |a| <= 8 w1^2 + 3 w2^2 + 2 w3^2 + w4^2
    tk = read_sequence(stream_files["tracker"])
    gap = np.diff(tk.timestamps[tk.valid["ProbeToTracker"]]).max()
    acc = 8 * (2 * np.pi * 0.7) ** 2 + 3 * (2 * np.pi * 1.13) ** 2 + 2 * (2 * np.pi * 0.17) ** 2 + (2 * np.pi * 0.23) ** 2
    bound = acc * gap**2 / 8 + 1e-6
    for f in seq.frames:
        assert np.linalg.norm(f.camera_from_marker[:3, 3] - truth[f.id, :3, 3]) <= bound
        ang = Rotation.from_matrix(f.camera_from_marker[:3, :3].T @ truth[f.id, :3, :3]).magnitude()
        assert np.degrees(ang) < 0.01
    # the marker-frame plane is the floor seen from the probe: its distance is the probe height
    f = seq.frames[0]
    # (plane z = 0 in the reference: in the marker frame d = n . t = z)
    assert f.planes_marker[0][3] == pytest.approx(truth[f.id, 2, 3], abs=bound)
    # the synthetic tracker covers the video with 1.5 s to spare: with a 2 s lag frames fall out
    root2 = _tracker_dataset(tmp_path / "ds2", stream_files, 2.0)
    seq2 = track_dataset(root2).sequences["tank"]
    assert seq2.dropped and all("outside the tracker's time range" in r for _, r in seq2.dropped)
    assert len(seq2.frames) + len(seq2.dropped) == len(tv)


def test_dataset_lag_estimated_from_the_recording(stream_files, tmp_path):
    from planecal.tracking import track_dataset

    root = _tracker_dataset(tmp_path / "est", stream_files, "estimate")
    seq = track_dataset(root).sequences["tank"]
    assert abs(seq.tracker_lag_s - stream_files["lag"]) < 2e-3
    assert json.loads(json.dumps(seq.to_dict()))["tracker_lag_s"] == pytest.approx(seq.tracker_lag_s)


def test_loader_reads_and_refuses_the_stream_fields(stream_files, tmp_path):
    from planecal.dataset import load

    root = _tracker_dataset(tmp_path / "ok", stream_files, -0.25)
    src = load(root).sequences["tank"].plus
    assert src.tracker == root / "tracker.igs.mha" and src.tracker_lag_s == -0.25
    assert load(_tracker_dataset(tmp_path / "est", stream_files, "estimate")).sequences["tank"].plus.tracker_lag_s == "estimate"
    bad = _tracker_dataset(tmp_path / "bad", stream_files, "soon")
    with pytest.raises(DatasetError, match="tracker_lag_s"):
        load(bad)
    gone = _tracker_dataset(tmp_path / "gone", stream_files, 0.0)
    (gone / "tracker.igs.mha").unlink()
    with pytest.raises(DatasetError, match=r"sequences\.tank\.plus\.tracker: file not found"):
        load(gone)
