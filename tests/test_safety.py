"""Bad input and safety (docs/bad_input.md): refuse clearly, write only where asked, never a
silent wrong value. One group of tests per kind of bad input."""

from __future__ import annotations

import os
import shutil
import stat
from pathlib import Path

import numpy as np
import pytest
import yaml
from builders import REPO, snakemake, tiny_config, valid_doc, write_config, write_dataset

from planecal import dataset as pds
from planecal.errors import DatasetError

# one worker runs this module, so that its module-scoped fixtures are built once
pytestmark = [pytest.mark.xdist_group("safety"),
              pytest.mark.usefixtures("memoised_segmentation", "memoised_board_detection")]  # copies of one session, one thing changed


def _load_mutated(tmp_path, mutate, name="bad"):
    doc = valid_doc()
    mutate(doc)
    root = write_dataset(tmp_path / name, doc, files_from=valid_doc())
    return root, lambda: pds.load(root)


# --------------------------------------------------------------------------- 1. output paths
@pytest.mark.parametrize("name", ["../../escape", "/tmp/escape", "a/b", "..", ".", "my data", "caf\u00e9"])
def test_dataset_name_must_be_plain(tmp_path, name):
    root, load = _load_mutated(tmp_path, lambda d: d.update(name=name))
    with pytest.raises(DatasetError) as exc:
        load()
    msg = str(exc.value)
    assert "name:" in msg and "[A-Za-z0-9._-]+" in msg and repr(name) in msg, msg


def test_plain_dataset_names_pass(tmp_path):
    for k, name in enumerate(["sim_default", "plus-water-tank", "v1.2"]):
        root, load = _load_mutated(tmp_path, lambda d, n=name: d.update(name=n), name=f"ok{k}")
        assert load().name == name


# --------------------------------------------------------------------------- 2. permissions
@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_writes_respect_the_umask(tmp_path, umask, mode):
    from planecal.io.atomic import atomic_path, write_json, write_text

    old = os.umask(umask)
    try:
        write_json(tmp_path / "a.json", {"x": 1})
        write_text(tmp_path / "sub" / "b.md", "text")
        with atomic_path(tmp_path / "c.png") as tmp:
            tmp.write_bytes(b"png")
        (tmp_path / "plain.txt").write_text("reference: a normal write")
    finally:
        os.umask(old)
    for f in ("a.json", "sub/b.md", "c.png", "plain.txt"):
        assert stat.S_IMODE((tmp_path / f).stat().st_mode) == mode, f
    assert not [p for p in tmp_path.rglob(".*")], "temporary files left behind"


# --------------------------------------------------------------------------- 3. numbers
@pytest.mark.parametrize("mutate, fragments", [
    (lambda d: d["ultrasound"].update(nominal_spacing_mm=[float("nan"), 0.27]),
     ["ultrasound.nominal_spacing_mm[0]", "finite", "nan"]),
    (lambda d: d["speed_of_sound_m_s"].update(scanner=float("inf")), ["speed_of_sound_m_s.scanner", "finite", "inf"]),
    (lambda d: d["speed_of_sound_m_s"].update(validation_medium=float("inf")), ["speed_of_sound_m_s.validation_medium", "finite"]),
    (lambda d: d["phantoms"]["wires"]["wires"][0].update(point=[0, float("nan"), 0]), ["phantoms.wires.wires[0].point[1]", "finite"]),
    (lambda d: d["speed_of_sound_m_s"].update(scanner=1.54), ["speed_of_sound_m_s.scanner", "1.54", "[1000, 2500] m/s", "km/s", "1540"]),
    (lambda d: d["speed_of_sound_m_s"].update(calibration_medium=1.482), ["speed_of_sound_m_s.calibration_medium", "km/s", "1482"]),
    (lambda d: d["ultrasound"].update(depth_mm=0.13), ["ultrasound.depth_mm", "0.13", "[5, 500] mm", "in m?", "130 mm"]),
    (lambda d: d["ultrasound"].update(nominal_spacing_mm=[0.0003, 0.0003]), ["ultrasound.nominal_spacing_mm[0]", "m/px", "0.3 mm/px"]),
    (lambda d: d["markers"]["probe"].update(square_mm=0.01), ["markers.probe.square_mm", "in m?", "10 mm"]),
    (lambda d: d["ultrasound"].update(image_size=[24, 100000]), ["ultrasound.image_size[1]", "100000 px", "[16, 20000] px"]),
])
def test_implausible_numbers_are_refused(tmp_path, mutate, fragments):
    root, load = _load_mutated(tmp_path, mutate)
    with pytest.raises(DatasetError) as exc:
        load()
    for frag in fragments:
        assert frag in str(exc.value), f"{frag!r} not in: {exc.value}"


def _config(tmp_path, text_edit):
    text = text_edit((REPO / "config" / "config.yaml").read_text())
    p = tmp_path / "config.yaml"
    p.write_text(text)
    return p


def test_config_numbers_must_be_finite(tmp_path):
    from planecal.errors import ConfigError
    from planecal.pipeline.config import check_config_file

    assert check_config_file(REPO / "config" / "config.yaml")["ransac"]["threshold_px"] == 4.0
    p = _config(tmp_path, lambda t: t.replace("threshold_px: 4.0", "threshold_px: .nan"))
    with pytest.raises(ConfigError, match=r"ransac\.threshold_px: expected a finite number, got nan"):
        check_config_file(p)


# --------------------------------------------------------------------------- 4. duplicate keys
def test_duplicate_key_in_dataset_is_refused(tmp_path):
    root = write_dataset(tmp_path / "dup", valid_doc())
    text = (root / "dataset.yaml").read_text()
    lines = text.splitlines()
    k = next(i for i, line in enumerate(lines) if line.strip().startswith("nominal_spacing_mm"))
    indent = lines[k][: len(lines[k]) - len(lines[k].lstrip())]
    lines.insert(k, f"{indent}nominal_spacing_mm: [0.5, 0.5]")
    (root / "dataset.yaml").write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError) as exc:
        pds.load(root)
    msg = str(exc.value)
    assert "duplicate key 'nominal_spacing_mm'" in msg and f"lines {k + 1} and {k + 2}" in msg, msg
    assert str(root / "dataset.yaml") in msg


def test_duplicate_key_in_config_is_refused(tmp_path):
    from planecal.errors import ConfigError
    from planecal.pipeline.config import check_config_file

    p = _config(tmp_path, lambda t: t.replace("  confidence: 0.999\n", "  confidence: 0.999\n  threshold_px: 9.0\n", 1))
    assert yaml.safe_load(p.read_text())["ransac"]["threshold_px"] == 9.0  # what Snakemake would use
    with pytest.raises(ConfigError, match=r"duplicate key 'threshold_px' on lines \d+ and \d+"):
        check_config_file(p)


# --------------------------------------------------------------------------- 5. a bad frame
def _copy_session(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


@pytest.fixture(scope="module")
def ten_frame_session(tmp_path_factory):
    """A simulated session with 10 single-plane frames (1 multi-plane, 1 validation frame):
    after two bad frames the remaining 8 still determine the calibration (the tiny session's
    4 would not: a minimal set, whose exact solutions RANSAC cannot tell apart)."""
    from planecal.simulate import simulate_session

    cfg = {"session": {"n_intrinsics_images": 6, "n_single_plane": 10, "n_multi_plane": 1, "n_validation": 1, "workers": 2}}
    return simulate_session(tmp_path_factory.mktemp("sim10") / "sim10", seed=7, config=cfg)


def test_bad_ultrasound_and_camera_images_drop_their_frames(ten_frame_session, tmp_path, monkeypatch):
    from planecal.cli import main

    root = _copy_session(ten_frame_session, tmp_path / "sess")
    ds0 = pds.load(root)
    f_us, f_cam = ds0.sequences["single_plane"].frames[1], ds0.sequences["single_plane"].frames[3]
    _truncate(f_us.ultrasound)
    _truncate(f_cam.camera)
    ds = pds.load(root)  # checked before any job runs, not refused: two frames are bad
    frames = {f.id: f for f in ds.sequences["single_plane"].frames}
    assert "ultrasound" in frames[f_us.id].problem and "corrupt" in frames[f_us.id].problem
    assert "camera" in frames[f_cam.id].problem and "corrupt" in frames[f_cam.id].problem
    assert sum(bool(f.problem) for f in frames.values()) == 2

    monkeypatch.chdir(tmp_path)
    assert main(["calibrate", str(root), "--out", str(tmp_path / "cal.json")]) == 0
    import json

    doc = json.loads((tmp_path / "cal.json").read_text())
    dropped = dict((i, why) for i, why in doc["dropped_frames"])
    assert {f_us.id, f_cam.id} <= set(dropped), dropped
    assert "corrupt" in dropped[f_us.id] and f_us.id not in doc["frames_used"] and f_cam.id not in doc["frames_used"]
    # the rest is still used: every frame is either used or dropped with its reason
    assert sorted(doc["frames_used"] + list(dropped)) == sorted(frames), (doc["frames_used"], dropped)


def test_wrong_image_size_drops_the_frame_and_all_bad_is_refused(tmp_path):
    import cv2

    doc = valid_doc()
    root = write_dataset(tmp_path / "sz", doc)
    cv2.imwrite(str(root / "us/single_plane/0002.png"), np.zeros((10, 10), np.uint8))
    f = pds.load(root).sequences["single_plane"].frames[2]
    assert "frames[2].ultrasound" in f.problem and "expected 24x16 px" in f.problem and "got 10x10" in f.problem
    for k in range(4):
        cv2.imwrite(str(root / f"us/single_plane/{k:04d}.png"), np.zeros((10, 10), np.uint8))
    with pytest.raises(DatasetError, match=r"sequences\.single_plane\.frames: every one of the 4 frames is unusable"):
        pds.load(root)


def _tracker_doc(poses) -> dict:
    doc = valid_doc()
    doc["tracking"] = "tracker"
    del doc["camera"], doc["markers"]
    for p in doc["phantoms"].values():
        del p["marker"], p["pose_image"]
        p["pose"] = np.eye(4).tolist()
    for s in list(doc["sequences"].values()) + [doc["validation"]]:
        for k, f in enumerate(s["frames"]):
            del f["camera"]
            T = np.eye(4)
            T[:3, 3] = [10.0 * k, 2.0 * k, 100.0]
            f["pose"] = T.tolist()
    for k, T in poses.items():
        doc["sequences"]["single_plane"]["frames"][k]["pose"] = T
    return doc


def test_non_rigid_yaml_pose_drops_its_frame_like_a_plus_pose(tmp_path):
    from planecal.tracking import track_dataset

    T = np.eye(4)
    T[1, 1] = 2.0  # a scaled axis: not a rotation
    root = write_dataset(tmp_path / "trk", _tracker_doc({2: T.tolist()}))
    ds = pds.load(root)  # today: refused for the whole dataset
    assert "frames[2].pose" in ds.sequences["single_plane"].frames[2].problem
    res = track_dataset(ds)
    dropped = dict(res.sequences["single_plane"].dropped)
    assert 2 in dropped and "rotation element 2 outside [-1, 1]" in dropped[2]
    assert [f.id for f in res.sequences["single_plane"].frames] == [0, 1, 3]


def test_plus_frames_of_the_wrong_size_are_refused_before_segmentation(tmp_path):
    from planecal.io.plus import write_sequence
    from planecal.tracking import track_dataset

    doc = _tracker_doc({})
    doc["sequences"]["sweep"] = {"phantom": "floor", "plus": {"file": "rec.igs.mha", "transform": "ProbeToReference"}}
    root = write_dataset(tmp_path / "plus", doc)
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    T[:, 0, 3] = [0.0, 5.0, 10.0]
    write_sequence(root / "rec.igs.mha", np.zeros((3, 20, 30), np.uint8), {"ProbeToReference": T})
    with pytest.raises(DatasetError, match=r"sequences\.sweep\.plus\.file: frames are 30x20 px, expected 24x16 px"):
        track_dataset(pds.load(root))


# --------------------------------------------------------------------------- 6. overflow
@pytest.mark.parametrize("where, value, fragment", [
    ((0, 3), 1e300, "translation 1e+300 mm beyond"),
    ((0, 0), 1e300, "rotation element 1e+300 outside [-1, 1]"),
])
def test_overflowing_pose_is_refused_with_a_short_message(tmp_path, where, value, fragment):
    import warnings

    from planecal.tracking import track_dataset

    T = np.eye(4)
    T[where] = value
    root = write_dataset(tmp_path / "ovf", _tracker_doc({1: T.tolist()}))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy overflow warning on the way
        ds = pds.load(root)
        res = track_dataset(ds)
    why = dict(res.sequences["single_plane"].dropped)[1]
    assert fragment in why and len(why) < 200, why


def test_same_pose_in_every_frame_is_refused(tmp_path):
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    root = write_dataset(tmp_path / "frozen", _tracker_doc({k: T.tolist() for k in range(4)}))
    with pytest.raises(DatasetError, match=r"sequences\.single_plane\.frames: all 4 frames have the same pose"):
        pds.load(root)


def test_poses_in_metres_are_named_as_such_not_as_a_motion_problem(tiny_session, tmp_path):
    """A tracker-form dataset whose poses are in metres (every translation / 1000) was refused by
    the motion check ("all planes pass through one point ... scan other regions"); it is now
    refused for its unit, naming the field. The same dataset in mm loads."""
    from builders import tracked_single_plane

    tracked_single_plane(tiny_session, tmp_path / "mm")
    assert pds.load(tmp_path / "mm").sequences["single_plane"].frames  # the premise: in mm it loads
    doc = yaml.safe_load((tmp_path / "mm" / "dataset.yaml").read_text())
    for f in doc["sequences"]["single_plane"]["frames"]:
        f["pose"] = [row[:3] + [row[3] / 1000.0] if k < 3 else row for k, row in enumerate(f["pose"])]
    root = tmp_path / "m"
    shutil.copytree(tmp_path / "mm", root)
    (root / "dataset.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(DatasetError) as exc:
        pds.load(root)
    msg = str(exc.value)
    assert "dataset.yaml" in msg and "sequences.single_plane.frames[*].pose" in msg and "given in metres?" in msg, msg


# --------------------------------------------------------------------------- 7. the pipeline
def test_unplain_data_folders_are_named_and_skipped(tmp_path):
    write_config(tmp_path, tiny_config(tmp_path))
    for bad in ("my data", "donn\u00e9es"):
        (tmp_path / "data" / bad).mkdir(parents=True)
        (tmp_path / "data" / bad / "dataset.yaml").write_text("format_version: 1\n")
    r = snakemake(tmp_path, "-n", check=False)
    assert r.returncode == 0, r.stderr[-3000:]
    for bad in ("my data", "donn\u00e9es"):
        assert f"data/{bad}/ skipped" in r.stderr and "[A-Za-z0-9._-]+" in r.stderr
    assert "reports/sim_tiny/calibration.json" in r.stdout  # the other dataset still runs


def test_rerun_merge_writes_no_analytics(tmp_path, monkeypatch):
    import rerun as rr

    from planecal.pipeline.rerun_log import merge_recordings

    home = tmp_path / "home"
    home.mkdir()
    for var in ("CI", "FORCE_RERUN_ANALYTICS", "XDG_CONFIG_HOME", "XDG_DATA_HOME"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(home))
    parts = []
    for k in range(2):
        rec = rr.RecordingStream("planecal", recording_id="test")
        rec.save(str(tmp_path / f"p{k}.rrd"))
        rec.log(f"x{k}", rr.Points3D([[0.0, 0.0, float(k)]]))
        rec.flush()
        parts.append(tmp_path / f"p{k}.rrd")
    del rec
    merge_recordings(parts, tmp_path / "merged.rrd")
    assert (tmp_path / "merged.rrd").stat().st_size > 0
    # Without CI=1 the same command writes ~/.config/rerun/analytics.json and
    # ~/.local/share/rerun/analytics/<id>.json (checked by hand; not repeated here so that
    # the test sends nothing).
    assert [p.relative_to(home) for p in home.rglob("*")] == []


# --------------------------------------------------------------------------- 8. the marker frame
def test_transposed_probe_board_is_refused_with_the_convention(tiny_session, tmp_path):
    from planecal.dataset import Board
    from planecal.io.images import read_image
    from planecal.tracking.board import find_board

    ds = pds.load(tiny_session)
    b = ds.markers["probe"]
    assert (b.rows, b.columns) == (5, 6)
    # Why it must be refused at the declaration: the detector accepts the swapped counts and
    # returns a grid whose x axis is the true y axis (the marker frame turned 90 degrees).
    img = read_image(ds.sequences["single_plane"].frames[0].camera)
    good, _ = find_board(img, b)
    swapped, _ = find_board(img, Board(b.columns, b.rows, b.square_mm))
    assert good is not None and swapped is not None
    x_good = good.reshape(5, 6, 2)[0, 1] - good.reshape(5, 6, 2)[0, 0]
    x_swapped = swapped.reshape(6, 5, 2)[0, 1] - swapped.reshape(6, 5, 2)[0, 0]
    cos = abs(x_good @ x_swapped) / np.linalg.norm(x_good) / np.linalg.norm(x_swapped)
    assert cos < 0.2, cos  # ~perpendicular on screen

    text = (tiny_session / "dataset.yaml").read_text()
    root = tmp_path / "swapped"
    root.mkdir()
    for p in tiny_session.iterdir():
        if p.name != "dataset.yaml":
            (root / p.name).symlink_to(p)
    (root / "dataset.yaml").write_text(text.replace("  probe:\n    rows: 5\n    columns: 6\n", "  probe:\n    rows: 6\n    columns: 5\n"))
    with pytest.raises(DatasetError) as exc:
        pds.load(root)
    msg = str(exc.value)
    assert "markers.probe" in msg and "rows < columns" in msg and "declare this board as rows: 5, columns: 6" in msg, msg
    assert "x runs along the board's longer side" in msg


@pytest.mark.parametrize("section", ["simulate", "temporal"])
def test_config_dataset_names_cannot_leave_the_working_folder(tmp_path, section):
    cfg = tiny_config(tmp_path)
    # '..' would write data/../dataset.yaml and results/../ (simulate), reports/../lag.json (temporal)
    if section == "temporal":
        cfg["temporal"] = [{"name": "..", "video": "v.mha", "tracker": "t.mha"}]
    else:
        cfg["simulate"][0]["name"] = ".."
    write_config(tmp_path, cfg)
    r = snakemake(tmp_path, "-n", check=False)
    out = r.stdout + r.stderr
    assert r.returncode != 0 and "'..' is not a plain name" in out, out[-2000:]
