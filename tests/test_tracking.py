"""planecal.tracking against independent truth.

Truth comes from (1) boards rendered here with known poses through a pinhole + distortion
model (exact ray casting of the board plane, 4x4 supersampling, optical blur, noise), and (2)
the simulator's ground_truth.yaml (the shared ``tiny_session`` fixture).

Bounds, from the physics of the renders: a corner is located to ~0.03-0.05 px (measured on
renders: SB + cornerSubPix 0.036 px mean). For a board of N = 30 corners spanning L ~ 150 px
at distance Z, the in-plane translation error is ~ sigma * Z / f / sqrt(N) ~ 0.003 mm and the
out-of-plane angle ~ sigma / L / sqrt(N) ~ 0.003 deg; depth and tilt are ~10x worse. The
bounds (0.2 deg, 0.5 mm) leave a factor > 10 for strong tilts and the distortion model.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import logging
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy.ndimage import map_coordinates
from scipy.spatial.transform import Rotation

from planecal.dataset import Board, load, load_ground_truth
from planecal.errors import DatasetError, InsufficientMeasurementsError
from planecal.geometry import invert_rigid, make_transform, rotation_angle_deg, transform_planes
from planecal.simulate.camera_render import undistort_to_convergence
from planecal.tracking import (
    Intrinsics,
    TrackingResult,
    calibrate_intrinsics,
    canonical_order,
    detect_board,
    estimate_pose,
    track_dataset,
)

# one worker runs this module, so that its module-scoped fixtures are built once
pytestmark = pytest.mark.xdist_group("tracking")

SIZE = (640, 480)
K = np.array([[800.0, 0.0, 322.0], [0.0, 805.0, 236.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.12, 0.07, 0.0006, -0.0004, 0.0])
INTR = Intrinsics(K, DIST)
PROBE = Board(5, 6, 8.0)
FLOOR = Board(7, 8, 12.0)


# --------------------------------------------------------------------------- rendering
@functools.lru_cache(maxsize=2)
def _ideal_samples(size, ss, step=8):
    """Undistorted normalised coordinates (x, y) of ss x ss samples per pixel of the camera
    (K, DIST), each (h*ss * w*ss,): exact on a coarse grid, bicubic in between (< 0.01 px)."""
    w, h = size
    gu = np.arange(-4 * step, w + 5 * step, step, dtype=float)
    gv = np.arange(-4 * step, h + 5 * step, step, dtype=float)
    U, V = np.meshgrid(gu, gv)
    und = undistort_to_convergence(np.stack([U, V], -1).reshape(-1, 1, 2), K, DIST, max_iter=50, eps=1e-12)
    und = und.reshape(len(gv), len(gu), 2)
    off = (np.arange(ss) + 0.5) / ss - 0.5
    V, U = np.meshgrid((np.arange(h)[:, None] + off).ravel(), (np.arange(w)[:, None] + off).ravel(), indexing="ij")
    cu, cv_ = (U.ravel() - gu[0]) / step, (V.ravel() - gv[0]) / step
    return (map_coordinates(und[..., 0], [cv_, cu], order=3), map_coordinates(und[..., 1], [cv_, cu], order=3))


def render_board(board, camera_from_marker, *, ss=4, blur=0.7, noise=2.0, rng=None):
    """uint8 (480, 640) image of a printed board (one-square white margin) on grey, seen by
    the camera (K, DIST).

    Board squares: square (p, q) covers x in [(q-1)s, qs), y in [(p-1)s, ps) of the marker
    frame, black iff p + q is even, so the outer square diagonally beside the origin is black.
    """
    w, h = SIZE
    s = board.square_mm
    R, t = camera_from_marker[:3, :3], camera_from_marker[:3, 3]
    x, y = _ideal_samples(SIZE, ss)
    q = np.linalg.inv(np.column_stack([R[:, 0], R[:, 1], t])) @ np.vstack([x, y, np.ones_like(x)])
    bx, by = q[0] / q[2], q[1] / q[2]
    qi, pi = np.floor(bx / s).astype(int) + 1, np.floor(by / s).astype(int) + 1
    on_sq = (qi >= 0) & (qi <= board.columns) & (pi >= 0) & (pi <= board.rows)
    paper = (bx >= -2 * s) & (bx <= (board.columns + 1) * s) & (by >= -2 * s) & (by <= (board.rows + 1) * s)
    val = np.full(bx.shape, 110.0)
    val[paper] = 235.0
    val[on_sq & ((pi + qi) % 2 == 0)] = 25.0
    val[q[2] <= 0] = 110.0
    img = val.reshape(h, ss, w, ss).mean(axis=(1, 3))
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise > 0:
        img = img + (rng if rng is not None else np.random.default_rng(0)).normal(0.0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def board_pose(board, distance, rx, ry, rz, shift=(0.0, 0.0)):
    """camera_from_marker with the board centre at (shift, distance), Euler xyz angles in deg."""
    s = board.square_mm
    centre = np.array([(board.columns - 1) * s / 2, (board.rows - 1) * s / 2, 0.0])
    R = Rotation.from_euler("xyz", [rx, ry, rz], degrees=True).as_matrix()
    return make_transform(R, np.array([shift[0], shift[1], distance]) - R @ centre)


def true_corners(board, T):
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    p, _ = cv2.projectPoints(board.object_points(), rvec, T[:3, 3].copy(), K, DIST)
    return p.reshape(-1, 2)


def pose_errors(T_est, T_true):
    return float(rotation_angle_deg(T_est[:3, :3], T_true[:3, :3])), float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))


# --------------------------------------------------------------------------- detection
@pytest.mark.parametrize("board", [Board(5, 6, 8.0), Board(6, 5, 8.0)], ids=["5x6", "6x5"])
@pytest.mark.parametrize("rz", [0, 90, 180, 270])
def test_corner_order_canonical_under_in_plane_rotation(board, rz):
    # A wrong order (reversed or mirrored) puts corners >= one square (~25 px) away.
    T = board_pose(board, 260.0, 18.0, -12.0, rz + 7.0)
    corners = detect_board(render_board(board, T), board)
    assert corners is not None
    err = np.linalg.norm(corners - true_corners(board, T), axis=1)
    assert err.max() < 0.3, err.max()
    assert np.mean(err) < 0.1


def test_canonical_order_fixes_every_opencv_ordering():
    board = PROBE
    T = board_pose(board, 250.0, 10.0, 20.0, 30.0)
    img = render_board(board, T)
    truth = true_corners(board, T)
    grid = truth.reshape(board.rows, board.columns, 2)
    for g in (grid, grid[::-1, ::-1], grid[:, ::-1], grid[::-1, :]):
        out, reason = canonical_order(img, g.reshape(-1, 2), board)
        assert reason == ""
        np.testing.assert_allclose(out, truth)


def test_canonical_order_refuses_a_board_without_contrast():
    flat = np.full((480, 640), 128, np.uint8)
    out, reason = canonical_order(flat, true_corners(PROBE, board_pose(PROBE, 250.0, 0, 0, 0)), PROBE)
    assert out is None and "colours" in reason


def test_detect_board_none_without_board_and_rejects_ambiguous_board():
    rng = np.random.default_rng(1)
    assert detect_board(rng.integers(0, 255, (480, 640)).astype(np.uint8), PROBE) is None
    with pytest.raises(ValueError, match="even"):
        detect_board(np.zeros((48, 64), np.uint8), Board(5, 5, 8.0))


def test_pose_accuracy_on_clean_renders():
    rng = np.random.default_rng(2)
    for k in range(4):
        T = board_pose(PROBE, rng.uniform(220, 380), rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(0, 360),
                       rng.uniform(-25, 25, 2))
        corners = detect_board(render_board(PROBE, T, blur=rng.uniform(0.5, 1.0), rng=rng), PROBE)
        pose = estimate_pose(corners, PROBE, INTR)
        rot, trans = pose_errors(pose.camera_from_marker, T)
        assert pose.n_points == 30
        assert pose.rms_px < 0.2, pose.rms_px
        assert rot < 0.2 and trans < 0.5, (k, rot, trans)


def test_estimate_pose_checks_its_input():
    with pytest.raises(ValueError, match="corners"):
        estimate_pose(np.zeros((7, 2)), PROBE, INTR)


@pytest.fixture(scope="module")
def intrinsics_views():
    """10 renders of a 6x9 board (15 mm squares) at varied poses, with the true K, dist."""
    board = Board(6, 9, 15.0)
    rng = np.random.default_rng(3)
    imgs = []
    for _ in range(10):
        T = board_pose(board, rng.uniform(320, 460), rng.uniform(-35, 35), rng.uniform(-35, 35), rng.uniform(-25, 25),
                       rng.uniform(-40, 40, 2))
        imgs.append(render_board(board, T, rng=rng))
    return board, imgs


def test_intrinsics_recovered_and_bad_views_dropped(intrinsics_views, tmp_path):
    board, imgs = intrinsics_views
    corrupt = tmp_path / "corrupt.png"
    corrupt.write_bytes(b"\x89PNG not really")
    blank = np.full((480, 640), 120, np.uint8)
    items = list(imgs[:5]) + [blank] + list(imgs[5:]) + [corrupt]
    intr = calibrate_intrinsics(items, board, workers=2)
    # 10 views x 54 corners at ~0.04 px: calibrateCameraExtended gives std(fx) ~ 0.3 px here;
    # bounds: 0.5 % on focal lengths, 3 px on the principal point.
    fx, fy, cx, cy = intr.matrix[0, 0], intr.matrix[1, 1], intr.matrix[0, 2], intr.matrix[1, 2]
    assert abs(fx / K[0, 0] - 1) < 0.005 and abs(fy / K[1, 1] - 1) < 0.005, (fx, fy)
    assert abs(cx - K[0, 2]) < 3.0 and abs(cy - K[1, 2]) < 3.0, (cx, cy)
    assert abs(intr.distortion[0] - DIST[0]) < 0.02
    assert intr.rms_px < 0.15
    assert intr.used == [k for k in range(12) if k not in (5, 11)]
    reasons = dict(intr.dropped)
    assert set(reasons) == {5, 11}
    assert "not found" in reasons[5] and "not a readable image" in reasons[11]
    assert Intrinsics.from_dict(json.loads(json.dumps(intr.to_dict()))).matrix.tolist() == intr.matrix.tolist()


def test_intrinsics_need_three_views():
    blank = np.full((480, 640), 120, np.uint8)
    with pytest.raises(InsufficientMeasurementsError, match="need >= 3"):
        calibrate_intrinsics([blank] * 3, PROBE)


# --------------------------------------------------------------------------- datasets
PLANE = [0.0, 0.0, 1.0, -5.0]
WIRES = [{"id": "A", "point": [0.0, 10.0, 30.0], "direction": [1.0, 0.0, 0.0]},
         {"id": "B", "point": [0.0, 20.0, 40.0], "direction": [1.0, 0.0, 0.0]}]
T_FLOOR = board_pose(FLOOR, 420.0, 25.0, 5.0, 3.0)
T_WIRES = make_transform(Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix(), [5.0, -20.0, 600.0])
T_PROBE = [board_pose(PROBE, 300.0 + 20 * k, 15.0 - 10 * k, 20.0 * k - 15, 40.0 * k, (10.0 * k - 15, 5.0)) for k in range(4)]


@functools.cache
def _probe_image(k):
    return render_board(PROBE, T_PROBE[k], rng=np.random.default_rng(10 + k))


@functools.lru_cache(maxsize=1)
def _floor_image():
    return render_board(FLOOR, T_FLOOR, rng=np.random.default_rng(9))


def _write(path, img):
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)
    return path.name


def make_camera_dataset(root, *, probe_frames=("ok", "ok", "blank", "corrupt"), floor_image="ok", calibration=None):
    """A dataset folder: given intrinsics (or ``calibration`` = (board, images)), a floor plane
    phantom seen in ``camera/floor.png``, a wire phantom with a given pose, sequence ``seq``
    with one frame per entry of ``probe_frames`` and two validation frames."""
    us = np.zeros((48, 64), np.uint8)
    _write(root / "us" / "0.png", us)
    img = _floor_image() if floor_image == "ok" else np.full((480, 640), 120, np.uint8)
    _write(root / "camera" / "floor.png", img)
    frames = []
    for k, kind in enumerate(probe_frames):
        p = root / "camera" / f"p{k}.png"
        if kind == "ok":
            _write(p, _probe_image(k % 4))
        elif kind == "blank":
            _write(p, np.full((480, 640), 120, np.uint8))
        else:
            p.write_bytes(b"\x89PNG\r\n\x1a\n truncated")
        frames.append({"id": k, "ultrasound": "us/0.png", "camera": f"camera/p{k}.png"})
    for k in range(2):
        _write(root / "camera" / f"v{k}.png", _probe_image(k + 1))
    doc = {
        "format_version": 1,
        "tracking": "camera",
        "camera": {"image_size": list(SIZE)},
        "markers": {"probe": {"rows": 5, "columns": 6, "square_mm": 8.0},
                    "floor": {"rows": 7, "columns": 8, "square_mm": 12.0}},
        "ultrasound": {"image_size": [64, 48], "nominal_spacing_mm": [0.3, 0.3], "depth_mm": 100},
        "speed_of_sound_m_s": {"scanner": 1540, "calibration_medium": 1482, "validation_medium": 1527},
        "phantoms": {"floor": {"marker": "floor", "pose_image": "camera/floor.png", "planes": [PLANE]},
                     "wires": {"pose": T_WIRES.tolist(), "wires": WIRES}},
        "sequences": {"seq": {"phantom": "floor", "frames": frames}},
        "validation": {"phantom": "wires", "frames": [
            {"id": k, "ultrasound": "us/0.png", "camera": f"camera/v{k}.png"} for k in range(2)]},
    }
    if calibration is None:
        doc["camera"]["intrinsics"] = {"matrix": K.tolist(), "distortion": DIST.tolist()}
    else:
        board, imgs = calibration
        names = [f"camera/intr/{k:02d}.png" for k in range(len(imgs))]
        for n, im in zip(names, imgs):
            _write(root / n, im)
        doc["camera"]["calibration"] = {"board": {"rows": board.rows, "columns": board.columns,
                                                  "square_mm": board.square_mm}, "images": names}
    (root / "dataset.yaml").write_text(yaml.safe_dump(doc), encoding="utf-8")
    return root


def test_track_camera_dataset_drops_with_reasons_and_maps_planes(tmp_path):
    ds = load(make_camera_dataset(tmp_path))
    calls = []
    res = track_dataset(ds, progress=lambda done, total, msg: calls.append((done, total)))
    assert calls and calls[-1][0] == calls[-1][1] == 6
    seq = res.sequences["seq"]
    assert seq.ids == [0, 1]
    reasons = dict(seq.dropped)
    assert set(reasons) == {2, 3}
    assert "not found" in reasons[2] and "p2.png" in reasons[2]
    assert "corrupt image" in reasons[3] and "p3.png" in reasons[3]  # found by the loader
    ph = res.phantoms["floor"]
    assert ph.source == "pose_image" and ph.rms_px < 0.2
    rot, trans = pose_errors(ph.camera_from_phantom, T_FLOOR)
    assert rot < 0.2 and trans < 0.5
    assert res.phantoms["wires"].source == "given"
    for f in seq.frames:
        rot, trans = pose_errors(f.camera_from_marker, T_PROBE[f.id])
        assert rot < 0.2 and trans < 0.5 and f.rms_px < 0.2
        # marker-frame plane against the one from the true poses (plane_a = inv(a_from_b).T plane_b)
        truth = np.linalg.inv(invert_rigid(T_PROBE[f.id]) @ T_FLOOR).T @ np.array(PLANE)
        est = f.planes_marker[0]
        assert np.degrees(np.arccos(np.clip(est[:3] @ truth[:3], -1, 1))) < 0.3
        assert abs(est[3] - truth[3]) < 1.0
        np.testing.assert_allclose(
            est, transform_planes(invert_rigid(f.camera_from_marker) @ ph.camera_from_phantom, PLANE), atol=1e-9)
    v = res.validation
    assert v.ids == [0, 1] and v.wire_ids == ["A", "B"]
    f = v.frames[0]
    M = invert_rigid(f.camera_from_marker) @ T_WIRES
    np.testing.assert_allclose(f.wires_marker[0, 0], M[:3, :3] @ WIRES[0]["point"] + M[:3, 3], atol=1e-9)
    np.testing.assert_allclose(f.wires_marker[0, 1], M[:3, :3] @ WIRES[0]["direction"], atol=1e-9)
    # JSON round trip
    back = TrackingResult.load(res.save(tmp_path / "out" / "tracking.json"))
    assert back.to_dict() == json.loads(json.dumps(res.to_dict()))
    np.testing.assert_allclose(back.sequences["seq"].planes_marker, seq.planes_marker)
    assert back.sequences["seq"].dropped == seq.dropped
    assert ("seq", 2, reasons[2]) in back.dropped


def test_track_dataset_with_computed_intrinsics(tmp_path, intrinsics_views):
    ds = load(make_camera_dataset(tmp_path, probe_frames=("ok", "ok"), calibration=intrinsics_views))
    res = track_dataset(ds, workers=2)
    assert res.intrinsics.rms_px < 0.15 and len(res.intrinsics.used) == 10
    for f in res.sequences["seq"].frames:
        rot, trans = pose_errors(f.camera_from_marker, T_PROBE[f.id])
        assert rot < 0.2 and trans < 1.0, (rot, trans)


def test_board_never_found_is_a_clear_error(tmp_path):
    ds = load(make_camera_dataset(tmp_path, probe_frames=("blank", "blank")))
    with pytest.raises(DatasetError, match=r"sequences\.seq.*markers\.probe rows/columns"):
        track_dataset(ds)


def test_phantom_marker_not_found_names_the_file(tmp_path):
    ds = load(make_camera_dataset(tmp_path, probe_frames=("ok",), floor_image="blank"))
    with pytest.raises(DatasetError, match=r"floor\.png.*not found.*markers\.floor rows/columns"):
        track_dataset(ds)


def test_rms_threshold_drops_and_explains(tmp_path):
    ds = load(make_camera_dataset(tmp_path, probe_frames=("ok",)))
    with pytest.raises(DatasetError, match="reproject"):
        track_dataset(ds, max_rms_px=1e-4)


def _tracker_doc(root, seq):
    us = np.zeros((48, 64), np.uint8)
    _write(root / "us" / "0.png", us)
    return {
        "format_version": 1,
        "tracking": "tracker",
        "ultrasound": {"image_size": [64, 48], "nominal_spacing_mm": [0.3, 0.3], "depth_mm": 100},
        "speed_of_sound_m_s": {"scanner": 1540, "calibration_medium": 1482},
        "phantoms": {"floor": {"pose": T_FLOOR.tolist(), "planes": [PLANE]}},
        "sequences": {"seq": seq},
    }


def test_tracker_mode_with_given_poses(tmp_path, caplog):
    frames = [{"id": k, "ultrasound": "us/0.png", "pose": T_PROBE[k].tolist()} for k in range(3)]
    doc = _tracker_doc(tmp_path, {"phantom": "floor", "frames": frames})
    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump(doc), encoding="utf-8")
    log = logging.getLogger("test.progress")
    with caplog.at_level(logging.INFO, logger="test.progress"):
        res = track_dataset(tmp_path, progress=log.info)  # a logger's method is a valid progress
    assert [r.getMessage() for r in caplog.records if r.name == "test.progress"][-1] == "seq: reading poses: 3/3"
    assert res.tracking == "tracker" and res.intrinsics is None
    seq = res.sequences["seq"]
    assert seq.ids == [0, 1, 2] and seq.dropped == []
    for f in seq.frames:
        assert f.rms_px is None
        np.testing.assert_allclose(f.camera_from_marker, T_PROBE[f.id], atol=1e-9)
        truth = np.linalg.inv(invert_rigid(T_PROBE[f.id]) @ T_FLOOR).T @ np.array(PLANE)
        np.testing.assert_allclose(f.planes_marker[0], truth, atol=1e-9)
    assert TrackingResult.from_dict(json.loads(json.dumps(res.to_dict()))).sequences["seq"].ids == [0, 1, 2]


def test_tracker_mode_plus_sequence_drops_invalid_frames(tmp_path):
    from planecal.io.plus import write_sequence

    F = 5
    T = np.array([T_PROBE[k % 4] for k in range(F)])
    T[3, :3, :3] *= 1.5  # a scaled (non-rigid) transform is not a marker pose
    valid = np.array([True, False, True, True, False])
    write_sequence(tmp_path / "rec.igs.mha", np.zeros((F, 48, 64), np.uint8), {"ProbeToReference": T},
                   {"ProbeToReference": valid})
    doc = _tracker_doc(tmp_path, {"phantom": "floor", "plus": {"file": "rec.igs.mha", "transform": "ProbeToReference",
                                                               "frames": "all"}})
    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump(doc), encoding="utf-8")
    res = track_dataset(tmp_path)
    seq = res.sequences["seq"]
    assert seq.ids == [0, 2]
    reasons = dict(seq.dropped)
    assert sorted(reasons) == [1, 3, 4]
    assert all("ProbeToReference" in reasons[i] and "INVALID" in reasons[i].upper() for i in (1, 4))
    assert "pose unusable" in reasons[3] and "not a rotation" in reasons[3]
    assert [f.plus_index for f in seq.frames] == [0, 2] and seq.plus_file == "rec.igs.mha"
    np.testing.assert_allclose(seq.frames[1].camera_from_marker, T[2])
    # a wrong transform name is a clear error
    doc["sequences"]["seq"]["plus"]["transform"] = "StylusToReference"
    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump(doc), encoding="utf-8")
    with pytest.raises(DatasetError, match="StylusToReference.*available: ProbeToReference"):
        track_dataset(tmp_path)


# --------------------------------------------------------------------------- simulated session
@pytest.fixture(scope="module")
def tiny_tracked(tiny_session):
    return track_dataset(tiny_session, workers=2), load_ground_truth(tiny_session)


def test_simulated_session_marker_poses(tiny_tracked):
    """Probe marker poses against the simulator's truth.

    The simulated camera (f = 1860 px, ~800 mm away, 0.8 px blur, shot/read noise, 6
    intrinsics views) puts the 5x6 probe board (10 mm squares) at ~23 px per square. Corner
    noise ~0.03 px gives ~0.02 deg / ~0.04 mm; the intrinsics from 6 views add a focal error of
    ~1e-4-3e-4 relative, i.e. ~0.1-0.25 mm along the line of sight at 800 mm. Bounds: rotation
    median < 0.1 deg, 95th percentile < 0.25 deg; translation median < 0.5 mm, 95th < 1 mm.
    """
    res, gt = tiny_tracked
    rot, trans = [], []
    for key, st in list(res.sequences.items()) + [("validation", res.validation)]:
        truth = gt["validation"] if key == "validation" else gt["sequences"][key]
        T = {f["id"]: np.array(f["camera_from_marker"]) for f in truth["frames"]}
        assert st.dropped == []
        for f in st.frames:
            r, t = pose_errors(f.camera_from_marker, T[f.id])
            rot.append(r)
            trans.append(t)
    rot, trans = np.array(rot), np.array(trans)
    assert np.median(rot) < 0.1 and np.percentile(rot, 95) < 0.25, rot
    assert np.median(trans) < 0.5 and np.percentile(trans, 95) < 1.0, trans
    for name, ph in res.phantoms.items():
        r, t = pose_errors(ph.camera_from_phantom, np.array(gt["phantoms"][name]["camera_from_phantom"]))
        assert r < 0.1 and t < 1.0, (name, r, t)


def test_simulated_session_intrinsics(tiny_tracked):
    """6 views of the 7x10 board: fx, fy within 0.2 %, principal point within 3 px."""
    res, gt = tiny_tracked
    Kt = np.array(gt["camera"]["matrix"])
    Ke = res.intrinsics.matrix
    assert abs(Ke[0, 0] / Kt[0, 0] - 1) < 0.002 and abs(Ke[1, 1] / Kt[1, 1] - 1) < 0.002
    assert np.abs(Ke[:2, 2] - Kt[:2, 2]).max() < 3.0
    assert res.intrinsics.rms_px < 0.2


def test_simulated_session_planes_in_marker_frame(tiny_tracked, tiny_session):
    """The floor plane in the marker frame against the truth: the error that tracking alone
    puts into the calibration's input, < 0.2 deg and < 0.5 mm."""
    res, gt = tiny_tracked
    ds = load(tiny_session)
    seq = res.sequences["single_plane"]
    T_ph = np.array(gt["phantoms"][seq.phantom]["camera_from_phantom"])
    T = {f["id"]: np.array(f["camera_from_marker"]) for f in gt["sequences"]["single_plane"]["frames"]}
    for f in seq.frames:
        truth = transform_planes(invert_rigid(T[f.id]) @ T_ph, ds.phantoms[seq.phantom].planes)
        ang = np.degrees(np.arccos(np.clip(np.sum(truth[:, :3] * f.planes_marker[:, :3], 1), -1, 1)))
        assert ang.max() < 0.2 and np.abs(truth[:, 3] - f.planes_marker[:, 3]).max() < 0.5


def test_measurement_report_on_the_simulated_session(tiny_tracked, tiny_session, tmp_path):
    res, _ = tiny_tracked
    path = Path(__file__).resolve().parents[1] / "tools" / "measurement_report.py"
    spec = importlib.util.spec_from_file_location("measurement_report", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "report.md"
    fig = mod.main(tiny_session, out, tracking=res.save(tmp_path / "tracking.json"))
    text = out.read_text()
    assert "Probe marker poses" in text and "Wire centres" in text
    seq = fig["tracking"]["sequences"]["single_plane"]
    assert seq["rotation_deg"]["median"] < 0.1 and seq["line_error_px"]["n"] > 0
    assert fig["wires"]["wrong"] == 0 and fig["wires"]["matched"] >= 0.9 * fig["wires"]["present"]


def test_large_images_are_searched_at_half_size_with_the_full_size_corners(tiny_session, monkeypatch):
    """On the simulated 1384 x 1032 camera frames the board is found on the half-size image
    (no full-size search), and its corners refined on the full image are the full-size search's
    (within 0.02 px; measured: 0.009 px at most) and the truth's (0.25 px). Switch: with the
    half-size search finding nothing, every board is still found, by the full-size search."""
    from planecal.bench.tracking import truth_corners
    from planecal.tracking import board as board_module
    from planecal.tracking.board import find_board

    ds, gt = load(tiny_session), load_ground_truth(tiny_session)
    probe = ds.markers["probe"]
    searched = []
    real_search = cv2.findChessboardCornersSB

    def spy(image, size, flags=0):
        searched.append(image.shape)
        if blind_half_size and image.shape[0] < ds.camera.image_size[1]:
            return False, None
        return real_search(image, size, flags=flags)

    monkeypatch.setattr(cv2, "findChessboardCornersSB", spy)
    coarse_min_side = board_module.COARSE_MIN_SIDE_PX
    truth_of = {(k, f["id"]): f for k in ("single_plane", "multi_plane") for f in gt["sequences"][k]["frames"]}
    frames = [(f, truth_of[k, f.id]) for k in ("single_plane", "multi_plane") for f in ds.sequences[k].frames[:2]]
    for frame, truth in frames:
        image = cv2.imread(str(frame.camera), cv2.IMREAD_GRAYSCALE)
        blind_half_size, searched[:] = False, []
        coarse, why = find_board(image, probe)
        assert coarse is not None, why
        assert searched == [(image.shape[0] // 2, image.shape[1] // 2)], searched
        monkeypatch.setattr(board_module, "COARSE_MIN_SIDE_PX", 10**6)
        full, _ = find_board(image, probe)
        monkeypatch.setattr(board_module, "COARSE_MIN_SIDE_PX", coarse_min_side)
        assert np.abs(coarse - full).max() < 0.02, np.abs(coarse - full).max()
        assert np.linalg.norm(coarse - truth_corners(gt, truth["camera_from_marker"], probe), axis=1).max() < 0.25
        blind_half_size, searched[:] = True, []
        fallback, why = find_board(image, probe)
        assert fallback is not None and np.abs(fallback - full).max() < 1e-9, why
        assert searched[-1] == image.shape, searched
