"""The declared planes and boards against the data: caught when wrong, silent when right.

Motion-level sessions (``declared_session``: the simulator's set-up, motion and truth, echo
points on the true lines) whose declared numbers are right or wrong as a user would type
them: a board's square 1 % off (its PnP translations scale by the factor), a plane's normal
0.5 deg off. The switch of each test: the same session calibrated without the declared
numbers, where nothing sees the error (the goodness of fit passes).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from declared_session import declared_session, inlier_measurements, mapped_rms_mm

from planecal.estimation.procedure import calibrate_sequence
from planecal.trust.consistency import fit_planes, plane_consistency


def _plane(out):
    return out.diagnostics["consistency"]["planes"]["planes"][0]


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_right_numbers_are_not_contradicted(seed):
    """Right numbers are consistent. With 20 frames the plane test does not catch a 1 % board
    error on every motion (docs/trust.md: 1.15 % at the median), so nominal boards may leave the
    calibration not confident, for that reason alone; declared as measured, it is confident."""
    meas, decl, truth = declared_session(20, seed)
    out = calibrate_sequence(meas, declared=decl)
    e = _plane(out)
    assert out.diagnostics["consistency"]["planes"]["determined"]
    assert not e["contradicted"] and e["p_value"] > 0.01
    assert out.diagnostics["consistent"] is True
    assert all(w.startswith("this motion cannot check") and "square_mm" in w for w in out.warnings)
    assert abs(e["offset_mm"]) < 3 * e["offset_std_mm"]
    measured = replace(decl, probe_square_tolerance_mm=0.014, phantom_square_tolerance_mm=0.011)
    out = calibrate_sequence(meas, declared=measured)
    assert out.diagnostics["confident"] is True and out.diagnostics["consistent"] is True and out.warnings == ()


@pytest.mark.parametrize("kw, board, sign", [(dict(phantom=1.01), "floor", +1), (dict(phantom=0.99), "floor", -1),
                                             (dict(probe=1.01), "probe", -1), (dict(probe=0.99), "probe", +1)])
def test_a_board_one_percent_off_is_caught_and_named(kw, board, sign):
    """The issue's case: a printed square 1 % off gives a calibration 5-7 mm off with a
    passing goodness of fit (switch: without the declared numbers it stays confident). 30
    frames, as the default session (with 20 the test's power at 1 % depends on the motion)."""
    meas, decl, truth = declared_session(30, 24, **kw)
    silent = calibrate_sequence(meas)
    assert mapped_rms_mm(silent.calibration, truth) > 4.0
    assert silent.diagnostics["confident"] is True and silent.diagnostics["consistent"] is True
    out = calibrate_sequence(meas, declared=decl)
    assert out.diagnostics["confident"] is False and out.diagnostics["consistent"] is False
    e = _plane(out)
    assert e["contradicted"] and e["offset_p_value"] < 0.005 and sign * e["offset_mm"] > 0
    hit = [w for w in out.warnings if w.startswith("declared geometry contradicted")]
    assert len(hit) == 1 and "markers.floor.square_mm" in hit[0] and "markers.probe.square_mm" in hit[0]
    assert any(i.startswith("declared geometry: phantoms.floor.planes[0]") for i in out.diagnostics["inconsistencies"])
    # the explanation by the board actually wrong has the right size and sign, against the same
    # session (motion and noise) with the right numbers: the declared square is `factor` x the printed
    right = _plane(calibrate_sequence(*declared_session(30, 24)[:1], declared=declared_session(30, 24)[1]))
    number = f"markers.{board}.square_mm"
    ex = next(x for x in e["explained_by"] if x["number"] == number)
    ex0 = next(x for x in right["explained_by"] if x["number"] == number)
    factor = kw["phantom" if board == "floor" else "probe"]
    assert (1 + ex["relative"]) / (1 + ex0["relative"]) == pytest.approx(factor, abs=0.001)
    assert (ex["would_be"] < ex["value"]) == (factor > 1)


def test_a_tilted_plane_is_caught_on_its_tilt():
    n = np.array([np.radians(0.5), 0.0, 1.0])
    meas, decl, truth = declared_session(20, 25, plane=np.concatenate([n / np.linalg.norm(n), [0.0]]))
    out = calibrate_sequence(meas, declared=decl)
    e = _plane(out)
    assert e["contradicted"] and e["tilt_p_value"] < 0.005
    assert e["tilt_deg"] == pytest.approx(0.5, abs=0.05)
    assert any("tilted" in w and "from its declared normal" in w for w in out.warnings)


def test_the_free_plane_fit_agrees_with_the_unknown_plane_refinement():
    """A second implementation: ``planecal.unknown_plane`` fits calibration and plane jointly
    in the frame of the poses; with the poses phantom_from_marker, the two agree."""
    from planecal.geometry import invert_rigid
    from planecal.unknown_plane.refine import refine_unknown_plane

    meas, decl, truth = declared_session(20, 26, phantom=1.01)
    out = calibrate_sequence(meas)
    frames, pids, planes, pts = inlier_measurements(out, meas)
    fit = fit_planes(out.calibration, decl, frames, pids, pts)
    cal, free = fit.calibration, fit.declared
    poses = [invert_rigid(decl.station_from_phantom) @ decl.station_from_marker[int(f)] for f in frames]
    up = refine_unknown_plane(out.calibration, decl.planes[0], poses, pts)
    a, b = free.planes[0], up.plane * np.sign(up.plane[2] * free.planes[0][2])
    assert np.degrees(np.arccos(min(1.0, abs(a[:3] @ b[:3])))) < 0.002
    assert a[3] == pytest.approx(b[3], abs=0.02)
    assert mapped_rms_mm(cal, up.calibration) < 0.02
    # and the data's plane is the true one, not the declared: the floor board's error is undone
    assert mapped_rms_mm(out.calibration, truth) > 4.0


def test_too_few_frames_are_not_tested():
    meas, decl, truth = declared_session(6, 27, phantom=1.01)
    out = calibrate_sequence(meas, declared=decl)
    c = out.diagnostics["consistency"]["planes"]
    assert c["determined"] is False and "not determined" in c["reason"]
    assert not c["contradicted"]


def test_little_rotation_leaves_the_plane_undetermined_not_contradicted():
    """A tenth of the usual rotation: the plane's offset is not determined by the data (its
    std is large), so a right number is not contradicted and the power is stated."""
    meas, decl, truth = declared_session(20, 28, heading_deg=3.5)
    out = calibrate_sequence(meas, declared=decl)
    c = out.diagnostics["consistency"]["planes"]
    if c["determined"]:
        e = c["planes"][0]
        assert not e["contradicted"]
        assert e["offset_std_mm"] > 3.0
        assert e["detectable_offset_mm"] > 10.0


def test_consistency_cost_is_small_against_the_calibration():
    """Not a timing test: the free-plane fit takes few iterations (it starts at the solution)."""
    meas, decl, truth = declared_session(20, 29, phantom=1.01)
    out = calibrate_sequence(meas)
    frames, pids, planes, pts = inlier_measurements(out, meas)
    c = plane_consistency(out.calibration, decl, frames, pids, pts, meas.image_size)
    assert c["iterations"] <= 8


def test_the_report_opens_with_the_verdict():
    """diagnostics.md: the verdict first (INCONSISTENT, with what planecal calibrate does), then
    the sensitivity and what the data say about the declared numbers. Switch: the right
    numbers give "confident" there."""
    from planecal.trust.report import diagnostics_markdown

    def page(**kw):
        meas, decl, _ = declared_session(30, 24, **kw)
        out = calibrate_sequence(meas, declared=decl)
        return diagnostics_markdown({"single_plane": {"kind": "single_plane", **out.to_dict()}}, "d")

    md = page(phantom=1.01)
    head = md[: md.index("## single_plane")]
    assert "## Verdict" in head and "**single_plane: INCONSISTENT**" in head and "exits with status 3" in head
    body = md[md.index("## single_plane"):]
    assert "sensitivity to the declared numbers" in body and "not in the uncertainty above" in body
    assert "declared vs the data: phantoms.floor.planes[0]" in body and "CONTRADICTED" in body
    assert "power of that test" in body
    ok = page()
    assert "**single_plane: confident**" in ok[: ok.index("## single_plane")] and "CONTRADICTED" not in ok
