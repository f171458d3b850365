"""The simulated session as a dataset: determinism, format, atomic writing, camera truth."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from conftest import TINY_CONFIG, TINY_SEED

from planecal import dataset as pds
from planecal.cli import main as cli_main
from planecal.errors import DatasetError
from planecal.geometry import invert_rigid, rotation_angle_deg, transform_planes
from planecal.simulate import Session, simulate_session
from planecal.simulate.config import load_config

# for what does not look at the images (determinism, atomic writing): few frames, and the camera
# at a quarter of its pixels (the same field of view), which is most of a session's time
MICRO = {"session": {"n_intrinsics_images": 3, "n_single_plane": 2, "n_multi_plane": 1, "n_validation": 1, "workers": 1},
         "camera": {"image_size": [346, 258], "pixel_um": 25.8}}


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


# --------------------------------------------------------------------------- determinism
def test_same_seed_is_byte_identical_and_independent_of_workers(tiny_session, tmp_path):
    cfg = {**TINY_CONFIG, "session": {**TINY_CONFIG["session"], "workers": 1}}
    again = simulate_session(tmp_path / "sim_tiny", seed=TINY_SEED, config=cfg)
    a, b = _digest(tiny_session), _digest(again)
    assert a.keys() == b.keys()
    assert a == b


def test_other_seed_gives_another_session(tmp_path):
    a = _digest(simulate_session(tmp_path / "a", seed=1, config=MICRO))
    b = _digest(simulate_session(tmp_path / "b", seed=2, config=MICRO))
    assert a.keys() == b.keys()
    differing = [k for k in a if a[k] != b[k]]
    assert "ground_truth.yaml" in differing
    assert sum(k.startswith("us/") for k in differing) == sum(k.startswith("us/") for k in a)
    assert sum(k.startswith("camera/") for k in differing) == sum(k.startswith("camera/") for k in a)


# --------------------------------------------------------------------------- format / writing
def test_tiny_session_loads_as_a_dataset(tiny_session):
    ds = pds.load(tiny_session)
    assert ds.tracking == "camera" and ds.name == "sim_tiny"
    assert len(ds.camera.calibration_images) == 6
    assert len(ds.sequences["single_plane"].frames) == 6 and len(ds.sequences["multi_plane"].frames) == 4
    assert ds.sequence_kind("single_plane") == "single_plane"
    assert ds.sequence_kind("multi_plane") == "multi_plane" and len(ds.phantoms["wedge"].planes) >= 3
    assert len(ds.validation.frames) == 3 and len(ds.phantoms["wires"].wires) >= 6
    assert ds.speed_of_sound.scanner == 1540 and ds.speed_of_sound.calibration_medium == 1482
    assert ds.speed_of_sound.validation_medium == pytest.approx(1.03 * 1482)
    img = cv2.imread(str(ds.sequences["single_plane"].frames[0].ultrasound), cv2.IMREAD_UNCHANGED)
    assert img.shape == (480, 640) and img.dtype == np.uint8
    cam = cv2.imread(str(ds.sequences["single_plane"].frames[0].camera), cv2.IMREAD_UNCHANGED)
    assert cam.shape == (1032, 1384)
    mask = cv2.imread(str(ds.ultrasound.mask), cv2.IMREAD_UNCHANGED)
    assert mask.shape == (480, 640) and set(np.unique(mask)) == {0, 255}
    # the fan mask matches where the images have signal
    assert np.all(img[mask == 0] == 0)
    # distinct plane normals in the multi-plane phantom
    n = ds.phantoms["wedge"].planes[:, :3]
    ang = np.degrees(np.arccos(np.clip(np.abs(n @ n.T), 0, 1)))
    assert np.all(ang[np.triu_indices(len(n), 1)] > 5.0) or len({tuple(np.round(x, 3)) for x in n}) >= 3


def test_ground_truth_keys_and_calibration_fit(tiny_session):
    gt = pds.load_ground_truth(tiny_session)
    for key in ("seed", "calibration", "calibration_nominal", "calibration_validation", "ultrasound_model",
                "camera", "phantoms", "sequences", "validation"):
        assert key in gt
    cal = gt["calibration_obj"]
    # the fit is a least-squares 8-DOF approximation: residual reported and small but not zero
    assert 0.02 < gt["calibration"]["fit_rms_mm"] < 0.5 and gt["calibration"]["fit_max_mm"] < 1.5
    assert gt["calibration_nominal"]["fit_rms_mm"] < 1e-6  # at the scanner's speed the map is affine
    # axially the scale follows the speed ratio; laterally less, because ranges shrink about the
    # probe face (radius R from the apex), not about the apex, so widths near the face keep their size
    ratio = np.array(gt["calibration"]["scale"]) / np.array(gt["calibration_nominal"]["scale"])
    k = 1482 / 1540
    assert ratio[1] == pytest.approx(k, rel=0.002)
    R, depth = gt["ultrasound_model"]["radius_mm"], gt["ultrasound_model"]["depth_mm"]
    assert k < ratio[0] < 1.0 and ratio[0] == pytest.approx(1 - (1 - k) * (1 - R / (R + depth / 2)), abs=0.01)
    fr = gt["sequences"]["single_plane"]["frames"][0]
    assert {"id", "camera_from_marker", "lines", "echo", "distractors"} <= set(fr)
    assert gt["seed"] == TINY_SEED and cal.scale.shape == (2,)


def test_refuses_to_overwrite_without_force(tmp_path, capsys):
    out = tmp_path / "d"
    simulate_session(out, seed=0, config=MICRO)
    before = _digest(out)
    with pytest.raises(DatasetError, match="already exists"):
        simulate_session(out, seed=5, config=MICRO)
    assert _digest(out) == before
    cfgfile = tmp_path / "micro.yaml"
    cfgfile.write_text(yaml.safe_dump(MICRO))
    assert cli_main(["simulate", "--seed", "5", "--out", str(out), "--config", str(cfgfile)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert cli_main(["simulate", "--seed", "5", "--out", str(out), "--config", str(cfgfile), "--force"]) == 0
    assert _digest(out) != before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary leftovers


def test_interrupted_run_leaves_nothing(tmp_path, monkeypatch):
    from planecal.simulate import session as ses

    def boom(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(ses, "_ground_truth_doc", boom)
    with pytest.raises(KeyboardInterrupt):
        simulate_session(tmp_path / "x", seed=0, config=MICRO)
    assert list(tmp_path.iterdir()) == []


def test_config_unknown_key_is_refused(tmp_path):
    with pytest.raises(DatasetError, match=r"session\.n_frames: unknown key"):
        load_config({"session": {"n_frames": 3}})
    with pytest.raises(DatasetError, match=r"probe\.radius_mm: expected a number"):
        load_config({"probe": {"radius_mm": "big"}})
    bad = tmp_path / "bad.yaml"
    bad.write_text("motion: {mode: sideways}\n")
    with pytest.raises(DatasetError, match="motion.mode"):
        load_config(bad)
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- camera truth
def _detect(img, board):
    """OpenCV corners in the marker's order (flipped by the colour of the origin's outer square).

    OpenCV's fast search first, its exhaustive one only where that fails (on the tiny session's
    16 images the fast one finds every board, 4x faster, at 0.099 px RMS against 0.104 px with
    ``CALIB_CB_EXHAUSTIVE | CALIB_CB_ACCURACY``)."""
    for flags in (cv2.CALIB_CB_NORMALIZE_IMAGE, cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY):
        ok, c = cv2.findChessboardCornersSB(img, board.pattern_size, flags=flags)
        if ok:
            break
    else:
        return None
    c = c.reshape(-1, 2).astype(float)
    blur = cv2.GaussianBlur(img, (0, 0), 2)
    col = lambda p: float(cv2.getRectSubPix(blur, (5, 5), (float(p[0]), float(p[1]))).mean())
    c0, c1, cn = c[0], c[1], c[board.columns]
    outer = col(c0 - 0.5 * (c1 - c0) - 0.5 * (cn - c0))  # must be black
    side = col(c0 + 0.5 * (c1 - c0) - 0.5 * (cn - c0))   # white
    return c if outer < side else c[::-1].copy()


def test_camera_images_give_true_poses_with_opencv(tiny_session):
    ds, gt = pds.load(tiny_session), pds.load_ground_truth(tiny_session)
    K, D = np.array(gt["camera"]["matrix"]), np.array(gt["camera"]["distortion"])
    # every frame of each sequence and the three phantom boards: 16 images, each board size and
    # distance of the session
    items = [(f.camera, np.array(g["camera_from_marker"]), ds.markers["probe"])
             for s in ("single_plane", "multi_plane")
             for f, g in zip(ds.sequences[s].frames, gt["sequences"][s]["frames"])]
    items += [(f.camera, np.array(g["camera_from_marker"]), ds.markers["probe"])
              for f, g in zip(ds.validation.frames, gt["validation"]["frames"])]
    items += [(ds.phantoms[n].pose_image, np.array(gt["phantoms"][n]["camera_from_phantom"]), ds.markers[ds.phantoms[n].marker])
              for n in ("floor", "wedge", "wires")]
    rot, tr, corner = [], [], []
    for path, T, board in items:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        c = _detect(img, board)
        assert c is not None, f"no board found in {path}"
        obj = board.object_points()
        uv, _ = cv2.projectPoints(obj, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, D)
        corner.append(np.linalg.norm(c - uv.reshape(-1, 2), axis=1))
        ok, rv, tv = cv2.solvePnP(obj, c, K, D)
        rot.append(rotation_angle_deg(cv2.Rodrigues(rv)[0], T[:3, :3]))
        tr.append(np.linalg.norm(tv.ravel() - T[:3, 3]))
    corner = np.concatenate(corner)
    assert np.median(rot) < 0.5 and np.median(tr) < 1.0, (np.median(rot), np.median(tr))
    # corner detection has a realistic sub-pixel error: neither perfect nor gross
    rms = float(np.sqrt(np.mean(corner**2)))
    assert 0.01 < rms < 0.3 and corner.max() < 1.5, rms


def test_intrinsics_images_calibrate_the_camera(tiny_session):
    ds, gt = pds.load(tiny_session), pds.load_ground_truth(tiny_session)
    board = ds.camera.calibration_board
    obj, img_pts = [], []
    for p in ds.camera.calibration_images:
        c = _detect(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), board)
        assert c is not None, p
        obj.append(board.object_points().astype(np.float32))
        img_pts.append(c.astype(np.float32))
    rms, K, D, _, _ = cv2.calibrateCamera(obj, img_pts, ds.camera.image_size, None, None)
    Kt = np.array(gt["camera"]["matrix"])
    assert rms < 0.3
    assert abs(K[0, 0] / Kt[0, 0] - 1) < 0.01 and abs(K[1, 1] / Kt[1, 1] - 1) < 0.01
    assert np.hypot(K[0, 2] - Kt[0, 2], K[1, 2] - Kt[1, 2]) < 10.0


# --------------------------------------------------------------------------- ultrasound truth
def _line_in_marker(gt, seq, frame, phantom, plane):
    cam_from_marker = np.array(gt["sequences"][seq]["frames"][frame]["camera_from_marker"])
    cam_from_phantom = np.array(gt["phantoms"][phantom]["camera_from_phantom"])
    return transform_planes(invert_rigid(cam_from_marker) @ cam_from_phantom, plane)


def _ridge_rows(img, uv, half=10):
    """Intensity centroid of the echo ridge in the column of each (u, v), searching +-half px."""
    out = []
    for u, v in uv:
        ui, vi = int(round(u)), int(round(v))
        if not (0 <= ui < img.shape[1] and half <= vi < img.shape[0] - half - 1):
            out.append(np.nan)
            continue
        col = img[vi - half : vi + half + 1, ui].astype(float)
        if col.max() < 100:
            out.append(np.nan)
            continue
        w = np.clip(col - 0.5 * col.max(), 0, None)
        out.append(vi - half + (w * np.arange(len(col))).sum() / w.sum())
    return np.array(out)


def test_plane_echo_follows_the_speed_of_sound_model(tiny_session):
    ds, gt = pds.load(tiny_session), pds.load_ground_truth(tiny_session)
    cal, nom = gt["calibration_obj"], gt["calibration_nominal_obj"]
    plane = ds.phantoms["floor"].planes
    res_true, res_nominal = [], []
    for k, f in enumerate(ds.sequences["single_plane"].frames):
        g = gt["sequences"]["single_plane"]["frames"][k]
        if g["echo"][0] is None:
            continue
        img = cv2.imread(str(f.ultrasound), cv2.IMREAD_GRAYSCALE)
        pm = _line_in_marker(gt, "single_plane", k, "floor", plane)[0]
        for c, acc in ((cal, res_true), (nom, res_nominal)):
            l = c.plane_to_image_line(pm)
            # sample the predicted line across the image, measure the ridge around it
            u = np.arange(40, 600, 8.0)
            v = -(l[0] * u + l[2]) / l[1]
            rows = _ridge_rows(img, np.stack([u, v], 1), half=10 if c is cal else 30)
            acc.extend((rows - v)[np.isfinite(rows)])
    res_true, res_nominal = np.abs(res_true), np.abs(res_nominal)
    assert len(res_true) > 100
    # within a pixel of the line projected with the true (water) model ...
    assert np.median(res_true) < 1.0, np.median(res_true)
    # ... and clearly away from where the scanner's 1540 m/s assumption would put it
    assert np.median(res_nominal) > 3.0, np.median(res_nominal)


def test_wire_blobs_are_where_the_truth_says_and_grow_with_depth(tiny_session):
    ds, gt = pds.load(tiny_session), pds.load_ground_truth(tiny_session)
    errs, sizes = [], []
    for f, g in zip(ds.validation.frames, gt["validation"]["frames"]):
        img = cv2.imread(str(f.ultrasound), cv2.IMREAD_GRAYSCALE).astype(np.float32)
        sm = cv2.GaussianBlur(img, (0, 0), 1.5)
        assert len(g["wires"]) >= 6
        for w in g["wires"]:
            u, v = w["uv"]
            ui, vi = int(round(u)), int(round(v))
            win = sm[vi - 8 : vi + 9, ui - 8 : ui + 9]
            dv, du = np.unravel_index(np.argmax(win), win.shape)
            errs.append(np.hypot(ui - 8 + du - u, vi - 8 + dv - v))
            # blob size: pixels above half of the peak (over the local speckle level) in a window
            big = img[vi - 15 : vi + 16, ui - 15 : ui + 16]
            bg = np.median(big)
            lab = (big >= bg + 0.5 * (big.max() - bg)).astype(np.uint8)
            n, labels = cv2.connectedComponents(lab)
            sizes.append((w["camera_xyz"], v, int((labels == labels[15 + dv - 8, 15 + du - 8]).sum())))
    errs = np.array(errs)
    assert np.median(errs) < 1.5 and np.percentile(errs, 90) < 3.0, errs
    v = np.array([s[1] for s in sizes])
    a = np.array([s[2] for s in sizes])
    shallow, deep = a[v < np.percentile(v, 33)], a[v > np.percentile(v, 67)]
    assert np.median(deep) > 1.3 * np.median(shallow), (np.median(shallow), np.median(deep))


# --------------------------------------------------------------------------- motion
def _marker_planes(session: Session, seq: str):
    s = session.setup
    ph = "floor" if seq == "single_plane" else "wedge"
    out = []
    for p in session.poses[seq]:
        m = s.marker_from_probe @ invert_rigid(p.tank_from_probe) @ s.tank_from_marker[ph]
        out.append(transform_planes(m, s.phantom_planes[ph][:1])[0])
    return np.array(out)


def _common_point_rms(P):
    """RMS distance (mm) of the planes (K, 4) to their least-squares common point."""
    X, *_ = np.linalg.lstsq(P[:, :3], -P[:, 3], rcond=None)
    return float(np.sqrt(np.mean((P[:, :3] @ X + P[:, 3]) ** 2)))


@pytest.mark.parametrize("mode", ["freehand", "translation", "parallel_axis", "point_rotation"])
def test_motion_modes_and_their_degeneracies(mode):
    cfg = {"session": {"n_single_plane": 12, "n_multi_plane": 2, "n_validation": 1, "n_intrinsics_images": 3},
           "motion": {"mode": mode}}
    S = Session(3, cfg)
    P = _marker_planes(S, "single_plane")
    n = P[:, :3]
    sv_n = np.linalg.svd(n, compute_uv=False)
    if mode == "translation":
        # one orientation: the same plane normal in the marker frame, all lines parallel
        assert np.abs(n - n[0]).max() < 1e-9
    elif mode == "parallel_axis":
        assert sv_n[2] < 1e-9 * sv_n[0] and sv_n[1] > 0.05  # normals co-planar, not all equal
    elif mode == "point_rotation":
        assert _common_point_rms(P) < 1e-6 and sv_n[2] > 0.02  # all planes through one marker point
    else:
        # all three rotations (normals span 3D) and many regions (no common point)
        assert sv_n[2] > 0.05 and _common_point_rms(P) > 3.0
        rot = [rotation_angle_deg(np.eye(3), p.tank_from_probe[:3, :3]) for p in S.poses["single_plane"]]
        assert np.ptp(rot) > 10
        heights = [p.tank_from_probe[2, 3] for p in S.poses["single_plane"]]
        assert np.ptp(heights) > 30


def test_dataset_frames_are_reproducible_from_the_session(tiny_session):
    """The physics tests regenerate frames through Session.ultrasound_frame: they are the dataset's."""
    from planecal.simulate.ultrasound import UltrasoundSimulator

    S = Session(TINY_SEED, TINY_CONFIG)
    us = UltrasoundSimulator(S.model, S.cfg)
    for seq, i in (("single_plane", 0), ("multi_plane", 1), ("validation", 2)):
        png = cv2.imread(str(tiny_session / f"us/{seq}/{i:04d}.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(S.ultrasound_frame(us, seq, i).bmode, png)
