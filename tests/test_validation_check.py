"""The validation frames in the verdict: the PRA against the PRA the stated uncertainty predicts.

Wire points made from the simulator's truth: motion-level calibration sessions
(``declared_session``) and validation frames of the same set-up (probe poses of the simulator's
motion), whose wire crossings are pixels of the true scan plane under the true calibration,
detected with 0.2 px of noise, with 0.1 mm of tracking error per frame and on the wire phantom's
pose (the budget the prediction states is 0.15 mm). The switches: the same calibrations without
the validation, where the 3 mm plane offset is confident.
"""

from __future__ import annotations

import numpy as np
import pytest
from declared_session import declared_session, mapped_rms_mm

from planecal.estimation.procedure import calibrate_sequence
from planecal.evaluation import SoundSpeedCorrection
from planecal.study.evaluate import ValidationPoints
from planecal.trust.validated import apply_validation
from planecal.trust.validation import check_validation, validation_line


def wire_points(truth, seed: int, *, n_frames: int = 10, per_frame: int = 16, ratio: float = 1.0,
                true_ratio: float | None = None, track_mm: float = 0.1, detect_px: float = 0.2) -> ValidationPoints:
    """Validation frames under ``truth``: the wires cross the true scan plane at a grid of pixels.

    With ``ratio`` != 1 the frames are in a medium ``true_ratio`` (default ``ratio``) times faster
    than the calibration's, shown as the paper's scale correction has it (pixels ``1 / ratio``
    of where the calibration medium puts them).
    """
    from planecal.geometry import invert_rigid
    from planecal.simulate.config import load_config
    from planecal.simulate.motion import calibration_poses
    from planecal.simulate.scene import build_setup

    cfg = load_config({})
    setup = build_setup(cfg)
    rng = np.random.default_rng(seed)
    poses = calibration_poses(setup, "single_plane", n_frames, rng, "freehand")
    true_ratio = ratio if true_ratio is None else true_ratio
    u, v = np.meshgrid(np.linspace(180, 460, 4), np.linspace(120, 420, per_frame // 4))
    uv = np.column_stack([u.ravel(), v.ravel()])
    phantom_error = rng.normal(scale=track_mm, size=3)
    cols = {k: [] for k in ("frame", "uv", "T", "p", "d")}
    for i, p in enumerate(poses):
        T = setup.camera_from_tank @ p.tank_from_probe @ invert_rigid(setup.marker_from_probe)
        X = (T[:3, :3] @ truth.image_to_marker(uv).T).T + T[:3, 3]
        n = T[:3, :3] @ truth.rotation[:, 2]
        for x in X:
            d = n + 0.3 * rng.normal(size=3)
            d /= np.linalg.norm(d)
            cols["p"].append(x - 40.0 * d + phantom_error)
            cols["d"].append(d)
        Tt = T.copy()
        Tt[:3, 3] += rng.normal(scale=track_mm, size=3)
        cols["T"] += [Tt] * len(uv)
        cols["uv"].append(uv / true_ratio + rng.normal(scale=detect_px, size=uv.shape))
        cols["frame"] += [i] * len(uv)
    V = len(cols["frame"])
    return ValidationPoints(frame=np.array(cols["frame"]), wire=np.array(["W"] * V, dtype=object),
                            uv=np.concatenate(cols["uv"]), station_from_marker=np.array(cols["T"]),
                            wire_point=np.array(cols["p"]), wire_direction=np.array(cols["d"]),
                            depth_mm=np.zeros(V), true_uv=np.full((V, 2), np.nan), true_xyz=np.full((V, 3), np.nan),
                            true_pose=np.full((V, 4, 4), np.nan))


NONE = SoundSpeedCorrection(ratio=1.0, method="none")


@pytest.mark.parametrize("seed", [51, 52, 53])
def test_a_right_calibration_is_consistent_with_its_validation(seed):
    """The prediction holds: the observed PRA is below what the stated uncertainty predicts for 95 %
    of sessions, the test passes, and the prediction is not inflated beyond ~2 x."""
    meas, decl, truth = declared_session(30, seed)
    out = calibrate_sequence(meas, declared=decl)
    rec = check_validation(out, wire_points(truth, seed + 100), NONE, basis=out.diagnostics["accuracy_basis"],
                           sens=out.sensitivity)
    assert rec["made"] and rec["consistent"] and rec["p_value"] > 0.01
    assert rec["pra_mm"] < rec["predicted_pra_p95_mm"]
    assert rec["pra_mm"] > 0.4 * rec["predicted_pra_mm"]
    assert "consistent" in validation_line(rec) and "INCONSISTENT" not in validation_line(rec)


def test_the_predicted_noise_is_the_noise():
    """The prediction's noise terms against wire points made with exactly that noise (0.15 mm of
    tracking per frame and on the wire phantom, 0.33 px = 0.1 mm of detection) under the true
    calibration (no calibration error): the mean PRA is the predicted one, session after session."""
    from dataclasses import replace

    meas, decl, truth = declared_session(20, 59)
    out = calibrate_sequence(meas, declared=decl)
    exact = replace(out, calibration=truth, uncertainty={**out.uncertainty, "cov_local": np.zeros((8, 8)).tolist()})
    ratios, ps = [], []
    for seed in range(160, 168):
        rec = check_validation(exact, wire_points(truth, seed, track_mm=0.15, detect_px=0.1 / truth.scale.mean()), NONE)
        ratios.append(rec["pra_mm"] / rec["predicted_pra_mm"])
        ps.append(rec["p_value"])
    assert 0.8 < np.mean(ratios) < 1.25 and min(ps) > 0.001, (ratios, ps)  # measured: 1.11, p 0.06-0.56


@pytest.mark.parametrize("offset, seed", [(3.0, 55), (-3.0, 58)])
def test_a_plane_offset_the_plane_test_cannot_see_is_caught_and_named(offset, seed):
    """The issue's case: a plane's d declared 3 mm off. The plane test does not catch it and the
    calibration is confident without the validation (the switch); the validation names the plane's d."""
    meas, decl, truth = declared_session(30, seed, plane=[0.0, 0.0, -1.0, offset])
    out = calibrate_sequence(meas, declared=decl)
    assert mapped_rms_mm(out.calibration, truth) > 2.5
    assert out.diagnostics["confident"] is True and out.diagnostics["consistent"] is True  # silent without it
    rec = check_validation(out, wire_points(truth, seed + 100), NONE, basis=out.diagnostics["accuracy_basis"],
                           sens=out.sensitivity)
    assert rec["made"] and not rec["consistent"] and rec["p_value"] < 0.001
    assert rec["pra_mm"] > 2.0
    best = {e["number"]: e for e in rec["explained_by"] if e["explains"]}
    assert "phantoms.floor.planes[0] d" in best
    assert best["phantoms.floor.planes[0] d"]["error"] == pytest.approx(offset, abs=0.6)
    v = apply_validation(out, rec, decl)
    assert v.diagnostics["consistent"] is False and v.diagnostics["confident"] is False
    text = next(i for i in v.diagnostics["inconsistencies"] if i.startswith("validation:"))
    assert "phantoms.floor.planes[0] d off by" in text and text in v.warnings


def test_the_validation_verifies_what_the_plane_test_cannot():
    """Small tilts: the floor board cannot be checked by the plane test; the validation catches a
    1 % error of it with probability ~1, so with a consistent validation the calibration is verified."""
    meas, decl, truth = declared_session(30, 33, heading_deg=15.0)
    out = calibrate_sequence(meas, declared=decl)
    assert any("markers.floor.square_mm" in r for r in out.diagnostics["reasons"])
    rec = check_validation(out, wire_points(truth, 133), NONE, basis=out.diagnostics["accuracy_basis"], sens=out.sensitivity)
    assert rec["consistent"] and rec["power"]["markers.floor.square_mm"] >= 0.95
    v = apply_validation(out, rec, decl)
    floor = next(r for r in v.diagnostics["accuracy_basis"]["numbers"] if r["number"] == "markers.floor.square_mm")
    assert floor["status"] == "verified" and floor["checked_by"] == "the validation"
    assert not any("markers.floor.square_mm" in r for r in v.diagnostics["reasons"])


def test_the_validation_medium_speed_is_fitted_within_its_tolerance():
    """The gel 0.5 % faster than declared (within a phantom's datasheet tolerance) raises the plain
    PRA but not the test's statistic; 4 % faster is beyond it: inconsistent."""
    meas, decl, truth = declared_session(30, 56)
    out = calibrate_sequence(meas, declared=decl)
    scale = SoundSpeedCorrection(ratio=1.03, method="scale")
    right = check_validation(out, wire_points(truth, 156, ratio=1.03), scale)
    off = check_validation(out, wire_points(truth, 156, ratio=1.03, true_ratio=1.03 * 1.005), scale)
    assert right["consistent"] and off["consistent"]
    assert off["pra_mm"] > right["pra_mm"] + 0.1 and off["statistic_mm"] < right["statistic_mm"] + 0.1
    assert off["speed_fit"] == pytest.approx(0.005, abs=0.002)
    far = check_validation(out, wire_points(truth, 156, ratio=1.03, true_ratio=1.03 * 1.04), scale)
    assert not far["consistent"] and far["speed_fit"] == pytest.approx(0.01)


def test_too_few_wire_points_are_not_tested():
    meas, decl, truth = declared_session(20, 57)
    out = calibrate_sequence(meas, declared=decl)
    pts = wire_points(truth, 157, n_frames=1, per_frame=8)
    rec = check_validation(out, pts, NONE)
    assert rec["made"] is False and "at least" in rec["why"]
    assert apply_validation(out, rec, decl).diagnostics["confident"] == out.diagnostics["confident"]
