"""Trust diagnostics: degenerate motions refused with the right advice, good sessions silent,
inconsistent geometry flagged, few frames flagged, and the jackknife's coverage.

Fast sessions at the motion level: the simulator's own probe poses (``simulate.motion``,
every ``motion.mode``), scene and marker bracket, its true calibration (the water fit), and
for each frame the true image line of the plate's top sampled as echo points with a
segmentation-like scatter (0.5 px) and a per-frame offset of the whole line (a tracking
error of 0.1 mm). No images are rendered, so each session takes milliseconds; the image
formation is covered by the simulator's and the pipeline's tests.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import calibration_options

from planecal.errors import DegenerateConfigurationError
from planecal.estimation.procedure import calibrate_sequence
from planecal.geometry import clip_line_to_image, invert_rigid, transform_planes
from planecal.measurements.plane_lines import FrameMeasurements, SequenceMeasurements

POINT_NOISE_PX = 0.5
TRACK_NOISE_MM = 0.1


def motion_session(mode: str, n: int, seed: int, *, square_factor: float = 1.0, point_noise_px=POINT_NOISE_PX,
                   track_noise_mm=TRACK_NOISE_MM):
    """Measurements (single plane) and the true calibration of a motion-level session.

    ``square_factor`` scales the probe marker's translation in the camera as a pose solver
    does with a board whose ``square_mm`` is wrong by that factor (the whole board, hence its
    distance, scales): the planes are then expressed in a wrong marker frame.
    """
    from planecal.simulate.config import load_config
    from planecal.simulate.motion import calibration_poses
    from planecal.simulate.probe import ProbeModel, fit_calibration
    from planecal.simulate.scene import build_setup

    cfg = load_config({"motion": {"mode": mode}})
    setup = build_setup(cfg)
    model = ProbeModel.from_config(cfg)
    truth = fit_calibration(model, setup.marker_from_probe, float(cfg["speed_of_sound"]["water"])).calibration
    rng = np.random.default_rng(seed)
    poses = calibration_poses(setup, "single_plane", n, rng, mode)
    plate_top = np.array([0.0, 0.0, 1.0, -float(cfg["surfaces"]["plate_thickness_mm"])])
    plane_cam = transform_planes(setup.camera_from_tank, plate_top)
    frames = []
    for i, p in enumerate(poses):
        cam_from_marker = setup.camera_from_tank @ p.tank_from_probe @ invert_rigid(setup.marker_from_probe)
        true_plane = transform_planes(invert_rigid(cam_from_marker), plane_cam)
        tracked = cam_from_marker.copy()
        tracked[:3, 3] *= square_factor
        plane_m = transform_planes(invert_rigid(tracked), plane_cam)
        line = truth.plane_to_image_line(true_plane)
        seg = clip_line_to_image(line, (640, 480), margin=5.0)
        if seg is None:
            continue
        t = np.linspace(0, 1, 200)[:, None]
        pts = seg[0] + t * (seg[1] - seg[0])
        nrm = line[:2] / np.linalg.norm(line[:2])
        pts = pts + nrm * (rng.normal(scale=track_noise_mm / truth.scale.mean()) + rng.normal(scale=point_noise_px, size=(len(pts), 1)))
        frames.append(FrameMeasurements(id=i, planes=plane_m[None], segments=seg[None], scores=np.ones(1), points=[pts]))
    return SequenceMeasurements(name="single_plane", kind="single_plane", frames=frames), truth


DEGENERACY_WORDS = ("not determined", "poorly determined", "parallel", "one point", "one orientation")


def _degeneracy_warnings(out):
    return [w for w in out.warnings if any(k in w for k in DEGENERACY_WORDS)]


@pytest.mark.parametrize(
    "mode, problem, remedy",
    [
        ("translation", "kept one orientation", "rotate the probe between frames"),
        ("parallel_axis", "plane intersections are parallel", "rotate the probe about a second axis"),
        ("point_rotation", "one point", "scan other regions of the plane"),
    ],
)
def test_degenerate_motion_is_refused_with_advice(mode, problem, remedy):
    """Both paths: RANSAC finds every minimal sample degenerate (clean lines), and the
    observability analysis of a calibration fitted to such data (the true one here)."""
    from planecal.trust.assess import assess

    meas, truth = motion_session(mode, 12, seed=3)
    with pytest.raises(DegenerateConfigurationError) as exc:
        calibrate_sequence(replace(meas, image_size=(640, 480)), options=calibration_options(max_iterations=2000))
    msg = str(exc.value)
    assert "sequence single_plane" in msg
    assert problem in msg and remedy in msg, msg
    arr = meas.arrays()
    with pytest.raises(DegenerateConfigurationError) as exc:
        assess(truth, arr.planes, arr.points, arr.frames, where="here", image_size=(640, 480))
    msg = str(exc.value)
    assert problem in msg and remedy in msg, msg


@pytest.mark.parametrize("seed", [1, 2])
def test_good_session_raises_no_warning(seed):
    meas, truth = motion_session("freehand", 20, seed=seed)
    out = calibrate_sequence(replace(meas, image_size=(640, 480), nominal_spacing_mm=(0.3, 0.3)))
    assert out.warnings == ()
    assert out.diagnostics["confident"] is True
    assert out.diagnostics["goodness_of_fit"]["consistent"] is True
    assert all(d["status"] == "determined" for d in out.diagnostics["observability"]["directions"])


def test_wrong_square_size_triggers_goodness_of_fit_warning():
    # the switch: the same session (same seed, poses, noise) with the right and a wrong size
    right, _ = motion_session("freehand", 20, seed=4)
    wrong, _ = motion_session("freehand", 20, seed=4, square_factor=1.1)
    ok = calibrate_sequence(replace(right, image_size=(640, 480)))
    bad = calibrate_sequence(replace(wrong, image_size=(640, 480)))
    assert ok.diagnostics["goodness_of_fit"]["consistent"] is True
    assert bad.diagnostics["goodness_of_fit"]["consistent"] is False
    assert any("square size" in w for w in bad.warnings)
    assert bad.diagnostics["confident"] is False


def test_few_frames_say_the_uncertainty_is_not_trustworthy():
    meas, truth = motion_session("freehand", 5, seed=5)
    out = calibrate_sequence(replace(meas, image_size=(640, 480)))
    assert out.diagnostics["uncertainty_trust"]["trustworthy"] is False
    assert any("not trustworthy" in w for w in out.warnings)
    assert out.diagnostics["confident"] is False


def _inlier_data(out, meas):
    fr = {f.id: f for f in meas.frames}
    planes = np.array([fr[f].planes[q] for f, c, q in out.inliers])
    pts = [fr[f].points[c] for f, c, q in out.inliers]
    return planes, pts, np.array([f for f, _, _ in out.inliers])


def _jackknife_disagreement(a, b, cal, grid):
    """Largest relative differences between two jackknife results: per-parameter std, mapped-point
    std (p50, p95) and the worst direction's mapped-point std (what "poorly determined" judges)."""
    from planecal.trust.metric import mapping_metric

    std = max(abs(a["std"][k] / b["std"][k] - 1) for k in a["std"])
    point = max(abs(a["point_error_mm"][q] / b["point_error_mm"][q] - 1) for q in ("p50", "p95"))
    L = np.linalg.cholesky(mapping_metric(cal, grid))
    worst = [np.linalg.eigvalsh(L.T @ np.asarray(u["cov_local"]) @ L)[-1] for u in (a, b)]
    return std, point, abs(np.sqrt(worst[0] / worst[1]) - 1)


#: The one-step jackknife's agreement with LM refits of every replicate (stated tolerance):
#: per-parameter std within 5 %, the mapped-point std (p50, p95) and the worst direction within 2 %.
ONE_STEP_TOLERANCE = {"std": 0.05, "point": 0.02, "worst direction": 0.02}


def test_jackknife_one_step_matches_lm_refits():
    """The default (one Gauss-Newton step per deleted frame from the all-frame blocks, LM refits
    where the step is not trusted) against a full LM refit of every replicate, on sessions of 6 to
    20 frames. The switch: the plain step everywhere (no refits) misses the tolerance on the
    6-frame sessions, where deleting a frame moves the solution far (the check can fail)."""
    from planecal.trust.metric import image_grid
    from planecal.trust.uncertainty import jackknife

    g = image_grid((640, 480))
    plain_worst = 0.0
    for n, seed in [(6, 300), (6, 301), (6, 302), (8, 303), (12, 304), (20, 305), (20, 306)]:
        meas, _ = motion_session("freehand", n, seed=seed)
        out = calibrate_sequence(replace(meas, image_size=(640, 480)), options=calibration_options(uncertainty=False))
        planes, pts, frames = _inlier_data(out, meas)
        ref = jackknife(out.calibration, planes, pts, frames, g, refit="lm")
        got = jackknife(out.calibration, planes, pts, frames, g)
        assert got["n_replicates"] == ref["n_replicates"] and got["failed_frames"] == ref["failed_frames"]
        for (name, tol), err in zip(ONE_STEP_TOLERANCE.items(), _jackknife_disagreement(got, ref, out.calibration, g)):
            assert err <= tol, (n, seed, name, err)
        if n == 6:
            plain = jackknife(out.calibration, planes, pts, frames, g, refit="gauss_newton")
            plain_worst = max(plain_worst, max(_jackknife_disagreement(plain, ref, out.calibration, g)))
    assert plain_worst > 0.1, plain_worst


def test_jackknife_lm_on_moments_equals_refine_on_points(monkeypatch):
    """Every replicate refitted (the step trusted nowhere): the LM on the lines' moments gives the
    replicates of :func:`planecal.refine.refine` on the points to 1e-5 (both stop at a relative
    cost decrease of 1e-10)."""
    import planecal.trust.uncertainty as unc
    from planecal.trust.metric import image_grid

    g = image_grid((640, 480))
    meas, _ = motion_session("freehand", 10, seed=307)
    out = calibrate_sequence(replace(meas, image_size=(640, 480)), options=calibration_options(uncertainty=False))
    planes, pts, frames = _inlier_data(out, meas)
    ref = unc.jackknife(out.calibration, planes, pts, frames, g, refit="lm")
    monkeypatch.setattr(unc, "MAX_STEP", -1.0)
    got = unc.jackknife(out.calibration, planes, pts, frames, g)
    assert got["n_refit"] == got["n_replicates"] == ref["n_replicates"]
    assert max(_jackknife_disagreement(got, ref, out.calibration, g)) < 1e-5


def test_line_moments_give_the_refinement_residuals_and_jacobian():
    """Per line: sum of squares, J^T r and J^T J from the moments against
    ``residuals_and_jacobian`` on the points (a second implementation), with non-finite points and
    an unusable plane left out as ``stack_lines`` leaves them out; the vectorised thinning selects
    the points ``thin`` selects."""
    from planecal.estimation.line_moments import LineMoments, line_blocks, line_terms, thin, thin_index
    from planecal.estimation.refine import residuals_and_jacobian, stack_lines
    from planecal.simulate.instances import realistic_instance

    rng = np.random.default_rng(11)
    inst = realistic_instance(rng, n_frames=12)
    pts = []
    for s in inst.segments:  # a whole-line offset and a point scatter
        m = int(rng.integers(2, 300))
        pts.append(np.linspace(s[0], s[1], m) + rng.normal(scale=0.5, size=(1, 2)) + rng.normal(scale=0.5, size=(m, 2)))
    pts[3][5] = np.nan
    planes = inst.planes.copy()
    planes[7] = np.nan
    cal = inst.truth
    lm = LineMoments.from_points(planes, pts)
    assert 7 not in lm.index.tolist() and len(lm) == len(planes) - 1
    cost, grad, H = line_blocks(lm, line_terms(cal, lm))
    for j, l in enumerate(lm.index):
        n, d, p = stack_lines(planes[l:l + 1], [pts[l]])
        r, J = residuals_and_jacobian(cal.rotation, cal.translation, cal.scale, n, d, p)
        assert lm.k[j] == len(p)
        assert cost[j] == pytest.approx(r @ r, rel=1e-9)
        np.testing.assert_allclose(grad[j], J.T @ r, rtol=0, atol=1e-9 * np.abs(J.T @ r).max() + 1e-9)
        np.testing.assert_allclose(H[j], J.T @ J, rtol=0, atol=1e-12 * np.abs(J.T @ J).max())
    counts = [len(p) for p in pts]
    assert np.array_equal(np.concatenate(pts)[thin_index(counts, 40)], np.concatenate([thin(p, 40) for p in pts]),
                          equal_nan=True)


def test_jackknife_covers_the_true_error_and_the_noise_only_covariance_does_not():
    """Coverage on 40 sessions of 20 frames against the true calibration.

    Stated bounds: the 2-sigma bound of a mapped point covers 95.4-99.3 % of a Gaussian error
    (one-dimensional to isotropic); a jackknife from 20 frames estimates the variance with
    ~19 degrees of freedom, so we require >= 85 % pooled over the grid and a median ratio of
    true to stated RMS error within [0.6, 1.5]. The noise-only covariance treats 200 points per
    line as independent although the tracking moves whole lines: its ratio must exceed 2.
    """
    from planecal.trust.metric import image_grid, point_std_mm, to_local

    grid = image_grid((640, 480))
    inside, ratio_jk, ratio_noise = [], [], []
    for seed in range(40):
        meas, truth = motion_session("freehand", 20, seed=100 + seed)
        out = calibrate_sequence(replace(meas, image_size=(640, 480)))
        err = np.linalg.norm(out.calibration.image_to_marker(grid) - truth.image_to_marker(grid), axis=1)
        s_jk = point_std_mm(out.calibration, np.asarray(out.uncertainty["cov_local"]), grid)
        s_no = point_std_mm(out.calibration, to_local(out.calibration, out.covariance), grid)
        inside.append(np.mean(err <= 2 * s_jk))
        ratio_jk.append(np.sqrt(np.mean(err ** 2) / np.mean(s_jk ** 2)))
        ratio_noise.append(np.sqrt(np.mean(err ** 2) / np.mean(s_no ** 2)))
    assert np.mean(inside) >= 0.85
    assert 0.6 <= np.median(ratio_jk) <= 1.5
    assert np.median(ratio_noise) > 2.0


def test_coverage_table_from_trial_rows():
    from planecal.study.coverage import coverage_table
    from planecal.study.trials import run_trials

    meas, truth = motion_session("freehand", 16, seed=7)
    rows = run_trials(meas, "motion", 12, 6, 1)
    table = coverage_table(rows, truth)
    assert len(table) == 1 and table[0]["n_trials"] == 6
    assert 0.0 <= table[0]["point_coverage_2sigma"] <= 1.0
    # the table is the per-trial computation, not a constant
    assert table[0]["true_mapping_rms_mm_median"] > 0


def test_mapping_jacobian_and_directions_against_finite_differences():
    """The metric's Jacobian against a numerical derivative of Calibration.image_to_marker, and
    the directions' variances summing to the mean mapped-point variance (two computations)."""
    from planecal.calibration import Calibration
    from planecal.geometry import rotvec_to_matrix
    from planecal.simulate.instances import realistic_calibration
    from planecal.trust.directions import directions
    from planecal.trust.metric import image_grid, mapping_jacobian, mapping_metric, point_std_mm

    cal = realistic_calibration()
    grid = image_grid((640, 480), 5)
    G = mapping_jacobian(cal, grid)
    h = 1e-6
    for i in range(8):
        step = np.zeros(8)
        step[i] = h
        moved = Calibration(rotvec_to_matrix(step[:3]) @ cal.rotation, cal.translation + step[3:6], cal.scale + step[6:8])
        num = (moved.image_to_marker(grid) - cal.image_to_marker(grid)) / h
        np.testing.assert_allclose(G[:, :, i], num, rtol=1e-4, atol=1e-4)
    rng = np.random.default_rng(0)
    A = rng.normal(size=(8, 8)) * np.r_[1e-3, 1e-3, 1e-3, 0.3, 0.3, 0.3, 1e-3, 1e-3]
    cov = A @ A.T
    std, _ = directions(np.linalg.inv(cov), mapping_metric(cal, grid))
    # exact algebraically; numerically the covariance (condition ~1e7) is inverted twice
    assert np.sum(std ** 2) == pytest.approx(np.mean(point_std_mm(cal, cov, grid) ** 2), rel=1e-4)


def test_degenerate_trial_draw_is_skipped_with_the_reason():
    from planecal.study.trials import run_trials

    meas, _ = motion_session("parallel_axis", 10, seed=8)
    rows = run_trials(meas, "motion", 8, 2, 1, options=calibration_options(max_iterations=500))
    assert [r["status"] for r in rows] == ["skipped", "skipped"]
    assert all(r["reason"].startswith("degenerate draw:") and "rotate the probe about a second axis" in r["reason"]
               for r in rows)


def test_tolerance_refusal_is_refused_not_skipped():
    """A draw the motion determines, refused only because a direction's noise-only std exceeds
    the tolerance, is ``refused`` (switch: the default tolerance, the same draws are ``ok``);
    exact degeneracy stays ``skipped`` (test above)."""
    from planecal.errors import PoorlyDeterminedError
    from planecal.study.trials import run_trials

    meas, _ = motion_session("freehand", 12, seed=8)
    rows = run_trials(meas, "motion", 10, 2, 1, options=calibration_options(uncertainty=False, tolerance_mm=1e-3))
    assert [r["status"] for r in rows] == ["refused", "refused"]
    assert all(r["reason"].startswith("refused: ") and "not determined to 0.001 mm" in r["reason"] for r in rows)
    assert [r["status"] for r in run_trials(meas, "motion", 10, 2, 1, options=calibration_options(uncertainty=False))] == ["ok", "ok"]
    with pytest.raises(PoorlyDeterminedError):
        calibrate_sequence(meas, options=calibration_options(tolerance_mm=1e-3, uncertainty=False))


def test_verdict_lists_every_reason_and_skips_informational_notes():
    from planecal.trust.verdict import verdict

    assert verdict(True, []) == {"confident": True, "reasons": []}
    v = verdict(False, ["a", "note"], informational=["note"])
    assert v["confident"] is False and v["reasons"] == ["a", "RANSAC stopped at its iteration bound"]
    assert verdict(True, ["note"], informational=["note"])["confident"] is True


def _copied_lines(copies_of, seed=3):
    """Four frames of distinct planes and lines (8 constraints on 8 parameters from 2 per line)
    and repeated observations of some of them (same plane and line, fresh 0.2 px point scatter):
    a frame without a copy is the only one giving its constraints."""
    from planecal.simulate.instances import realistic_instance

    rng = np.random.default_rng(seed)
    inst = realistic_instance(rng, n_frames=4, noise_px=0.0)
    src = [0, 1, 2, 3] + list(copies_of) * 3
    pts = [np.linspace(inst.segments[i][0], inst.segments[i][1], 12) + rng.normal(scale=0.2, size=(12, 2)) for i in src]
    return inst.truth, inst.planes[src], pts, np.arange(len(src))


@pytest.mark.parametrize("refit", ["gauss_newton", "lm"])
def test_jackknife_names_the_essential_frame(refit):
    """Frame 3 has no copy: without it the calibration is undetermined (the refit's normal
    equations are singular), so its replicate fails and the frame is named; with copies of
    every frame (the switch) none fails."""
    from planecal.trust.metric import image_grid
    from planecal.trust.uncertainty import jackknife

    g = image_grid((640, 480))
    truth, planes, pts, frames = _copied_lines([0, 1, 2])
    u = jackknife(truth, planes, pts, frames, g, refit=refit)
    assert u["n_failed"] == 1 and u["failed_frames"] == [3]
    truth, planes, pts, frames = _copied_lines([0, 1, 2, 3])
    u = jackknife(truth, planes, pts, frames, g, refit=refit)
    assert u["n_failed"] == 0 and u["failed_frames"] == []


def test_essential_frames_are_a_reason_not_to_be_confident():
    from planecal.trust.assess import assess
    from planecal.trust.verdict import verdict

    truth, planes, pts, frames = _copied_lines([0, 1, 2])
    _, unc, warnings = assess(truth, planes, pts, frames, where="t", image_size=(640, 480))
    assert unc["n_failed"] == 1
    hit = [w for w in warnings if "are essential" in w]
    assert len(hit) == 1 and hit[0].startswith("poorly determined: frames [3] are essential")
    assert verdict(True, warnings)["confident"] is False
    truth, planes, pts, frames = _copied_lines([0, 1, 2, 3])
    _, unc, warnings = assess(truth, planes, pts, frames, where="t", image_size=(640, 480))
    assert not any("are essential" in w for w in warnings)


def _null_lines(rng, inst, *, point_noise_px, track_px, k=60):
    """Echo points of each true line under the goodness-of-fit's stated noise model: point
    scatter, a whole-line shift of ``track_px`` RMS and a tilt that moves the ends by
    ``track_px`` RMS relative to the centre."""
    pts_all = []
    for seg in inst.segments:
        t = np.linspace(0.0, 1.0, k)[:, None]
        p = seg[0] + t * (seg[1] - seg[0])
        d = (seg[1] - seg[0]) / np.linalg.norm(seg[1] - seg[0])
        nrm = np.array([-d[1], d[0]])
        h = 0.5 * np.linalg.norm(seg[1] - seg[0])
        sp = (t[:, 0] - 0.5) * 2 * h
        off = rng.normal(scale=track_px) + rng.normal(scale=track_px / h) * sp + rng.normal(scale=point_noise_px, size=k)
        pts_all.append(p + off[:, None] * nrm)
    return pts_all


def test_goodness_of_fit_statistic_follows_its_chi_square_at_the_truth():
    """At the true calibration nothing was fitted, so X is chi-square on 2 L degrees of freedom
    when the noise is as the test states it: its mean over 200 sessions is 2 L within 4 %
    (3 sampling sd of the mean, sqrt(2 / (2 L * 200)) = 1.3 % for L = 30), and the
    test's false alarms stay near alpha. Told half the tracking noise, the statistic is far
    above its distribution: the test can fail."""
    from planecal.simulate.instances import realistic_instance
    from planecal.trust.fit import goodness_of_fit

    rng = np.random.default_rng(0)
    inst = realistic_instance(rng, n_frames=30)
    cal = inst.truth
    track_mm, noise = 0.15, 0.5
    track_px = track_mm / cal.scale.mean()
    xs, xs_wrong, alarms = [], [], 0
    for _ in range(200):
        pts = _null_lines(rng, inst, point_noise_px=noise, track_px=track_px)
        g = goodness_of_fit(cal, inst.planes, pts, tracking_noise_mm=track_mm)
        xs.append(g["chi2"])
        alarms += not g["consistent"]
        xs_wrong.append(goodness_of_fit(cal, inst.planes, pts, tracking_noise_mm=track_mm / 2)["chi2"])
    L = len(inst.planes)
    assert abs(np.mean(xs) / (2 * L) - 1) < 0.04, np.mean(xs) / (2 * L)
    # the test uses nu = 2 L - 8 (fitted parameters), so at the truth it is slightly conservative
    assert alarms <= 3
    assert np.mean(xs_wrong) / (2 * L) > 2.0


def test_chi_square_tail_and_quantile_match_scipy():
    """The goodness of fit's chi-square survival function and its inverse (integer degrees of
    freedom, closed forms) against ``scipy.special`` over the degrees of freedom of 1 to 1000
    lines and the whole range of the statistic."""
    from scipy.special import chdtrc, chdtri

    from planecal.trust.fit import chi2_isf, chi2_sf

    for dof in [1, 2, 3, 4, 7, 8, 31, 32, 191, 192, 1991, 1992]:
        for x in np.concatenate([np.geomspace(1e-6, 1e5, 60), dof + np.linspace(-3, 10, 27) * np.sqrt(2 * dof)]):
            if x > 0:
                ref = float(chdtrc(dof, x))
                assert chi2_sf(dof, x) == pytest.approx(ref, rel=1e-11, abs=1e-300)
        for alpha in (1e-6, 1e-3, 0.05, 0.5, 0.95, 0.99):  # 0.95: the unknown-plane floor's 5 % quantile
            assert chi2_isf(dof, alpha) == pytest.approx(float(chdtri(dof, alpha)), rel=1e-11)
    assert chi2_sf(5, 0.0) == 1.0 and chi2_sf(5, np.inf) == 0.0


def test_t_and_f_distributions_match_scipy_stats():
    """The plane-consistency test's Student t (survival function and quantile) and F(2, n)
    survival function (integer degrees of freedom, closed forms) against ``scipy.stats`` over the
    degrees of freedom of 2 to 500 frames; the quantile also against the exact Cauchy (1) and 2-dof
    forms and as the inverse of the tail; near t = 0, where scipy's t loses digits, the tail
    against those exact forms."""
    from scipy import stats

    from planecal.trust.distributions import f2_sf, t_ppf, t_sf

    for dof in [1, 2, 3, 4, 5, 8, 9, 19, 20, 49, 100, 499]:
        for t in np.r_[-np.geomspace(100, 0.01, 12), 0.0, np.geomspace(0.01, 300, 25)]:
            assert t_sf(dof, t) == pytest.approx(float(stats.t.sf(t, dof)), abs=1e-14)
        for p in (0.05, 0.6, 0.9, 0.95, 0.975, 0.9975, 0.99875, 0.9999):
            q = t_ppf(dof, p)
            assert t_sf(dof, q) == pytest.approx(1 - p, abs=1e-15)  # the inverse of our own tail
            # scipy 1.13's stdtrit is good to ~4e-11 (the exact forms below show ours is the closer)
            assert q == pytest.approx(float(stats.t.ppf(p, dof)), rel=1e-10)
            if dof == 1:
                assert q == pytest.approx(np.tan(np.pi * (p - 0.5)), rel=1e-12)
            if dof == 2:
                assert q == pytest.approx((2 * p - 1) / np.sqrt(2 * p * (1 - p)), rel=1e-12)
        for x in np.r_[0.0, np.geomspace(1e-4, 1e4, 30)]:
            assert f2_sf(dof, x) == pytest.approx(float(stats.f.sf(x, 2, dof)), rel=1e-12, abs=1e-300)
    for t in (1e-9, 1e-6, 1e-3):
        assert t_sf(1, t) == pytest.approx(0.5 - np.arctan(t) / np.pi, rel=1e-15)
        assert t_sf(2, t) == pytest.approx(0.5 - 0.5 * t / np.sqrt(2 + t * t), rel=1e-15)
    assert t_sf(7, np.inf) == 0.0 and t_sf(7, -np.inf) == 1.0 and t_ppf(7, 0.5) == 0.0
