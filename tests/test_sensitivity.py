"""Sensitivity of a calibration to its declared numbers: against re-solving and against the truth.

Motion-level sessions (``declared_session``): the simulator's set-up, motion and true
calibration, echo points on the true lines. Two independent checks of the implicit
differentiation: the refinement re-run with a perturbed number (a second computation of the
same derivative), and a session whose number really is wrong (the simulator's truth: the
calibration's actual error is what the sensitivity of the right-number session predicts).
"""

from __future__ import annotations

import numpy as np
import pytest
from declared_session import declared_session, inlier_measurements, mapped_rms_mm

from planecal.estimation.procedure import calibrate_sequence
from planecal.estimation.refine import refine
from planecal.geometry import invert_rigid, transform_planes
from planecal.trust.sensitivity import sensitivity

# one worker runs this module, so that its module-scoped fixtures are built once
pytestmark = pytest.mark.xdist_group("sensitivity")


def _entry(sens, number):
    return next(e for e in sens["numbers"] if e["number"] == number)


def _replanes(decl, frames, plane_ids, *, probe=1.0, phantom=1.0, plane=None):
    """Marker-frame planes of the inliers as the tracking stage would give them with changed numbers."""
    Tp = decl.station_from_phantom.copy()
    Tp[:3, 3] *= phantom
    pl = decl.planes if plane is None else np.asarray(plane, float)[None]
    out = []
    for f, p in zip(frames, plane_ids):
        T = decl.station_from_marker[int(f)].copy()
        T[:3, 3] *= probe
        out.append(transform_planes(invert_rigid(T) @ Tp, pl[int(p)]))
    return np.array(out)


@pytest.fixture(scope="module")
def session():
    meas, decl, truth = declared_session(20, seed=11)
    out = calibrate_sequence(meas, options=None)
    return meas, decl, truth, out


def test_implicit_differentiation_matches_re_solving(session):
    """Each number's stated move against the refinement re-run with that number changed."""
    meas, decl, truth, out = session
    frames, pids, planes, pts = inlier_measurements(out, meas)
    sens = sensitivity(out.calibration, decl, frames, pids, planes, pts, meas.image_size)
    n, d = decl.planes[0, :3], decl.planes[0, 3]
    cases = {
        "markers.probe.square_mm": dict(probe=1.01),
        "markers.floor.square_mm": dict(phantom=1.01),
        "phantoms.floor.planes[0] d": dict(plane=np.concatenate([n, [d + 1.0]])),
    }
    for number, kw in cases.items():
        moved = refine(out.calibration, _replanes(decl, frames, pids, **kw), pts).calibration
        assert _entry(sens, number)["moves_mm"]["rms"] == pytest.approx(mapped_rms_mm(out.calibration, moved), rel=0.02), number
    # the worst tilt: re-solving along the stated direction gives the stated move per degree
    # (at 0.1 deg; at +-1 deg the response is 9 % non-linear either way: their mean is linear)
    e = _entry(sens, "phantoms.floor.planes[0] normal")

    def tilted_move(deg, direction):
        t = n + np.radians(deg) * np.asarray(direction)
        pl = np.concatenate([t / np.linalg.norm(t), [d]])
        return mapped_rms_mm(out.calibration, refine(out.calibration, _replanes(decl, frames, pids, plane=pl), pts).calibration)

    w = e["worst_tilt_direction"]
    assert e["moves_mm"]["rms"] == pytest.approx(10 * tilted_move(0.1, w), rel=0.02)
    assert e["moves_mm"]["rms"] == pytest.approx((tilted_move(1.0, w) + tilted_move(-1.0, w)) / 2, rel=0.03)
    # and no other tilt direction moves it more
    E = np.linalg.svd(np.eye(3) - np.outer(n, n))[0][:, :2]
    for a in np.linspace(0, np.pi, 8, endpoint=False):
        assert 10 * tilted_move(0.1, E @ [np.cos(a), np.sin(a)]) <= e["moves_mm"]["rms"] * 1.02


@pytest.mark.parametrize("number, kw", [("markers.floor.square_mm", dict(phantom=1.01)),
                                        ("markers.probe.square_mm", dict(probe=1.01))])
def test_sensitivity_predicts_the_error_of_a_wrong_number(session, number, kw):
    """A board declared 1 % larger than printed: the calibration's true error (against the
    simulator's truth) is the move the right-number session's sensitivity states."""
    meas, decl, truth, out = session
    frames, pids, planes, pts = inlier_measurements(out, meas)
    predicted = _entry(sensitivity(out.calibration, decl, frames, pids, planes, pts, meas.image_size), number)
    wrong, _, _ = declared_session(20, seed=11, **kw)
    err = mapped_rms_mm(calibrate_sequence(wrong).calibration, truth)
    right_err = mapped_rms_mm(out.calibration, truth)
    assert err > 3.0  # the error is large ...
    assert abs(err - predicted["moves_mm"]["rms"]) < 0.05 * err + right_err  # ... and predicted


def test_the_document_states_the_largest_with_advice_and_what_is_not_used(session):
    meas, decl, truth, _ = session
    out = calibrate_sequence(meas, declared=decl)
    s = out.sensitivity
    assert out.to_dict()["sensitivity"] == s
    moves = [e["moves_mm"]["rms"] for e in s["numbers"]]
    assert moves == sorted(moves, reverse=True) and s["largest"] == s["numbers"][0]["number"]
    assert {e["number"] for e in s["numbers"]} == {"markers.probe.square_mm", "markers.floor.square_mm",
                                                   "phantoms.floor.planes[0] d", "phantoms.floor.planes[0] normal"}
    assert s["advice"].startswith(f"a {s['numbers'][0]['perturbation']} error in {s['largest']} moves this calibration by")
    assert {e["number"] for e in s["not_used"]} >= {"speed_of_sound_m_s.scanner", "speed_of_sound_m_s.calibration_medium"}
    # a floor board 1 % off moves this motion's calibration by several mm, as the issue measured
    assert 5.0 < _entry(s, "markers.floor.square_mm")["moves_mm"]["rms"] < 9.0
    assert calibrate_sequence(meas).sensitivity is None  # only with the declared numbers (not in the trials)
