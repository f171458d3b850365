"""``confident`` means verified: every declared number is known well enough or checked by the data.

Motion-level sessions (``declared_session``: the simulator's set-up, motion and truth, echo points
on the true lines) with the default motion and with the smaller one of the issue (heading
+-15 deg, tilts scaled alike: +-9.4 and +-7.7 deg). The truth says how far off each calibration
is; the switches are the calibration without the basis's reasons (the issue's silent 7 mm).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from declared_session import declared_session, mapped_rms_mm

from planecal.estimation.procedure import calibrate_sequence
from planecal.trust.consistency import _tests, detectable_tilt_deg

MEASURED = {"probe_square_tolerance_mm": 0.014, "phantom_square_tolerance_mm": 0.011}  # 0.1 mm across 7 / 9 squares


def _basis(out):
    return {r["number"]: r for r in out.diagnostics["accuracy_basis"]["numbers"]}


@pytest.mark.parametrize("seed", [31, 32])
def test_a_board_error_the_motion_cannot_check_is_not_confident(seed):
    """The issue's case: less tilting, the floor board 1 % off. The plane test cannot see it
    (it catches 2-5 % on this motion), the calibration is ~7 mm off; it used to be confident."""
    meas, decl, truth = declared_session(30, seed, heading_deg=15.0, phantom=1.01)
    out = calibrate_sequence(meas, declared=decl)
    assert mapped_rms_mm(out.calibration, truth) > 5.0
    assert out.diagnostics["consistent"] is True  # nothing contradicts it ...
    assert out.diagnostics["confident"] is False  # ... but nothing verified it either
    floor = _basis(out)["markers.floor.square_mm"]
    assert floor["status"] == "unverified" and floor["detectable"] > 1.0 and floor["cost_mm"] > 5.0
    reason = next(r for r in out.diagnostics["reasons"] if "markers.floor.square_mm" in r)
    assert reason.startswith("this motion cannot check the floor board's printed scale")
    assert f"would move the calibration {floor['cost_mm']:.1f} mm unseen" in reason
    assert "square_tolerance_mm" in reason and "tilt the probe about" in reason


@pytest.mark.parametrize("seed", [33, 37])
def test_small_tilts_with_the_boards_measured_are_confident(seed):
    """Right numbers on the small motion: nominal boards cannot be verified (not confident, for
    that reason only); declared as measured to 0.1 mm across the board, confident and right."""
    meas, decl, truth = declared_session(30, seed, heading_deg=15.0)
    out = calibrate_sequence(meas, declared=decl)
    assert mapped_rms_mm(out.calibration, truth) < 1.0
    assert out.diagnostics["confident"] is False
    assert out.diagnostics["reasons"] and all(r.startswith("this motion cannot check") for r in out.diagnostics["reasons"])
    out = calibrate_sequence(meas, declared=replace(decl, **MEASURED))
    assert out.diagnostics["confident"] is True and out.warnings == ()
    b = _basis(out)
    assert b["markers.floor.square_mm"]["status"] == "measured" and b["markers.floor.square_mm"]["declared_measured"]
    assert b["markers.floor.square_mm"]["cost_mm"] < 1.0


def test_the_default_motion_verifies_the_boards_and_the_plane():
    """The default motion (30 frames): the plane test catches a 1 % board error and a 0.5 deg
    normal; the offset's plausible 0.5 mm costs less than the tolerance."""
    meas, decl, truth = declared_session(30, 35)
    out = calibrate_sequence(meas, declared=decl)
    assert out.diagnostics["confident"] is True and out.warnings == ()
    b = _basis(out)
    for number in ("markers.floor.square_mm", "markers.probe.square_mm", "phantoms.floor.planes[0] normal"):
        assert b[number]["status"] == "verified" and b[number]["checked_by"] == "the plane test", number
        assert b[number]["detectable"] <= b[number]["tolerance"] and b[number]["cost_mm"] > 1.0
    d = b["phantoms.floor.planes[0] d"]
    assert d["status"] == "within tolerance" and d["cost_mm"] < 1.0 and d["tolerance"] == 0.5
    assert b["markers.*.square_mm (every board together)"]["checked_by"] == "the axial scale"


def test_the_summary_and_the_report_list_what_the_accuracy_rests_on():
    """``planecal calibrate``'s summary and diagnostics.md: each number, its tolerance, its cost."""
    from planecal.cli.calibrate import format_diagnostics
    from planecal.trust.report import diagnostics_markdown

    meas, decl, truth = declared_session(30, 33, heading_deg=15.0)
    out = calibrate_sequence(meas, declared=replace(decl, probe_square_tolerance_mm=0.014))
    printed = "\n".join(format_diagnostics(out))
    md = diagnostics_markdown({"single_plane": {**out.to_dict(), "kind": "single_plane"}}, "x")
    for text in (printed, md):
        assert "what the accuracy rests on" in text
        assert "markers.probe.square_mm 10: +-0.14 % declared measured, costs 0.6" in text and "taken as declared" in text
        assert "markers.floor.square_mm 12: +-1 % plausible, not measured, costs 6." in text and "NOT VERIFIED" in text
        assert "phantoms.floor.planes[0] d 0: +-0.5 mm plausible, not measured, costs 0.50 mm; within the tolerance" in text


def test_a_declared_tolerance_too_loose_for_the_motion_is_a_reason():
    """A board declared as measured to 0.05 mm (0.4 %): on the small motion that costs more than
    1 mm and the plane test cannot check it: a reason naming the tolerance needed."""
    meas, decl, truth = declared_session(30, 33, heading_deg=15.0)
    out = calibrate_sequence(meas, declared=replace(decl, probe_square_tolerance_mm=0.014, phantom_square_tolerance_mm=0.05))
    b = _basis(out)["markers.floor.square_mm"]
    assert b["declared_measured"] and b["tolerance"] == pytest.approx(100 * 0.05 / 12) and b["status"] == "unverified"
    reason = next(r for r in out.diagnostics["reasons"] if "markers.floor.square_mm" in r)
    assert "declared to +-0.42 %" in reason and "square_tolerance_mm to +-0.017 mm" in reason


def test_the_tilt_remedy_lets_the_plane_test_check_the_board():
    """The remedy "tilt the probe about f x as far": the same seed's motion with its tilts f times
    larger catches a 1 % board error (the offset's std falls as 1 / tilt^2)."""
    meas, decl, truth = declared_session(30, 36, heading_deg=15.0)
    out = calibrate_sequence(meas, declared=decl)
    reason = next(r for r in out.diagnostics["reasons"] if "markers.floor.square_mm" in r)
    f = float(reason.split("tilt the probe about ")[1].split(" x as far")[0])
    assert 1.2 < f < 3.0
    meas2, decl2, _ = declared_session(30, 36, heading_deg=min(15.0 * f, 35.0))
    again = _basis(calibrate_sequence(meas2, declared=decl2))["markers.floor.square_mm"]
    assert again["detectable"] < 1.25  # the 1/tilt^2 law, within the jackknife's scatter


def test_the_detectable_tilt_is_caught_at_95_percent():
    """A second computation of the tilt test's power: draws of the estimated tilt around a true
    tilt of the stated detectable size, through the test itself (:func:`_tests`), with the
    covariance known; at least 95 % are caught."""
    rng = np.random.default_rng(5)
    C3 = np.diag([np.radians(0.04) ** 2, np.radians(0.025) ** 2, 1.0])
    C3[0, 1] = C3[1, 0] = 0.3 * np.radians(0.04) * np.radians(0.025)
    F, alpha = 30, 0.01
    entry = {"tilt_cov_rad2": C3[:2, :2].tolist(), "tilt_axes": np.eye(3)[:, :2].tolist(), "n_replicates": F}
    for direction in ([1, 0, 0], [0, 1, 0], [np.sqrt(0.5), np.sqrt(0.5), 0]):
        det = detectable_tilt_deg(entry, direction, alpha)
        e = np.asarray(direction, float)[:2]
        hits = 0
        for _ in range(2000):
            q = np.concatenate([np.radians(det) * e, [0.0]]) + rng.multivariate_normal(np.zeros(3), C3)
            hits += _tests(np.concatenate([_shrink(q[:2]), [0.0]]), C3, F, alpha)["contradicted"]
        assert 0.95 <= hits / 2000 < 0.9999, (direction, det, hits)


def _shrink(tilt):
    from planecal.trust.consistency import TILT_ALLOWANCE_DEG

    t = np.linalg.norm(tilt)
    return tilt * max(t - np.radians(TILT_ALLOWANCE_DEG), 0.0) / t
