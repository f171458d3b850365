"""The motion check before RANSAC (planecal.trust.motion): refusals of motions that cannot
determine the calibration, with the measured rotation spreads and the motion to add; no
refusal of good sessions.

Independent truth: the bound is checked against a second computation (an explicit design
matrix and a brute-force search over plane normals), against the jackknife of calibrations
actually run on the same poses, and on real PLUS recordings: the vendored single-wall sweep
(poorly but really determined: its jackknife is 2.2 mm) must pass, PLUS's near-translation
water-tank recording (largest rotation between two frames 7 deg) must be refused for its
motion, not for "no model explains ..." after 3000 RANSAC samples.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from planecal.errors import DegenerateConfigurationError, PoorlyDeterminedError
from planecal.simulate.instances import unknown_plane_session
from planecal.trust.motion import (
    MAX_MOTION_STD_MM,
    hemisphere,
    known_plane_motion,
    require_motion,
    rotation_spread,
    unknown_plane_motion,
)

# one worker runs this module, so that its module-scoped fixtures are built once
pytestmark = pytest.mark.xdist_group("motion")

DATA = Path(__file__).resolve().parents[1] / "data"
WATER_TANK = DATA / "plus-water-tank"
SINGLE_WALL = DATA / "plus-single-wall" / "SingleWallCalibrationTest.mha"


def _poses(frames):
    return np.array([f.reference_from_marker for f in frames])


def _bound_by_design_matrix(poses, normal, sigma=0.15, lever=100.0):
    """The bound from its definition: rows (R_i^T n, -n.p_i / L, 1), unknowns (tau, e L, d)."""
    T = np.asarray(poses)
    A = np.column_stack([np.einsum("fji,j->fi", T[:, :3, :3], normal), -(T[:, :3, 3] @ normal) / lever,
                         np.ones(len(T))])
    C = np.linalg.inv(A.T @ A)[:4, :4]
    return sigma * np.sqrt(np.linalg.eigvalsh(C)[-1])


def test_unknown_plane_bound_matches_its_definition_and_a_brute_force_search():
    frames, _, _ = unknown_plane_session(np.random.default_rng(5), 30, max_tilt_deg=12.0)
    a = unknown_plane_motion(_poses(frames))
    # the moment-tensor computation at the chosen normal against the explicit design matrix
    assert a.std_mm == pytest.approx(_bound_by_design_matrix(_poses(frames), a.normal), rel=1e-6)
    # the most favourable normal: no normal of a dense brute-force grid does better (to 1 %)
    brute = min(_bound_by_design_matrix(_poses(frames), n) for n in hemisphere(4000))
    assert a.std_mm <= brute * 1.01
    assert a.std_mm >= brute * 0.9


def test_bound_is_a_lower_bound_of_the_calibrations_jackknife():
    """Sessions with a per-frame tracking error of ~0.15 mm along the normal (0.1 mm per axis and
    0.03 deg): the jackknife of the calibration actually run is not below the bound (the bound
    leaves out the rotation, the scales, the plane's tilt and the segmentation)."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    from unknown_plane_coverage import with_tracking_error

    from planecal.unknown_plane import calibrate_unknown_plane

    for seed, tilt in ((1, 10.0), (2, 25.0)):
        rng = np.random.default_rng(seed)
        frames, _, _ = unknown_plane_session(rng, 40, max_tilt_deg=tilt)
        frames = with_tracking_error(frames, rng, 0.03, 0.1)
        out = calibrate_unknown_plane(frames, image_size=(640, 480)).outcome
        bound = out.diagnostics["motion"]["predicted_std_mm"]
        jk = out.uncertainty["mapped_point_std_mm"]["rms_mm"]
        assert 0.7 * bound < jk < 5 * bound, (seed, bound, jk)


@pytest.mark.parametrize("motion, words, exact", [
    ("translation", "only translates", True),
    ("about_normal", "rotates about one axis only", True),
    ("one_axis", "rotates about one axis only", True),
])
def test_degenerate_unknown_plane_motions_refused_with_spreads_and_advice(motion, words, exact):
    frames, _, _ = unknown_plane_session(np.random.default_rng(0), 30, motion=motion)
    a = unknown_plane_motion(_poses(frames))
    assert not np.isfinite(a.std_mm)
    with pytest.raises(DegenerateConfigurationError) as exc:
        require_motion(a, "seq 7 (unknown plane)")
    msg = str(exc.value)
    assert msg.startswith("seq 7 (unknown plane): the probe's motion cannot determine the calibration")
    assert words in msg and "deg" in msg and "Remedy: tilt the probe" in msg
    assert isinstance(exc.value, PoorlyDeterminedError) is not exact


def test_small_tilts_refused_as_poorly_determined_large_tilts_pass():
    """+-3 deg tilts over 40 frames: determined in principle (finite bound), but not usably."""
    small, _, _ = unknown_plane_session(np.random.default_rng(3), 40, max_tilt_deg=3.0)
    a = unknown_plane_motion(_poses(small))
    assert MAX_MOTION_STD_MM < a.std_mm < np.inf and a.cause == "small_tilts"
    with pytest.raises(PoorlyDeterminedError, match="tilts are too small"):
        require_motion(a, "here")
    good, _, _ = unknown_plane_session(np.random.default_rng(3), 40, max_tilt_deg=25.0)
    require_motion(unknown_plane_motion(_poses(good)), "here")  # no refusal


def test_rotation_spread_about_known_axes():
    """Rotations of +-s about one known axis only: the spread is that axis' RMS, about it."""
    from planecal.geometry import make_transform, rotvec_to_matrix

    axis = np.array([0.6, 0.0, 0.8])
    ang = np.radians(np.linspace(-10, 10, 41))
    R0 = rotvec_to_matrix([0.3, -0.2, 1.0])
    T = np.array([make_transform(R0 @ rotvec_to_matrix(axis * a), np.zeros(3)) for a in ang])
    s, axes = rotation_spread(T)
    assert s[0] == pytest.approx(np.degrees(np.sqrt(np.mean(ang**2))), rel=1e-6)
    assert s[1] < 1e-9 and abs(axes[:, 0] @ axis) == pytest.approx(1.0, abs=1e-9)


def test_known_plane_degenerate_motions_refused_before_ransac(monkeypatch):
    """The known plane's section 4.3 motions are refused before any sample is drawn (RANSAC
    is not called), with the condition's words and the measured tilts."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from dataclasses import replace

    from test_diagnostics import motion_session

    import planecal.estimation.procedure as proc

    def no_ransac(*a, **k):
        raise AssertionError("RANSAC ran")

    monkeypatch.setattr(proc, "ransac", no_ransac)
    for mode, words in (("translation", "kept one orientation"), ("parallel_axis", "plane intersections are parallel"),
                        ("point_rotation", "all planes pass through one point")):
        meas, _ = motion_session(mode, 12, seed=3)
        with pytest.raises(DegenerateConfigurationError) as exc:
            proc.calibrate_sequence(replace(meas, image_size=(640, 480)))
        msg = str(exc.value)
        assert "sequence single_plane, frames [" in msg and words in msg and "tilts relative to the plane" in msg, msg
        assert not isinstance(exc.value, PoorlyDeterminedError)


@pytest.mark.parametrize("n", [10, 20])
def test_good_known_plane_sessions_and_their_draws_pass(n):
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_diagnostics import motion_session

    for seed in range(1, 11):
        meas, _ = motion_session("freehand", n, seed=seed)
        arr = meas.arrays()
        a = known_plane_motion(arr.planes, arr.frames)
        assert a.std_mm < MAX_MOTION_STD_MM / 4, (seed, a.to_dict())


def test_real_single_wall_sweep_passes():
    """Poorly but really determined (jackknife 2.2 mm): not refused by the motion check."""
    from planecal.io.plus import read_sequence
    from planecal.io.plus_transforms import resolve_transform

    poses, valid, _, _ = resolve_transform(read_sequence(SINGLE_WALL), None)
    a = unknown_plane_motion(poses[valid])
    require_motion(a, "single wall")
    assert 1.0 < a.std_mm < 3.0  # measured 1.67 mm
    assert a.spread_deg[0] == pytest.approx(7.18, abs=0.01)


@pytest.fixture(scope="module")
def water_tank_recording(tmp_path_factory):
    """PLUS's WaterTankBottomTranslationCombined.igs.mha rebuilt from its two vendored buffers:
    the video frames with the tracker's ProbeToTracker and ReferenceToTracker interpolated at
    the video timestamps (as PLUS combines them; its own file's poses differ from these by at
    most 1.2 mm)."""
    from planecal.io.plus import read_sequence, write_sequence
    from planecal.tracking.interpolate import interpolate_poses

    video = read_sequence(WATER_TANK / "WaterTankBottomTranslationVideoBuffer.igs.mha")
    tracker = read_sequence(WATER_TANK / "WaterTankBottomTranslationTrackerBuffer-trimmed.igs.mha")
    transforms, valid = {}, {}
    for name in ("ProbeToTracker", "ReferenceToTracker"):
        ok = tracker.valid[name]
        transforms[name], valid[name], _ = interpolate_poses(tracker.timestamps[ok], tracker.transforms[name][ok],
                                                             video.timestamps)
    path = tmp_path_factory.mktemp("water_tank") / "WaterTankBottomTranslationCombined.igs.mha"
    return write_sequence(path, video.images, transforms, valid, timestamps=video.timestamps)


@pytest.fixture
def planecal_log_handlers():
    """Restore the planecal logger's handlers after a CLI run: its stderr handler is bound to the
    test's captured stream, which is closed once the test ends."""
    import logging

    log = logging.getLogger("planecal")
    saved = list(log.handlers)
    yield
    log.handlers[:] = saved


@pytest.mark.slow
def test_near_translation_recording_refused_for_its_motion(water_tank_recording, tmp_path, capsys,
                                                           planecal_log_handlers):
    from planecal.cli import main

    target = tmp_path / "cal.json"
    assert main(["calibrate", str(water_tank_recording), "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert "WaterTankBottomTranslationCombined.igs.mha (unknown plane): the probe's motion cannot determine" in err
    assert "tilts are too small" in err and "1.68 deg about" in err and "Remedy: tilt the probe" in err
    assert "no model explains" not in err and "detecting lines" not in err  # refused before line detection
    assert not target.exists()


@pytest.mark.slow
def test_water_tank_motion_fails_even_with_perfect_lines(water_tank_recording, monkeypatch):
    """The motion is the cause: lines drawn exactly from a calibration and a plane under the
    probe (0.3 px point noise, 0.1 mm / 0.03 deg tracking error) on the recording's real poses.
    With the motion check on, refused for the motion; switched off, the calibration's own
    jackknife refuses it (28 mm, the bound said >= 20 mm)."""
    from planecal.geometry import clip_line_to_image, invert_rigid, make_transform, rotvec_to_matrix, transform_planes
    from planecal.io.plus import read_sequence
    from planecal.io.plus_transforms import resolve_transform
    from planecal.simulate.instances import realistic_calibration
    from planecal.unknown_plane import PoseFrame, calibrate_unknown_plane

    poses, valid, _, _ = resolve_transform(read_sequence(water_tank_recording), None)
    cal = realistic_calibration()
    centre = np.array([[320.0, 240.0]])
    X = np.array([T[:3, :3] @ cal.image_to_marker(centre)[0] + T[:3, 3] for T in poses])
    n = np.mean([T[:3, :3] @ cal.rotation[:, 1] for T in poses], axis=0)
    n /= np.linalg.norm(n)
    plane = np.append(n, -n @ X.mean(0))  # across the beam at the images' mean depth
    rng = np.random.default_rng(0)
    frames = []
    for i, T in enumerate(poses):
        line = cal.plane_to_image_line(transform_planes(invert_rigid(T), plane))
        seg = clip_line_to_image(line, (640, 480), margin=2)
        pts = seg[0] + np.linspace(0.05, 0.95, 24)[:, None] * (seg[1] - seg[0])
        pts = pts + rng.normal(scale=0.3, size=(24, 1)) * line[:2] / np.hypot(*line[:2])
        err = make_transform(rotvec_to_matrix(np.radians(rng.normal(scale=0.03, size=3))), rng.normal(scale=0.1, size=3))
        frames.append(PoseFrame(i, T @ err, pts[[0, -1]][None], [pts]))
    with pytest.raises(PoorlyDeterminedError, match="motion cannot determine"):
        calibrate_unknown_plane(frames, image_size=(640, 480))
    import planecal.unknown_plane.procedure as upp

    monkeypatch.setattr(upp, "require_motion", lambda *a, **k: None)
    with pytest.raises(DegenerateConfigurationError, match="leaving out single frames moves the reconstructed points"):
        calibrate_unknown_plane(frames, image_size=(640, 480))


def test_motion_recorded_in_the_document_diagnostics():
    from planecal.unknown_plane import calibrate_unknown_plane

    frames, _, _ = unknown_plane_session(np.random.default_rng(1), 30)
    d = calibrate_unknown_plane(frames, image_size=(640, 480)).outcome.diagnostics
    m = d["motion"]
    assert m["plane_known"] is False and m["frames"] == 30 and len(m["spread_deg"]) == 3
    assert m["predicted_std_mm"] < m["limit_mm"] == MAX_MOTION_STD_MM
    assert d["rotation_spread_deg"] == pytest.approx(m["spread_deg"], abs=1e-4)
    json.dumps(d)  # JSON-ready
