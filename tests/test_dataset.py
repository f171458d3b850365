"""The dataset loader: typed objects on a valid dataset, named errors on invalid ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from builders import valid_doc, write_dataset

import planecal
from planecal import dataset as pds
from planecal.errors import DatasetError


@pytest.fixture
def mini(tmp_path) -> Path:
    return write_dataset(tmp_path / "mini", valid_doc())


def _refused(tmp_path, mutate, *fragments, files_from_valid=True):
    doc = valid_doc()
    mutate(doc)
    root = write_dataset(tmp_path / "bad", doc, files_from=valid_doc() if files_from_valid else None)
    with pytest.raises(DatasetError) as exc:
        pds.load(root)
    msg = str(exc.value)
    assert str(root / "dataset.yaml") in msg, msg
    for frag in fragments:
        assert frag in msg, f"{frag!r} not in: {msg}"
    return msg


# --------------------------------------------------------------------------- valid
def test_load_valid_dataset_gives_typed_objects(mini):
    ds = pds.load(mini)
    assert ds.root == mini and ds.name == "mini" and ds.tracking == "camera"
    assert pds.load(mini / "dataset.yaml").name == "mini"
    cam = ds.camera
    assert cam.image_size == (64, 48) and cam.matrix is None and cam.distortion is None
    assert cam.calibration_board == pds.Board(7, 10, 20.0)
    assert len(cam.calibration_images) == 3 and all(p.is_file() for p in cam.calibration_images)
    assert set(ds.markers) == {"probe", "floor", "wedge", "wires"}
    assert ds.ultrasound.image_size == (24, 16) and ds.ultrasound.depth_mm == 130.0
    np.testing.assert_allclose(ds.ultrasound.nominal_spacing_mm, [0.25, 0.27])
    assert ds.ultrasound.mask == mini / "us_mask.png"
    assert ds.speed_of_sound == pds.SpeedOfSound(1540.0, 1482.0, 1527.0)
    floor = ds.phantoms["floor"]
    np.testing.assert_allclose(floor.planes, [[0, 0, 1, -2]])  # normalised on load
    assert floor.marker == "floor" and floor.pose is None and floor.wires is None
    w = ds.phantoms["wires"].wires
    assert [x.id for x in w] == ["W1", "W2"]
    np.testing.assert_allclose(w[0].direction, [1, 0, 0])
    seq = ds.sequences["single_plane"]
    assert seq.phantom == "floor" and seq.plus is None and [f.id for f in seq.frames] == [0, 1, 2, 3]
    f = seq.frames[3]
    assert f.ultrasound == mini / "us/single_plane/0003.png" and f.camera.is_file() and f.pose is None
    assert f.plus_index is None
    assert ds.sequence_kind("single_plane") == "single_plane"
    assert ds.sequence_kind("multi_plane") == "multi_plane"
    assert ds.validation.phantom == "wires" and len(ds.validation.frames) == 2


def test_board_object_points_match_opencv_order():
    b = pds.Board(rows=3, columns=4, square_mm=2.5)
    P = b.object_points()
    assert P.shape == (12, 3) and P.dtype == float
    np.testing.assert_allclose(P[1], [2.5, 0, 0])  # next column: along x
    np.testing.assert_allclose(P[4], [0, 2.5, 0])  # next row: along y
    np.testing.assert_allclose(P[11], [7.5, 5.0, 0])
    assert b.pattern_size == (4, 3)


def test_load_never_reads_ground_truth(mini):
    (mini / "ground_truth.yaml").write_text(": this is : not [ valid yaml")
    pds.load(mini)
    with pytest.raises(DatasetError, match="ground_truth.yaml"):
        pds.load_ground_truth(mini)


def test_tracker_mode_with_poses_and_plus(tmp_path):
    doc = valid_doc()
    doc["tracking"] = "tracker"
    del doc["camera"], doc["markers"]
    T = np.eye(4).tolist()
    for p in doc["phantoms"].values():
        del p["marker"], p["pose_image"]
        p["pose"] = T
    for s in list(doc["sequences"].values()) + [doc["validation"]]:
        for k, f in enumerate(s["frames"]):
            del f["camera"]
            f["pose"] = (np.eye(4) + np.pad([[float(k)]] * 3, ((0, 1), (3, 0)))).tolist()  # moved k mm along x
    doc["sequences"]["sweep"] = {"phantom": "floor", "plus": {"file": "rec.mha", "transform": "ProbeToReference"}}
    root = write_dataset(tmp_path / "trk", doc)
    (root / "rec.mha").write_text("ObjectType = Image\n")
    ds = pds.load(root)
    assert ds.camera is None and ds.markers == {}
    np.testing.assert_array_equal(ds.sequences["single_plane"].frames[0].pose, np.eye(4))
    sw = ds.sequences["sweep"]
    assert sw.frames == [] and sw.plus == pds.PlusSource(root / "rec.mha", "ProbeToReference", "all")


def test_yaml_exponent_floats_are_numbers(tmp_path):
    doc = valid_doc()
    root = write_dataset(tmp_path / "e", doc)
    text = (root / "dataset.yaml").read_text().replace("square_mm: 8.0", "square_mm: 8e0")
    (root / "dataset.yaml").write_text(text)
    assert pds.load(root).markers["probe"].square_mm == 8.0


# --------------------------------------------------------------------------- invalid
def test_missing_image_is_named(tmp_path):
    doc = valid_doc()
    root = write_dataset(tmp_path / "bad", doc)
    (root / "us/single_plane/0003.png").unlink()
    with pytest.raises(DatasetError) as exc:
        pds.load(root)
    msg = str(exc.value)
    assert "sequences.single_plane.frames[3].ultrasound" in msg and "file not found" in msg
    assert "us/single_plane/0003.png" in msg


def test_missing_dataset_file(tmp_path):
    with pytest.raises(DatasetError, match="file not found"):
        pds.load(tmp_path / "nothing_here")


def test_board_with_both_counts_even_is_refused(tmp_path):
    def m(d):
        d["markers"]["probe"]["rows"] = 6
    msg = _refused(tmp_path, m, "markers.probe", "one inner-corner count even and the other odd", "rows=6", "columns=6")
    assert "180" in msg  # the reason


def test_board_too_small_or_bad_square(tmp_path):
    _refused(tmp_path, lambda d: d["markers"]["floor"].update(rows=1), "markers.floor.rows", "expected an integer >= 2", "got 1")
    _refused(tmp_path, lambda d: d["camera"]["calibration"]["board"].update(square_mm=0),
             "camera.calibration.board.square_mm", "expected a number > 0", "got 0")


def test_unknown_field_is_named(tmp_path):
    msg = _refused(tmp_path, lambda d: d["sequences"]["single_plane"]["frames"][1].update(fooo=3),
                   "sequences.single_plane.frames[1]", "unknown field 'fooo'", "allowed:")
    assert "ultrasound" in msg
    _refused(tmp_path, lambda d: d.update(extra_top=1), "unknown field 'extra_top'")


def test_malformed_value_is_named(tmp_path):
    _refused(tmp_path, lambda d: d["ultrasound"].update(depth_mm="abc"),
             "ultrasound.depth_mm", "expected a number > 0, got 'abc'")
    _refused(tmp_path, lambda d: d["ultrasound"].update(nominal_spacing_mm=[0.25]),
             "ultrasound.nominal_spacing_mm", "list of 2")
    _refused(tmp_path, lambda d: d.update(tracking="gps"), "tracking", "'camera'", "'tracker'", "got 'gps'")
    _refused(tmp_path, lambda d: d["phantoms"]["floor"].update(planes=[[0, 0, 0, 1]]),
             "phantoms.floor.planes[0]", "non-zero normal")
    _refused(tmp_path, lambda d: d["phantoms"]["floor"].update(pose=[[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
             "phantoms.floor.pose", "rigid")


def test_reference_and_rule_errors(tmp_path):
    _refused(tmp_path, lambda d: d["sequences"]["single_plane"].update(phantom="nope"),
             "sequences.single_plane.phantom", "unknown phantom 'nope'")
    _refused(tmp_path, lambda d: d["phantoms"]["floor"].update(marker="nomarker"),
             "phantoms.floor.marker", "unknown marker")
    _refused(tmp_path, lambda d: d["sequences"]["single_plane"]["frames"][2].update(id=0),
             "sequences.single_plane.frames[2].id", "duplicate frame id 0")
    _refused(tmp_path, lambda d: d["validation"].update(phantom="floor"), "validation.phantom", "wire phantom")
    _refused(tmp_path, lambda d: d["sequences"]["single_plane"]["frames"][0].pop("camera"),
             "sequences.single_plane.frames[0]", "camera")
    _refused(tmp_path, lambda d: d["markers"].pop("probe"), "markers", "probe")
    _refused(tmp_path, lambda d: d["camera"].update(intrinsics={"matrix": np.eye(3).tolist(), "distortion": [0] * 5}),
             "camera", "exactly one of")
    _refused(tmp_path, lambda d: d["speed_of_sound_m_s"].pop("validation_medium"), "validation_medium")
    _refused(tmp_path, lambda d: d.update(format_version=2), "format_version", "expected 1")


def test_loader_writes_nothing(tmp_path):
    doc = valid_doc()
    doc["ultrasound"]["depth_mm"] = -1
    root = write_dataset(tmp_path / "bad", doc)
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    with pytest.raises(DatasetError):
        pds.load(root)
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before


def test_public_error_type():
    assert issubclass(DatasetError, planecal.PlanecalError) and issubclass(DatasetError, ValueError)
