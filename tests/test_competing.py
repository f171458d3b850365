"""The competing-model check: two consistent surfaces, the shallower kept, both recorded.

Truth: a bench instance (linear probe, scales = the true calibration's) whose every frame
also shows a back face: the true line moved 4.5 mm deeper along the columns. Those lines are
explained exactly by the calibration whose translation is shifted by 4.5 mm along the image's
row axis, a second fully consistent model; noise-free, they cost less than the noisy true
lines, so RANSAC alone prefers them (checked: that is how the check could fail).
"""

import numpy as np
import pytest
from conftest import calibration_options

from planecal.estimation.options import CompetingOptions
from planecal.estimation.procedure import calibrate_sequence
from planecal.measurements.plane_lines import FrameMeasurements, SequenceMeasurements
from planecal.measurements.prior import shadowing
from planecal.scan_geometry import ScanGeometry
from planecal.simulate.instances import realistic_instance

BACK_MM = 4.5


def back_face_session(prior: bool, seed: int = 4, n_frames: int = 20, back_frames=None):
    """``back_frames``: the frames that show the back face (default: all)."""
    rng = np.random.default_rng(seed)
    inst = realistic_instance(rng, n_frames=n_frames, noise_px=0.0)
    geo = ScanGeometry("linear", inst.truth.scale.copy(), face_row=0.0)
    shift = np.array([0.0, BACK_MM / inst.truth.scale[1]])
    frames = []
    for i, (plane, seg) in enumerate(zip(inst.planes, inst.segments)):
        front = seg + rng.normal(scale=0.6, size=(2, 2))  # the surface: a rougher echo
        back = seg + shift  # the back face: a clean specular line, brighter
        S, w = np.array([front, back]), np.array([1.0, 1.4])
        if back_frames is not None and i not in back_frames:
            S, w = S[:1], w[:1]
        pts = [s[0] + np.linspace(0, 1, 20)[:, None] * (s[1] - s[0]) for s in S]
        frames.append(FrameMeasurements(i, plane[None], S, w, pts, shadowing(S, w, geo)[0] if prior else None))
    return inst, SequenceMeasurements("s", "single_plane", frames, geometry=geo)


def offset_along_rows(cal, truth):
    """Signed shift (mm) of cal's image origin from the truth's along the truth's row axis."""
    return float((cal.translation - truth.translation) @ truth.rotation[:, 1])


def test_without_prior_and_check_ransac_takes_the_back_face():
    inst, meas = back_face_session(prior=False)
    out = calibrate_sequence(meas, options=calibration_options(refine_points="endpoints", threshold_px=3.0, competing=CompetingOptions(enabled=False)))
    assert offset_along_rows(out.calibration, inst.truth) == pytest.approx(-BACK_MM, abs=0.3)
    assert all(c == 1 for _, c, _ in out.inliers)


@pytest.mark.parametrize("prior", [False, True])
def test_check_keeps_the_shallower_surface_and_records_both(prior):
    inst, meas = back_face_session(prior=prior)
    out = calibrate_sequence(meas, options=calibration_options(refine_points="endpoints", threshold_px=3.0))
    # the front face, within the noise of 20 frames
    assert abs(offset_along_rows(out.calibration, inst.truth)) < 0.3
    assert np.linalg.norm(out.calibration.translation - inst.truth.translation) < 1.0
    assert all(c == 0 for _, c, _ in out.inliers)
    rec = out.diagnostics["competing_models"]
    assert rec["found"] and len(rec["models"]) == 2
    kept = [m for m in rec["models"] if m["kept"]]
    other = [m for m in rec["models"] if not m["kept"]]
    assert len(kept) == 1 and len(other) == 1
    # without the prior RANSAC's own model is the back face and the check replaces it
    assert kept[0]["role"] == ("ransac" if prior else "competitor")
    assert kept[0]["inlier_frames"] == other[0]["inlier_frames"] == list(range(20))
    assert other[0]["cost_px2"] < kept[0]["cost_px2"]  # the back face is the cheaper model
    assert rec["offset_mm"] == pytest.approx(BACK_MM, abs=0.3)  # a uniform shift of the image
    assert rec["depth_offset"] == pytest.approx(BACK_MM, abs=0.3) and rec["depth_unit"] == "mm"
    np.testing.assert_allclose(np.array(other[0]["translation"]) - np.array(kept[0]["translation"]),
                               -BACK_MM * inst.truth.rotation[:, 1], atol=0.4)
    assert rec["line_angle_deg"] < 0.5  # the back face runs parallel to the surface
    if prior:  # RANSAC's own model is the front face: the physics confirms it, information only
        assert rec["resolved"] is True and "a back face or a reverberation" in rec["note"]
        assert not any("two consistent surfaces" in w for w in out.warnings)
    else:  # RANSAC's own model was the back face: the data left the choice open
        assert rec["resolved"] is False
        assert any(w.startswith("two consistent surfaces: RANSAC's best model was the deeper one") for w in out.warnings)


def test_no_competitor_among_random_wrong_lines():
    rng = np.random.default_rng(8)
    inst = realistic_instance(rng, n_frames=20, noise_px=0.3, outlier_fraction=0.5)
    frames = []
    for f in np.unique(inst.frames):
        k = np.flatnonzero(inst.frames == f)
        S = inst.segments[k]
        pts = [s[0] + np.linspace(0, 1, 20)[:, None] * (s[1] - s[0]) for s in S]
        frames.append(FrameMeasurements(int(f), inst.planes[k[:1]], S, np.ones(len(k)), pts))
    out = calibrate_sequence(SequenceMeasurements("s", "single_plane", frames), options=calibration_options(refine_points="endpoints", threshold_px=3.0))
    rec = out.diagnostics["competing_models"]
    assert rec["found"] is False and rec["models"] == []
    assert not any("two consistent surfaces" in w for w in out.warnings)
    np.testing.assert_array_equal(sorted(out.inlier_frames), np.unique(inst.frames[inst.inlier]))


def test_a_consistent_echo_above_the_surface_is_taken_and_recorded():
    """The prior's known limit: a consistent, strong, parallel echo 3 mm *above* the true
    surface in every frame (a membrane over the phantom) is taken for the surface. To the data
    it is a surface with its back face, so it is recorded as information (the note in the
    record and the report), not warned about; the remedy the documentation gives, switching the
    prior and the check off, returns the true plane."""
    rng = np.random.default_rng(5)
    inst = realistic_instance(rng, n_frames=20, noise_px=0.0)
    geo = ScanGeometry("linear", inst.truth.scale.copy(), face_row=0.0)
    up = np.array([0.0, -3.0 / inst.truth.scale[1]])
    frames = []
    for i, (plane, seg) in enumerate(zip(inst.planes, inst.segments)):
        S = np.array([seg, seg + up + rng.normal(scale=0.6, size=(2, 2))])
        w = np.array([1.0, 1.2])
        pts = [s[0] + np.linspace(0, 1, 20)[:, None] * (s[1] - s[0]) for s in S]
        frames.append(FrameMeasurements(i, plane[None], S, w, pts, shadowing(S, w, geo)[0]))
    meas = SequenceMeasurements("s", "single_plane", frames, geometry=geo)
    out = calibrate_sequence(meas, options=calibration_options(refine_points="endpoints", threshold_px=3.0))
    assert offset_along_rows(out.calibration, inst.truth) == pytest.approx(3.0, abs=0.3)  # the membrane
    rec = out.diagnostics["competing_models"]
    assert rec["depth_offset"] == pytest.approx(3.0, abs=0.3)
    assert rec["resolved"] is True and "3.0 mm deeper" in rec["note"]
    plain = SequenceMeasurements("s", "single_plane", [
        FrameMeasurements(f.id, f.planes, f.segments, f.scores, f.points) for f in frames], geometry=geo)
    off = calibrate_sequence(plain, options=calibration_options(refine_points="endpoints", threshold_px=3.0, competing=CompetingOptions(enabled=False)))
    assert abs(offset_along_rows(off.calibration, inst.truth)) < 0.2


def oblique_surface_session(seed: int = 6, n_frames: int = 20, angle_deg: float = 15.0, deeper_mm: float = 4.0):
    """Every frame shows the true surface (a clean line) and a second, noisier line that is the
    same plane under another calibration: the true one turned by ``angle_deg`` in the image
    plane about the image centre and moved ``deeper_mm`` along its rows. Both are fully
    consistent models; the second is deeper but not parallel to the first: not a back face
    or a reverberation."""
    from planecal.calibration import Calibration
    from planecal.geometry import clip_line_to_image, rotvec_to_matrix

    rng = np.random.default_rng(seed)
    inst = realistic_instance(rng, n_frames=n_frames, noise_px=0.0)
    T = inst.truth
    R = T.rotation @ rotvec_to_matrix(np.radians(angle_deg) * np.array([0.0, 0.0, 1.0]))
    centre = T.image_to_marker(np.array([[320.0, 240.0]]))[0]
    other = Calibration(R, T.translation, T.scale)
    other = Calibration(R, T.translation + centre - other.image_to_marker(np.array([[320.0, 240.0]]))[0]
                        - deeper_mm * T.rotation[:, 1], T.scale)  # the plane's image moves down
    geo = ScanGeometry("linear", T.scale.copy(), face_row=0.0)
    frames = []
    for i, (plane, seg) in enumerate(zip(inst.planes, inst.segments)):
        S, w = [seg], [1.4]
        b = clip_line_to_image(other.plane_to_image_line(plane), (640, 480), margin=5.0)
        if b is not None:
            S.append(b + rng.normal(scale=0.6, size=(2, 2)))
            w.append(1.0)
        S, w = np.array(S), np.array(w)
        pts = [s[0] + np.linspace(0, 1, 20)[:, None] * (s[1] - s[0]) for s in S]
        frames.append(FrameMeasurements(i, plane[None], S, w, pts, shadowing(S, w, geo)[0]))
    return inst, SequenceMeasurements("s", "single_plane", frames, geometry=geo)


def test_a_competing_surface_is_a_reason_only_when_the_data_leave_the_choice_open():
    """The branches of :func:`planecal.trust.competing.judge_competitor`. Resolved (a note, not
    a warning, confident): RANSAC's own front face kept and the back face deeper and parallel,
    whether it explains all 20 frames ("tie") or 14 ("fewer"). Open (a warning and a reason):
    RANSAC's own model was the back face and was replaced ("swap", no prior), or the other
    surface is deeper but 15 deg off parallel ("oblique"); switch: with a near-parallel bound of
    30 deg the oblique one counts as resolved."""
    from planecal.trust.competing import judge_competitor

    kw = dict(refine_points="endpoints", threshold_px=3.0, uncertainty=False)
    cases = {"swap": back_face_session(prior=False)[1], "tie": back_face_session(prior=True)[1],
             "fewer": back_face_session(prior=True, back_frames=set(range(14)))[1],
             "oblique": oblique_surface_session()[1]}
    out = {k: calibrate_sequence(m, options=calibration_options(**kw)) for k, m in cases.items()}
    roles = {k: [(x["role"], x["kept"], len(x["inlier_frames"])) for x in o.diagnostics["competing_models"]["models"]]
             for k, o in out.items() if k != "oblique"}
    assert roles == {"swap": [("ransac", False, 20), ("competitor", True, 20)],
                     "tie": [("ransac", True, 20), ("competitor", False, 20)],
                     "fewer": [("ransac", True, 20), ("competitor", False, 14)]}
    for k in ("swap", "oblique"):
        rec = out[k].diagnostics["competing_models"]
        assert rec["found"] and rec["resolved"] is False
        assert out[k].diagnostics["confident"] is False
        assert any(r.startswith("two consistent surfaces") for r in out[k].diagnostics["reasons"])
    assert "RANSAC's best model was the deeper one" in out["swap"].diagnostics["competing_models"]["open_because"]
    rec = out["oblique"].diagnostics["competing_models"]
    assert rec["models"][0]["kept"] and 10.0 < rec["line_angle_deg"] < 20.0
    assert "not a back face or a reverberation" in rec["open_because"]
    for k in ("tie", "fewer"):
        rec = out[k].diagnostics["competing_models"]
        assert rec["resolved"] is True and rec["note"]
        assert not any("two consistent surfaces" in w for w in out[k].warnings)
        assert out[k].diagnostics["confident"] is True, out[k].diagnostics["reasons"]
    arr = cases["oblique"].arrays()
    inl = np.array([(int(f), int(c)) in {(a, b) for a, b, _ in out["oblique"].inliers}
                    for f, c in zip(arr.frames, arr.line_ids)])
    base = {k: v for k, v in rec.items() if k not in ("resolved", "line_angle_deg", "open_because", "note")}
    assert judge_competitor(base, arr, inl, max_angle_deg=30.0)[0]["resolved"] is True


def test_the_competing_search_uses_ransacs_solver():
    """A known-scale RANSAC (3-frame solver) looks for its competitor with the same solver and
    the 3-frame sample's budget, not with the 4-frame free-scale solver (switch: the check off,
    the solver is called only by the first search)."""
    from planecal.estimation.baselines import known_scale_solver
    from planecal.estimation.competing import search_budget

    inst, meas = back_face_session(prior=True)
    base = known_scale_solver(inst.truth.scale * 1.01)  # a nominal scale 1 % off

    def run(enabled):
        calls = []

        def solver(planes, segments):
            calls.append(planes.shape[1])
            return base(planes, segments)

        out = calibrate_sequence(meas, solver=solver, sample_size=3, options=calibration_options(refine_points="endpoints", threshold_px=3.0, uncertainty=False, competing=CompetingOptions(enabled=enabled)))
        return out, calls

    out, calls = run(True)
    _, calls_off = run(False)
    rec = out.diagnostics["competing_models"]
    assert rec["found"] and set(calls) == {3}
    assert len(calls) > len(calls_off)  # the second search drew its samples with this solver
    arr = meas.arrays()
    used = {(f, c) for f, c, _ in out.inliers}
    free = np.array([(int(f), int(c)) not in used for f, c in zip(arr.frames, arr.line_ids)])
    assert rec["budget"] == search_budget(arr, free, 20, 0.5, 0.999, sample_size=3)
    assert rec["budget"] < search_budget(arr, free, 20, 0.5, 0.999)


@pytest.mark.parametrize("prior", [False, True])
def test_reusing_ransacs_search_changes_no_decision(prior):
    """The competing-model search on RANSAC's own measurement set, scorer and kept hypotheses
    (``ransac_result``) against the same search rebuilt from the measurement arrays: the same
    competitor and record. Without the prior RANSAC's kept hypotheses hold the front surface,
    which then seeds the second search; with it they do not (the back-face lines are demoted)."""
    from dataclasses import replace

    from planecal.estimation.competing import check_competing
    from planecal.estimation.options import RansacOptions
    from planecal.robust import ransac

    inst, meas = back_face_session(prior=prior)
    arr = meas.arrays()
    # an unusable candidate first (no end points), so that the usable set is not the arrays
    arr = replace(arr, planes=np.r_[arr.planes[:1], arr.planes], segments=np.r_[np.full((1, 2, 2), np.nan), arr.segments],
                  frames=np.r_[arr.frames[:1], arr.frames], line_ids=np.r_[9, arr.line_ids],
                  plane_ids=np.r_[0, arr.plane_ids], points=[np.zeros((0, 2))] + list(arr.points),
                  sampleable=np.r_[True, arr.sampleable])
    ro = RansacOptions(threshold_px=3.0)
    res = ransac(arr.planes, arr.segments, frames=arr.frames, line_ids=arr.line_ids, plane_ids=arr.plane_ids,
                 sample_mask=arr.sampleable, options=ro)
    rebuilt = check_competing(arr, res.calibration, res.inliers, ransac_options=ro, geometry=meas.geometry)
    reused = check_competing(arr, res.calibration, res.inliers, ransac_options=ro, geometry=meas.geometry,
                             ransac_result=res)
    for rec in (rebuilt.record, reused.record):
        assert rec["found"] and [m["kept"] for m in rec["models"]] == ([False, True] if not prior else [True, False])
    a, b = rebuilt.record, reused.record
    assert [m["inlier_frames"] for m in a["models"]] == [m["inlier_frames"] for m in b["models"]]
    np.testing.assert_allclose(a["offset_mm"], b["offset_mm"], atol=1e-3)
    np.testing.assert_array_equal(rebuilt.inliers, reused.inliers)
    # the first search's kept hypotheses: nearer the competitor than half the two surfaces'
    # 4.5 mm (over the image) only without the prior
    from planecal.calibration import Calibration
    from planecal.evaluation.accuracy import calibration_error

    comp = Calibration.from_dict([m for m in b["models"] if m["role"] == "competitor"][0])
    R, t, s, _ = res.search.kept_hypotheses()
    gap = min(calibration_error(Calibration(*h), comp).mapping_rms_mm for h in zip(R, t, s))
    assert (gap < BACK_MM / 2) is (not prior), gap


def test_a_baseline_method_that_gives_no_calibration_is_a_result_not_a_warning(monkeypatch, caplog):
    """The study's baselines (linear and LM on every candidate) fail on some trials by design:
    the methods rule logs how many and why at INFO (the figure's legend counts them), not as a
    warning whose remedy ("vary the probe's rotation") is no action on a good session."""
    import logging
    from types import SimpleNamespace

    import planecal.study.methods as methods

    refusal = "the measurements do not determine the calibration: vary the probe's rotation about all three axes"
    monkeypatch.setattr(methods, "estimate_methods", lambda *a, **k: [
        {"method": "lm_all", "status": "failed", "reason": refusal}, {"method": "minimal_ransac", "status": "ok"}])
    meas = {"single_plane": SimpleNamespace(kind="single_plane")}
    rows = [{"sequence": "single_plane", "n_frames": 10, "trial": 0, "time_ms": 1.0}]
    with caplog.at_level(logging.INFO, logger="planecal.study"):
        methods.dataset_methods(meas, rows, rows, None)
    ours = [r for r in caplog.records if "lm_all N=10" in r.getMessage()]
    assert len(ours) == 1 and ours[0].levelno == logging.INFO and refusal in ours[0].getMessage(), \
        [(r.levelname, r.getMessage()) for r in caplog.records]
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
