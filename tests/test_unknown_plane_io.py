"""PLUS pose selection for the unknown-plane calibration, and the dataset format's 'pose: unknown'."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from planecal.errors import DatasetError
from planecal.geometry import invert_rigid, make_transform, rotvec_to_matrix
from planecal.io.plus import read_sequence, write_sequence
from planecal.io.plus_transforms import resolve_transform
from planecal.unknown_plane.plus_recording import frames_from_plus

ROOT = Path(__file__).resolve().parents[1]


def _poses(rng, n):
    return np.stack([make_transform(rotvec_to_matrix(rng.normal(scale=0.3, size=3)), rng.uniform(-200, 200, 3))
                     for _ in range(n)])


@pytest.mark.parametrize("name", ["rec.igs.mha", "rec.seq.nrrd"])
def test_probe_to_reference_composed_from_tracker_transforms(tmp_path, name):
    from planecal.cli.calibrate_plus import is_plus_file

    rng = np.random.default_rng(0)
    probe_to_tracker, ref_to_tracker = _poses(rng, 4), _poses(rng, 4)
    valid_ref = np.array([True, True, False, True])
    path = write_sequence(tmp_path / name, np.zeros((4, 8, 10), np.uint8),
                          {"ProbeToTracker": probe_to_tracker, "ReferenceToTracker": ref_to_tracker},
                          {"ReferenceToTracker": valid_ref}, image_valid=np.array([True, False, True, True]))
    assert is_plus_file(path)
    seq = read_sequence(path)
    poses, valid, desc, reasons = resolve_transform(seq)
    assert desc == "inv(ReferenceToTracker) @ ProbeToTracker"
    for i in (0, 1, 3):  # independent: the inverse of the rigid transform, composed by hand
        np.testing.assert_allclose(poses[i], invert_rigid(ref_to_tracker[i]) @ probe_to_tracker[i], atol=1e-9)
    assert valid.tolist() == [True, True, False, True] and "ReferenceToTracker" in reasons[2]
    frames, dropped, _ = frames_from_plus(seq)
    assert [f.id for f in frames] == [0, 3]
    assert dropped[0][0] == 1 and "INVALID image status" in dropped[0][1]
    assert dropped[1][0] == 2 and "INVALID transform" in dropped[1][1]
    with pytest.raises(DatasetError, match="StylusToReference"):
        frames_from_plus(seq, "StylusToReference")


def test_invalid_all_zero_reference_sample_is_dropped_not_a_crash(tmp_path):
    """An INVALID sample may hold a finite singular matrix (all zeros): a batch matrix inverse
    raised a bare "Singular matrix"; the frame must be dropped with its reason instead."""
    rng = np.random.default_rng(1)
    probe_to_tracker, ref_to_tracker = _poses(rng, 3), _poses(rng, 3)
    ref_to_tracker[1] = 0.0
    path = write_sequence(tmp_path / "rec.mha", np.zeros((3, 8, 10), np.uint8),
                          {"ProbeToTracker": probe_to_tracker, "ReferenceToTracker": ref_to_tracker},
                          {"ReferenceToTracker": np.array([True, False, True])})
    seq = read_sequence(path)
    assert not np.isnan(seq.transforms["ReferenceToTracker"][1]).any()  # the zeros survive the round trip
    frames, dropped, used = frames_from_plus(seq)
    assert used == "inv(ReferenceToTracker) @ ProbeToTracker"
    assert [f.id for f in frames] == [0, 2]
    assert dropped == [(1, "INVALID transform: ReferenceToTracker status INVALID")]
    np.testing.assert_allclose(frames[1].reference_from_marker, invert_rigid(ref_to_tracker[2]) @ probe_to_tracker[2],
                               atol=1e-9)


def test_dataset_pose_unknown(tmp_path):
    from planecal.dataset import load

    ds = load(ROOT / "data" / "plus-single-wall")
    assert ds.sequence_kind("floor_sweep") == "unknown_plane" and ds.phantoms["tank_floor"].pose_unknown
    doc = yaml.safe_load((ROOT / "data" / "plus-single-wall" / "dataset.yaml").read_text())
    doc["phantoms"]["tank_floor"]["planes"] = [[0, 0, 1, 0]]
    doc["sequences"]["floor_sweep"]["plus"]["file"] = str(ROOT / "data" / "plus-single-wall" / "SingleWallCalibrationTest.mha")
    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(DatasetError, match="pose: unknown"):
        load(tmp_path)


def test_pipeline_gives_an_unknown_plane_dataset_its_own_outputs(tmp_path):
    """Dry run: the vendored recording is calibrated with the plane unknown, gets its diagnostics
    and its debug recording (three Rerun stages: no wire validation), and the known-plane study
    (Table 1, trials, ...) is not asked of it."""
    import os
    import shutil
    import subprocess
    import sys

    shutil.copytree(ROOT / "data" / "plus-single-wall", tmp_path / "data" / "plus-single-wall")
    cfg = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    cfg.update(datasets=["plus-single-wall"], simulate=[], temporal=[])
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "config.yaml").write_text(yaml.safe_dump(cfg))
    r = subprocess.run([sys.executable, "-m", "snakemake", "--snakefile", str(ROOT / "Snakefile"), "--directory",
                        str(tmp_path), "--cores", "1", "-n", "--quiet", "rules"], capture_output=True, text=True,
                       env=dict(os.environ), timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    out = r.stdout + r.stderr
    for rule in ("calibrate_unknown_plane", "unknown_plane_repeatability", "unknown_plane_report", "track", "segment",
                 "trust_report", "debug_recording"):
        assert rule in out, out
    counts = {w[0]: int(w[1]) for w in (x.split() for x in out.splitlines()) if len(w) == 2 and w[1].isdigit()}
    assert counts["rerun_stage"] == 3, counts
    for rule in ("calibrate_all", "trials", "report", "wires", "measurements", "measurement_quality"):
        assert rule not in counts, counts


# --------------------------------------------------------------------------- the spacing's reading
def _spacing(recovered, nominal, *, c_scanner=1540.0, c_medium=1540.0, spread=(0.000196, 0.000086)):
    """spacing_comparison of a calibration with scales ``recovered`` (split-half spread ``spread``)
    against ``nominal`` (the vendored single-wall recording's spreads by default)."""
    from planecal.unknown_plane.report import spacing_comparison

    doc = {"scale": list(recovered), "std": {"ax": 4e-5, "ay": 6e-6}}
    rep = {"parameters": {"ax_mm_per_px": {"std": spread[0]}, "ay_mm_per_px": {"std": spread[1]}}}
    return spacing_comparison(doc, rep, nominal, c_scanner=c_scanner, c_medium=c_medium, image_size=(488, 356))


def test_the_spacing_reading_follows_the_numbers_not_one_recording():
    from planecal.unknown_plane.report import spacing_reading

    recovered = (0.119522, 0.118035)  # the single-wall recording's recovered spacing
    # declared correctly (a user's own dataset): agreement, no verdict about someone else's data
    ok = spacing_reading(_spacing(recovered, (0.11950, 0.11805)))
    assert "both within 3 times it: the recovery agrees with the nominal spacing" in ok, ok
    assert "not explain" not in ok and "PLUS" not in ok and "rotations" not in ok and "m/s" not in ok
    # PLUS's round field of view: both far beyond their spread, and what that can mean
    off = spacing_reading(_spacing(recovered, (0.1024590, 0.1123596)))
    assert "+16.7 % (ax) and +5.1 % (ay), 87.1 and 66.0 times their split-half spread: both beyond 3 times it" in off, off
    assert "scale error of the tracker" in off and "agrees with the nominal" not in off
    # one axis off only
    one = spacing_reading(_spacing(recovered, (0.1024590, 0.11805)))
    assert ": ax beyond 3 times it" in one, one
    # the axial difference the speeds of sound predict is read as explained by them
    c = 1482.0 / 1540.0
    sos = spacing_reading(_spacing((0.11950, 0.11805 * c), (0.11950, 0.11805), c_medium=1482.0))
    assert "would be -3.8 % from it; the recovered -3.8 % agrees with that." in sos, sos
    assert "scale error of the tracker" not in sos
    wrong = spacing_reading(_spacing((0.11950, 0.11805), (0.11950, 0.11805), c_medium=1482.0))
    assert "the recovered +0.0 % does not agree with that." in wrong, wrong
