"""The unknown-plane calibration on the real PLUS single-wall recording (vendored in data/).

Bounds, and why:

- residual RMS <= 0.5 px: the floor echo is detected to well under a pixel (the detector's
  reference agreement in test_segmentation_real is 2 px RMS over whole lines; a calibration
  model that fitted the recording badly, e.g. a wrong plane or a wrong pose transform, leaves
  residuals of several px; measured 0.22 px);
- split-half spread (random halves calibrated from scratch) of the reconstructed points within
  a factor 1.6 of the frame jackknife's prediction: both estimate the standard error of the
  all-frame calibration (docs/unknown_plane.md), by different methods, so they must agree;
  measured 2.5 mm against 2.2 mm with 50 halves, here 12 halves (their spread's own sampling
  error is ~20 %);
- pixel scales repeatable to 0.5 % between halves (measured 0.17 % and 0.07 %): the scales are
  well determined by this recording even though the image origin's depth is not.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from planecal.io.plus import read_sequence

REAL = Path(__file__).resolve().parents[1] / "data" / "plus-single-wall" / "SingleWallCalibrationTest.mha"
# two calibrations of the vendored recording (library and command line) segment the same frames
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("unknown_plane_real"), pytest.mark.usefixtures("memoised_segmentation")]


@pytest.fixture(scope="module")
def real_frames():
    from planecal.unknown_plane.plus_recording import frames_from_plus

    return frames_from_plus(read_sequence(REAL))


def test_real_recording_residual_and_repeatability(real_frames):
    from planecal.unknown_plane import calibrate_unknown_plane
    from planecal.unknown_plane.repeatability import split_half

    frames, dropped, used = real_frames
    assert used == "ProbeToReference" and dropped == []
    out = calibrate_unknown_plane(frames, image_size=(488, 356))
    assert out.outcome.rms_px <= 0.5
    assert len(out.outcome.inlier_frames) >= 95
    obs = out.outcome.diagnostics["observability"]
    assert obs["determined"] and obs["weak"]  # small tilts: the weak direction is reported ...
    assert any("weakly determined" in w for w in out.outcome.warnings)  # ... and warned about
    from planecal.unknown_plane.options import PlaneUnknownOptions

    opts = PlaneUnknownOptions().replace(unknown_plane={"repeatability_halves": 12})
    rep = split_half(frames, options=opts, image_size=(488, 356))
    assert rep["n_calibrated"] == 12
    jk = out.outcome.uncertainty["mapped_point_std_mm"]["rms_mm"]
    assert jk / 1.6 < rep["points"]["rms_mm"] < 1.6 * jk, (rep["points"]["rms_mm"], jk)
    for k in ("ax", "ay"):
        p = rep["parameters"][f"{k}_mm_per_px"]
        assert p["std"] / p["mean"] < 5e-3


def test_plus_cli_on_the_vendored_recording(tmp_path, capsys):
    from planecal.cli import main

    target = tmp_path / "cal.json"
    assert main(["calibrate", str(REAL), "--out", str(target)]) == 0
    printed = capsys.readouterr().out
    assert "poses: ProbeToReference (in the file)" in printed
    assert "residual RMS" in printed and "plane in the reference frame" in printed
    d = json.loads(target.read_text())
    assert d["kind"] == "unknown_plane" and d["method"] == "unknown_plane"
    assert set(d["plane"]) >= {"normal", "d_mm", "std_normal_deg", "std_d_mm", "jackknife_std_d_mm"}
    assert d["residuals"]["rms_px"] <= 0.5 and d["residuals"]["rms_mm"] > 0
    assert d["dropped_frames"] == [] and len(d["inlier_frames"]) >= 95
    assert np.asarray(d["covariance"]).shape == (8, 8)
    xml = (tmp_path / "cal_plus.xml").read_text()
    assert 'From="Image" To="Probe"' in xml
