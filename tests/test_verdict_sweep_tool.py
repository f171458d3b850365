"""tools/verdict_sweep.py makes the wrong numbers it claims: every board scaled (the intrinsics
board included), the boards declared as measured, and a derived tracking equal to the tracking
stage's on the edited dataset (the validation frames and the wire phantom included).

On the suite's tiny session; the board detection is memoised (the same images are tracked twice).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

import verdict_sweep as vs  # noqa: E402

from planecal.dataset import load  # noqa: E402

pytestmark = pytest.mark.usefixtures("memoised_board_detection")


def test_every_board_scaled_and_the_derived_tracking_is_the_tracking_stages(tiny_session, tmp_path):
    from planecal.tracking import track_dataset

    dst = tmp_path / "boards"
    vs.edit_dataset(tiny_session, dst, ("boards_-1%",))
    raw0 = yaml.safe_load((tiny_session / "dataset.yaml").read_text())
    raw = yaml.safe_load((dst / "dataset.yaml").read_text())
    for k, b in raw["markers"].items():
        assert b["square_mm"] == pytest.approx(0.99 * raw0["markers"][k]["square_mm"])
    assert raw["camera"]["calibration"]["board"]["square_mm"] == pytest.approx(
        0.99 * raw0["camera"]["calibration"]["board"]["square_mm"])
    ds0, ds = load(tiny_session), load(dst)
    base = track_dataset(ds0)
    real, derived = track_dataset(ds), vs.derived_tracking(base, ds0, ds)
    # the intrinsics do not see the board's scale
    np.testing.assert_allclose(real.intrinsics.matrix, base.intrinsics.matrix, rtol=1e-5)  # the solver's convergence
    for a, b in zip(real.sequences["single_plane"].frames, derived.sequences["single_plane"].frames):
        np.testing.assert_allclose(a.planes_marker, b.planes_marker, atol=0.01)
        np.testing.assert_allclose(a.camera_from_marker, b.camera_from_marker, atol=0.01)
    for a, b in zip(real.validation.frames, derived.validation.frames):
        np.testing.assert_allclose(a.camera_from_marker, b.camera_from_marker, atol=0.01)
    for k in real.phantoms:
        np.testing.assert_allclose(real.phantoms[k].camera_from_phantom, derived.phantoms[k].camera_from_phantom, atol=0.01)
    # and the scaling is not nothing: the validation poses moved by ~1 % of the camera's distance
    moved = [np.linalg.norm(a.camera_from_marker[:3, 3] - b.camera_from_marker[:3, 3])
             for a, b in zip(base.validation.frames, derived.validation.frames)]
    assert min(moved) > 3.0


def test_declared_measured_boards_load_with_their_tolerances(tiny_session, tmp_path):
    dst = tmp_path / "measured"
    vs.edit_dataset(tiny_session, dst, ("floor_-1%",), measured=True)
    ds = load(dst)
    assert ds.markers["floor"].square_tolerance_mm == pytest.approx(0.1 / 9, abs=1e-6)
    assert ds.markers["probe"].square_tolerance_mm == pytest.approx(0.1 / 7, abs=1e-6)
    assert ds.markers["floor"].square_mm == pytest.approx(0.99 * load(tiny_session).markers["floor"].square_mm)
