"""The error budget's sources change only what they say they change."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from planecal.geometry import point_line_distance
from planecal.measurements.plane_lines import FrameMeasurements, SequenceMeasurements
from planecal.study.error_budget import click_points, with_line_noise, with_outliers

REPO = Path(__file__).resolve().parents[1]


def _sequence(n_frames=20, n_cands=3, seed=0):
    """Frames whose candidate 1 is on the line v = 200 + 0.1 u (the 'true' one)."""
    rng = np.random.default_rng(seed)
    frames, true_cand, true_lines = [], {}, {}
    line = np.array([0.1, -1.0, 200.0])
    line /= np.linalg.norm(line[:2])
    for i in range(n_frames):
        segs, pts = [], []
        for c in range(n_cands):
            off = 0.0 if c == 1 else rng.uniform(30, 80)
            u = np.linspace(50, 550, 40)
            p = np.stack([u, 200 + 0.1 * u + off], 1)
            segs.append(p[[0, -1]])
            pts.append(p)
        planes = rng.normal(size=(1, 4))
        frames.append(FrameMeasurements(i, planes, np.array(segs), np.arange(n_cands, 0, -1.0), pts))
        true_cand[i], true_lines[i] = 1, line
    return SequenceMeasurements("single_plane", "single_plane", frames), true_cand, true_lines


def test_click_changes_only_the_points_with_the_stated_spread():
    rng = np.random.default_rng(1)
    n = 4000
    top = np.stack([rng.uniform(0, 640, n), np.zeros(n)], 1)
    bottom = np.stack([rng.uniform(0, 640, n), np.full(n, 479.0)], 1)
    ct, cb = click_points(top, 480, 1.5, 1.0, seed=3), click_points(bottom, 480, 1.5, 1.0, seed=3)
    # the sample std of 2 x 4000 normal draws has a relative sd of 1 / sqrt(16000) = 0.8 %: 4 % is 5 sd
    assert np.std(ct - top) == pytest.approx(1.5, rel=0.04)
    assert np.std(cb - bottom) == pytest.approx(3.0, rel=0.04)
    np.testing.assert_array_equal(click_points(top, 480, 1.5, 1.0, seed=3), ct)  # seeded
    assert not np.array_equal(click_points(top, 480, 1.5, 1.0, seed=4), ct)
    np.testing.assert_array_equal(click_points(top, 480, 0.0, 1.0, seed=3), top)  # no click error: unchanged


def test_line_noise_changes_only_the_line_points():
    meas, _, _ = _sequence()
    noisy = with_line_noise(meas, 1.0, seed=2)
    assert [f.id for f in noisy.frames] == [f.id for f in meas.frames]
    d_pts = []
    for a, b in zip(meas.frames, noisy.frames):
        np.testing.assert_array_equal(a.planes, b.planes)
        np.testing.assert_array_equal(a.scores, b.scores)
        d_pts.append(np.concatenate([q - p for p, q in zip(a.points, b.points)]).ravel())
        assert not np.allclose(a.segments, b.segments)
    assert np.std(np.concatenate(d_pts)) == pytest.approx(1.0, rel=0.05)  # 4800 draws: relative sd 1 %, 5 % = 5 sd


@pytest.mark.parametrize("fraction", [0.0, 0.3, 0.6])
def test_outliers_make_the_stated_share_of_frames_wrong(fraction):
    meas, cand, lines = _sequence()
    out = with_outliers(meas, cand, lines, fraction, seed=5)
    n_wrong = 0
    for a, b in zip(meas.frames, out.frames):
        assert b.id == a.id
        np.testing.assert_array_equal(a.planes, b.planes)  # the planes (tracking) are untouched
        assert len(b.segments) == 1                          # one line per frame, as the paper's detector
        if np.array_equal(b.segments[0], a.segments[1]):
            np.testing.assert_array_equal(b.points[0], a.points[1])
        else:
            n_wrong += 1
            assert np.abs(point_line_distance(lines[a.id], b.segments[0])).max() > 5.0
    assert n_wrong == round(fraction * len(meas.frames))


def _paper_tracking_override():
    return yaml.safe_load((REPO / "config" / "error_budget" / "paper_tracking.yaml").read_text())


def test_paper_tracking_changes_only_the_camera_and_boards():
    """The rendered paper-like tracking: same probe motion, same ultrasound (the same scenes,
    probe and random streams), another camera and probe board."""
    from planecal.simulate.config import load_config, merge_config
    from planecal.simulate.session import Session

    base = {"session": {"n_intrinsics_images": 4, "n_single_plane": 30, "n_multi_plane": 2, "n_validation": 10}}
    variant = merge_config(load_config(base), _paper_tracking_override())
    a, b = Session(0, base), Session(0, variant, pose_config=base)
    for seq in a.poses:
        assert len(a.poses[seq]) == len(b.poses[seq])
        for x, y in zip(a.poses[seq], b.poses[seq]):
            np.testing.assert_array_equal(x.tank_from_probe, y.tank_from_probe)
            assert (x.event, x.event_param) == (y.event, y.event_param)
        for i in range(len(a.poses[seq])):
            for ra, rb in zip(a.job_rngs(seq, i), b.job_rngs(seq, i)):
                assert ra.integers(2**62) == rb.integers(2**62)
    np.testing.assert_array_equal(a.setup.marker_from_probe, b.setup.marker_from_probe)
    assert a.model.to_dict() == b.model.to_dict()
    assert a.setup.scenes.keys() == b.setup.scenes.keys()
    # what it does change
    assert not np.allclose(a.setup.K, b.setup.K)
    assert not np.allclose(a.setup.camera_from_tank, b.setup.camera_from_tank)
    assert a.setup.boards["probe"].square_mm != b.setup.boards["probe"].square_mm
    # the differences outside camera and boards are none
    diff = {k for k in a.cfg if a.cfg[k] != b.cfg[k]}
    assert diff == {"camera", "boards"}
    # without pose_config the changed camera would also change which poses are drawn
    c = Session(0, variant)
    assert any(not np.array_equal(x.tank_from_probe, y.tank_from_probe)
               for x, y in zip(a.poses["single_plane"], c.poses["single_plane"]))


def test_paper_tracking_renders_the_same_ultrasound_frame():
    from planecal.simulate.config import load_config, merge_config
    from planecal.simulate.session import Session
    from planecal.simulate.ultrasound import UltrasoundSimulator

    base = {"session": {"n_intrinsics_images": 4, "n_single_plane": 3, "n_multi_plane": 1, "n_validation": 1}}
    variant = merge_config(load_config(base), _paper_tracking_override())
    a, b = Session(0, base), Session(0, variant, pose_config=base)
    fa = a.ultrasound_frame(UltrasoundSimulator(a.model, a.cfg), "single_plane", 2)
    fb = b.ultrasound_frame(UltrasoundSimulator(b.model, b.cfg), "single_plane", 2)
    np.testing.assert_array_equal(fa.bmode, fb.bmode)


def test_the_papers_correction_is_from_water_whatever_medium_planecal_calibrates_for(tmp_path):
    """The paper calibrated in water with the 8-DOF model and scaled by c_validation / c_water
    (1527 / 1482 = 1.030). With the scan-geometry model planecal's calibrations are for the
    scanner's speed: its own correction is c_validation / c_scanner, the paper's stays 1.030 (it
    was 1527 / 1540 = 0.992 when the paper's rows took planecal's medium: a 0.9 mm 'paper's
    error' instead of its 2.9 mm on the default session)."""
    from builders import valid_doc, write_dataset

    from planecal.dataset import load
    from planecal.evaluation.options import EvaluationOptions
    from planecal.imaging.model import dataset_estimate_speed
    from planecal.study.error_budget import budget_corrections

    ds = load(write_dataset(tmp_path / "ds", valid_doc()))
    ev = EvaluationOptions().replace(speed_of_sound_correction="scale")
    for kind, ours in (("scan_geometry", 1527 / 1540), ("affine", 1527 / 1482)):
        c = budget_corrections(ds, ev, dataset_estimate_speed(ds, kind))
        assert c["ours"].ratio == pytest.approx(ours, rel=1e-12), kind
        assert c["scale"].ratio == pytest.approx(1527 / 1482, rel=1e-12) and c["scale"].method == "scale", kind
        assert c["scale_axial"].ratio == pytest.approx(1527 / 1482, rel=1e-12) and c["scale_axial"].axes == "axial", kind
