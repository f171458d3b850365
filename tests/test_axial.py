"""The axial scale as a check: every board printed at one wrong scale, which the plane test cannot see.

Motion-level sessions (``declared_session``) whose probe and floor boards are both declared 1 %
off (every tracked translation scales alike: the camera sees the whole scene 1 % too large, the
boards' ratio is right). The truth says the calibration is ~2.3 mm off; the plane test passes.
The switch: the check's margin rule off, where the same session is confident.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
from declared_session import declared_session, mapped_rms_mm

from planecal.estimation.procedure import calibrate_sequence
from planecal.trust.axial import (
    AXIAL_MARGIN,
    axial_scale_check,
    estimate_speed_m_s,
    predicted_axial_scale,
    water_temperature_c,
)

MEASURED = {"probe_square_tolerance_mm": 0.014, "phantom_square_tolerance_mm": 0.011}


@pytest.mark.parametrize("factor, seed", [(0.99, 41), (1.01, 42)])
def test_every_board_scaled_together_is_caught_by_the_axial_scale(factor, seed):
    meas, decl, truth = declared_session(30, seed, probe=factor, phantom=factor)
    out = calibrate_sequence(meas, declared=decl)
    err = mapped_rms_mm(out.calibration, truth)
    assert 1.8 < err < 3.0
    d = out.diagnostics
    assert not d["consistency"]["planes"]["contradicted"] and d["consistent"] is True  # the plane test cannot see it
    ax = d["consistency"]["speed_of_sound"]
    assert ax["disagrees"] and ax["ratio"] == pytest.approx(factor, abs=0.004)
    assert d["confident"] is False
    reason = next(r for r in d["reasons"] if r.startswith("axial scale off"))
    for words in ("no effect on the calibration", "spacing", "every board", "Measure one square", "temperature"):
        assert words in reason, words
    # what it says every board's scale would move the calibration by is the calibration's true error
    moved = float(reason.split("it moves this calibration by ")[1].split(" mm")[0])
    assert moved == pytest.approx(err, rel=0.25)


def test_right_numbers_agree_and_a_wrong_speed_is_a_reason_only_while_the_boards_may_explain_it():
    """The default motion with right numbers: the axial scale agrees. The calibration medium
    declared at 1540 m/s (a wrong speed: the calibration does not change): a reason while the
    boards are nominal (a 3.9 % common print scale would look the same); with the boards declared
    measured it is information, and the calibration is confident (and right)."""
    meas, decl, truth = declared_session(30, 43)
    out = calibrate_sequence(meas, declared=decl)
    ax = out.diagnostics["consistency"]["speed_of_sound"]
    assert not ax["disagrees"] and abs(ax["relative"]) < AXIAL_MARGIN and out.diagnostics["confident"] is True
    wrong = replace(decl, speeds_m_s={**decl.speeds_m_s, "calibration_medium": 1540.0})
    out = calibrate_sequence(meas, declared=wrong)
    assert mapped_rms_mm(out.calibration, truth) < 1.0
    assert out.diagnostics["confident"] is False and any(r.startswith("axial scale off") for r in out.diagnostics["reasons"])
    out = calibrate_sequence(meas, declared=replace(wrong, **MEASURED))
    assert out.diagnostics["confident"] is True
    note = next(w for w in out.warnings if w.startswith("axial scale off"))
    assert "information: the boards are excluded" in note and "every board" not in note


def test_without_a_nominal_spacing_the_check_is_not_made():
    meas, decl, truth = declared_session(30, 43)
    out = calibrate_sequence(meas, declared=replace(decl, nominal_spacing_mm=None))
    ax = out.diagnostics["consistency"]["speed_of_sound"]
    assert ax["made"] is False and "cannot be compared" in ax["why"]
    every = next(r for r in out.diagnostics["accuracy_basis"]["numbers"] if r["kind"] == "every_board")
    assert every["status"] == "unverified" and "no check of the data could be made" in every["reason"]
    from planecal.trust.report import consistency_lines

    assert any("the check could not be made" in line for line in consistency_lines(out.diagnostics["consistency"]))


def test_the_prediction_is_one_function_of_the_speed_the_estimate_is_for():
    speeds = {"scanner": 1540.0, "calibration_medium": 1482.0}
    assert estimate_speed_m_s(speeds) == 1482.0
    assert predicted_axial_scale(0.30, estimate_speed_m_s(speeds), speeds["scanner"]) == pytest.approx(0.30 * 1482 / 1540)
    assert predicted_axial_scale(0.30, 1540.0, 1540.0) == 0.30  # an estimate at the scanner's own speed
    rec = axial_scale_check(0.2900, 0.0001, 0.2887)
    assert rec["ratio"] == pytest.approx(0.2900 / 0.2887) and not rec["disagrees"]  # 0.45 %: inside the margin
    assert axial_scale_check(0.2910, 0.0001, 0.2887)["disagrees"]  # 0.8 %, 23 std
    assert not axial_scale_check(0.2910, 0.0010, 0.2887)["disagrees"]  # 0.8 %, but 2.3 std


def test_water_temperature_inverts_the_speed_of_water():
    assert water_temperature_c(1482.3) == pytest.approx(20.0, abs=0.05)  # Marczak 1997 at 20 degC
    assert water_temperature_c(1465.9) == pytest.approx(15.0, abs=0.05)  # tables (Del Grosso & Mader 1972): 1465.9
    assert water_temperature_c(1496.7) == pytest.approx(25.0, abs=0.05)  # and 1496.7 m/s
    assert water_temperature_c(1540.0) is not None and water_temperature_c(1600.0) is None
