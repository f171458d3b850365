"""The `planecal` command line: calibrate one dataset; errors are reported, not raised."""

import json
import shutil

import numpy as np
from conftest import calibration_options

from planecal.cli import main


def test_calibrate_command_writes_calibration(tiny_session, tmp_path, capsys):
    ds = tmp_path / "ds"
    shutil.copytree(tiny_session, ds)
    assert main(["calibrate", str(ds), "--out", str(tmp_path / "cal.json")]) == 0
    printed = capsys.readouterr().out
    assert "rotation vector (deg)" in printed and "±" in printed
    d = json.loads((tmp_path / "cal.json").read_text())
    for key in ("rotation", "translation", "scale", "matrix", "covariance", "rms_px", "inlier_frames", "threshold_px", "version"):
        assert key in d
    # the command is the library's procedure: the same result through the API
    from planecal.dataset import load
    from planecal.estimation.procedure import calibrate_sequence
    from planecal.measurements import dataset_measurements
    from planecal.segmentation.driver import segment_dataset
    from planecal.tracking import track_dataset

    dset = load(ds)
    meas = dataset_measurements(dset, track_dataset(dset), segment_dataset(dset)["sequences"])
    ref = calibrate_sequence(meas["single_plane"], options=calibration_options(seed=0))
    np.testing.assert_allclose(d["matrix"], ref.calibration.matrix, rtol=1e-12, atol=1e-12)
    assert d["inlier_frames"] == ref.inlier_frames
    xml = (tmp_path / "cal_plus.xml").read_text()
    assert 'From="Image" To="Probe"' in xml
    assert np.asarray(d["covariance"]).shape == (8, 8)


def test_calibrate_command_reports_bad_input(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert "planecal calibrate: error" in err and "nope" in err


def test_calibrate_command_routes_an_unknown_plane_folder(tmp_path, capsys):
    """A dataset folder whose phantom has 'pose: unknown' gets the unknown-plane calibration
    (it went to the known-plane path and failed with "ransac: 0 usable measurements")."""
    from pathlib import Path

    from planecal.dataset import load
    from planecal.io.plus import read_sequence
    from planecal.unknown_plane import calibrate_unknown_plane
    from planecal.unknown_plane.plus_recording import frames_from_plus

    folder = Path(__file__).resolve().parents[1] / "data" / "plus-single-wall"
    assert main(["calibrate", str(folder), "--out", str(tmp_path / "cal.json")]) == 0
    assert "plane in the reference frame" in capsys.readouterr().out
    d = json.loads((tmp_path / "cal.json").read_text())
    assert d["method"] == "unknown_plane" and d["sequence"] == "floor_sweep"
    assert (tmp_path / "cal_plus.xml").exists()
    # the known-plane document's verdict keys: this sweep's tilts are small, so a weak direction
    # is warned about and the calibration is not confident
    dg = d["diagnostics"]
    assert dg["confident"] is False and any("weakly determined" in r for r in dg["reasons"])
    assert dg["warnings"] == d["warnings"] and set(d["uncertainty"]["point_error_mm"]) == {"p50", "p95", "max"}
    # a second route to the same data: the .mha itself through frames_from_plus (same poses, same
    # detector), so the two agree to the LM's convergence (seen: 1e-8 relative; tolerance 1e-5)
    ds = load(folder)
    up = calibrate_unknown_plane(frames_from_plus(read_sequence(folder / "SingleWallCalibrationTest.mha"))[0],
                                 image_size=tuple(ds.ultrasound.image_size))
    np.testing.assert_allclose(d["scale"], up.calibration.scale, rtol=1e-5)
    np.testing.assert_allclose(d["plane"]["normal"], up.plane[:3], atol=1e-5)


def test_an_inconsistent_calibration_is_written_and_exits_3(tiny_session, tmp_path, capsys):
    """A probe board declared 11 mm instead of its printed 10: the goodness of fit fails, the
    document is written for inspection, the exit status is 3; --accept-inconsistent gives 0.
    Switch: the right square exits 0 (the first test)."""
    import re

    ds = tmp_path / "ds"
    shutil.copytree(tiny_session, ds)
    text = (ds / "dataset.yaml").read_text()
    edited = re.sub(r"(\n  probe:\n(?:    \w+: \S+\n)*?    square_mm: )10\.0\n", r"\g<1>11.0\n", text, count=1)
    assert edited != text
    (ds / "dataset.yaml").write_text(edited)
    assert main(["calibrate", str(ds), "--out", str(tmp_path / "cal.json")]) == 3
    captured = capsys.readouterr()
    assert "INCONSISTENT" in captured.err and "--accept-inconsistent" in captured.err
    d = json.loads((tmp_path / "cal.json").read_text())
    assert d["diagnostics"]["consistent"] is False and d["diagnostics"]["confident"] is False
    assert d["diagnostics"]["inconsistencies"] and "sensitivity" in d
    assert "sensitivity to the declared numbers" in captured.out
    assert main(["calibrate", str(ds), "--out", str(tmp_path / "cal2.json"), "--accept-inconsistent"]) == 0
