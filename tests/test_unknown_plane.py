"""The unknown-plane calibration (plane estimated with the calibration, 11 unknowns).

Truth comes from simulation: ``bench.problems.unknown_plane_session`` draws tracked frames of
a plane at a random pose in the reference frame and gives the estimator only the poses and
line candidates (true lines with 0.3 px noise, and spurious candidates in a quarter of the
frames); the plane is hidden. Tolerances are several times the jackknife standard deviations
seen over seeds 100-107 (rotation <= 0.035 deg, translation <= 0.22 mm, scales <= 0.04 %,
normal <= 0.006 deg, offset <= 0.2 mm; every parameter within 2.4 jackknife sigma).
"""

from __future__ import annotations

import numpy as np
import pytest

from planecal import Calibration
from planecal.errors import DegenerateConfigurationError
from planecal.geometry import matrix_to_rotvec, rotation_angle_deg, rotvec_to_matrix
from planecal.simulate.instances import unknown_plane_session
from planecal.unknown_plane import calibrate_unknown_plane
from planecal.unknown_plane.refine import refine_unknown_plane, stack_points
from planecal.unknown_plane.uncertainty import jackknife_steps

JK = ("rx", "ry", "rz", "tx", "ty", "tz", "ax", "ay")


def _errors(out, cal, plane):
    c = out.calibration
    # the reported std are over (rotvec, t, ax, ay), so compare rotation vectors
    drv = matrix_to_rotvec(c.rotation) - matrix_to_rotvec(cal.rotation)
    jk = out.outcome.uncertainty["std"]
    z = np.concatenate([drv, c.translation - cal.translation, c.scale - cal.scale]) / np.array([jk[k] for k in JK])
    return {
        "rot_deg": rotation_angle_deg(c.rotation, cal.rotation),
        "t_mm": np.linalg.norm(c.translation - cal.translation),
        "scale_rel": np.abs(c.scale / cal.scale - 1).max(),
        "normal_deg": np.degrees(np.arccos(min(1.0, out.plane[:3] @ plane[:3]))),
        "d_mm": abs(out.plane[3] - plane[3]),
        "max_z": np.abs(z).max(),
    }


@pytest.mark.parametrize("seed", [1, 2])
def test_hidden_plane_and_calibration_recovered(seed):
    frames, cal, plane = unknown_plane_session(np.random.default_rng(seed), 40, noise_px=0.3, outlier_fraction=0.25)
    out = calibrate_unknown_plane(frames, image_size=(640, 480))
    e = _errors(out, cal, plane)
    assert e["rot_deg"] < 0.15 and e["t_mm"] < 0.6 and e["scale_rel"] < 2e-3, e
    assert e["normal_deg"] < 0.03 and e["d_mm"] < 0.6, e
    # the jackknife is honest: every calibration parameter within 4 of its standard deviations
    assert e["max_z"] < 4.0, e
    # the spurious candidates were rejected: each frame's inlier is its true line
    for f, (_, c, _) in zip(frames, out.outcome.inliers):
        assert np.allclose(f.segments[c], f.points[c][[0, -1]])
    assert len(out.outcome.inlier_frames) == 40
    assert out.outcome.diagnostics["observability"]["determined"]
    assert not out.outcome.warnings
    # the known-plane document's keys: confident with no reasons; mapped-point percentiles
    d, u = out.outcome.diagnostics, out.outcome.uncertainty
    assert d["confident"] is True and d["reasons"] == [] and d["warnings"] == []
    pe = u["point_error_mm"]
    assert pe["p50"] <= pe["p95"] <= pe["max"] and pe["max"] == pytest.approx(u["mapped_point_std_mm"]["max_mm"])


@pytest.mark.parametrize("motion, words", [
    ("translation", "only translates"),
    ("about_normal", "one axis only"),
    ("one_axis", "one axis only"),
])
def test_degenerate_motion_refused(motion, words):
    frames, _, _ = unknown_plane_session(np.random.default_rng(0), 30, motion=motion)
    with pytest.raises(DegenerateConfigurationError, match=words) as exc:
        calibrate_unknown_plane(frames)
    assert "tilt the probe" in str(exc.value)  # the advice


def test_degenerate_direction_named_by_the_information_matrix():
    """Rotations about one axis (any translations): t along the axis trades against d.

    Derivation (docs/unknown_plane.md): with ``R_i = Rot(a, theta_i) R_0`` the marker-frame
    normal ``R_i^T n`` keeps the component ``n.a`` along ``R_0^T a``, so ``t -> t + s R_0^T a``,
    ``d -> d - s n.a`` leaves every image line unchanged.
    """
    from planecal.unknown_plane.observability import observability

    frames, cal, plane = unknown_plane_session(np.random.default_rng(3), 30, motion="one_axis")
    ref = refine_unknown_plane(cal, plane, [f.reference_from_marker for f in frames], [f.points[0] for f in frames],
                               max_iterations=0)
    obs = observability(ref.information)
    assert not obs["determined"]
    assert set(obs["weakest_direction"]) >= {"plane_d"}
    assert any(k in obs["weakest_direction"] for k in ("tx", "ty", "tz"))


def test_jackknife_step_matches_a_refit():
    """The one-step jackknife replicate is the refit without that frame (to 10 % of its std)."""
    frames, cal, plane = unknown_plane_session(np.random.default_rng(4), 25, noise_px=0.3)
    poses = [f.reference_from_marker for f in frames]
    pts = [f.points[0] for f in frames]
    full = refine_unknown_plane(cal, plane, poses, pts)
    P, uv = stack_points(poses, pts)
    owner = np.repeat(np.arange(len(frames)), [len(p) for p in pts])
    steps = jackknife_steps(full, P, uv, owner)
    sd = steps.std(axis=0) * np.sqrt(len(frames) - 1)
    for k in (0, 7, 19):
        keep = [i for i in range(len(frames)) if i != k]
        sub = refine_unknown_plane(full.calibration, full.plane, [poses[i] for i in keep], [pts[i] for i in keep])
        dt = sub.calibration.translation - full.calibration.translation
        np.testing.assert_allclose(dt, steps[k, 3:6], atol=0.1 * sd[3:6].max())
        ds = sub.calibration.scale - full.calibration.scale
        np.testing.assert_allclose(ds, steps[k, 6:8], atol=0.1 * sd[6:8].max())


def test_line_moments_give_the_per_point_cost_gradient_and_normal_equations():
    """The refinement's cost, ``J^T r`` and ``J^T J`` from each line's moments against the
    per-point residuals and Jacobian (:func:`residuals_jacobian`, the reference) away from the
    solution; the jackknife's replicates from the per-frame blocks against the per-point ones."""
    from planecal.estimation.line_moments import total_blocks
    from planecal.unknown_plane.refine import line_moments, plane_terms, residuals_jacobian

    frames, cal, plane = unknown_plane_session(np.random.default_rng(6), 25, noise_px=0.3)
    poses = [f.reference_from_marker for f in frames]
    pts = [f.points[0] for f in frames]
    pts[3] = np.vstack([pts[3], [[np.nan, 5.0]]])  # a non-finite point is left out by both
    R = rotvec_to_matrix([0.01, -0.02, 0.005]) @ cal.rotation
    t, s = cal.translation + np.r_[0.5, -0.3, 1.0], cal.scale * 1.01
    n = plane[:3] + np.r_[0.01, 0.02, 0.0]
    n /= np.linalg.norm(n)
    P, uv = stack_points(poses, pts)
    r, J = residuals_jacobian(R, t, s, n, plane[3] + 1.0, P, uv)
    lm, Ri, pi = line_moments(poses, pts)
    cost, g, H = total_blocks(lm, plane_terms((R, t, s, n, plane[3] + 1.0), lm, Ri, pi))
    assert cost == pytest.approx(r @ r, rel=1e-12)
    np.testing.assert_allclose(g, J.T @ r, rtol=0, atol=1e-11 * np.abs(J.T @ r).max())
    np.testing.assert_allclose(H, J.T @ J, rtol=0, atol=1e-12 * np.abs(J.T @ J).max())
    full = refine_unknown_plane(cal, plane, poses, pts)
    P, uv, owner = stack_points(poses, pts, with_owner=True)
    r, J = residuals_jacobian(full.calibration.rotation, full.calibration.translation, full.calibration.scale,
                              full.plane[:3], full.plane[3], P, uv)
    np.testing.assert_allclose(full.residuals, r, rtol=0, atol=1e-9)
    HJ = J.T @ J
    ref = np.array([np.linalg.solve(HJ - J[owner == k].T @ J[owner == k], J[owner == k].T @ r[owner == k])
                    for k in range(len(frames))])
    steps = jackknife_steps(full, P, uv, owner)
    assert np.all(np.abs(steps - ref) <= 1e-9 * np.abs(ref).max(axis=0)), np.abs(steps - ref).max(axis=0)


def _normal_search_samples(rng, n_sessions=12, per_session=8, **session):
    from planecal.unknown_plane.estimator import flatten_candidates

    for k in range(n_sessions):
        frames, _, _ = unknown_plane_session(rng, 20, noise_px=0.3 * (k % 2), outlier_fraction=0.3 * (k % 3 == 2),
                                             **session)
        poses = np.array([f.reference_from_marker for f in frames])
        owner, _, ends = flatten_candidates(frames)
        for _ in range(per_session):
            pick = rng.choice(len(owner), 10, replace=False)
            yield np.repeat(poses[owner[pick]], 2, axis=0), ends[pick].reshape(-1, 2)


@pytest.mark.skipif(not __import__("planecal.unknown_plane.normal_search_kernel", fromlist=["x"]).AVAILABLE,
                    reason="numba not installed")
def test_compiled_normal_search_equals_the_array_code():
    """The compiled normal search (grid, the eigenvalue test on the winner, three cones) against
    the array code (the reference) on 96 samples of simulated sessions, noise-free, noisy and with
    wrong candidates: the same normal, fit and calibration to rounding. With tilts of +-1 deg a
    quarter of the grid's systems fail the array code's eigenvalue test although their Cholesky
    factorisation succeeds: the same model from both; with +-0.5 deg every one fails: no model
    from either."""
    from planecal.unknown_plane.normal_search import search_normal

    rng = np.random.default_rng(23)
    # (the +-1 deg systems have condition numbers up to 1e10, and their RMS is a difference of
    # large sums: either code's answer is good to 1e-5 only, the fit's RMS to 1e-4)
    samples = [(s, 1e-7) for s in _normal_search_samples(rng)] + [
        (s, 1e-5) for s in _normal_search_samples(rng, 4, 4, max_tilt_deg=1.0)]
    for (poses, uv), tol in samples:
        ref = search_normal(poses, uv, n_dirs=200, polish_levels=3, compiled=False)
        got = search_normal(poses, uv, n_dirs=200, polish_levels=3, compiled=True)
        assert ref is not None and got is not None
        np.testing.assert_allclose(got[0].matrix, ref[0].matrix, rtol=0, atol=tol * np.abs(ref[0].matrix).max())
        np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=tol * np.abs(ref[1]).max())
        assert got[2] == pytest.approx(ref[2], rel=10 * tol, abs=1e-9)
    for poses, uv in _normal_search_samples(rng, 2, 2, max_tilt_deg=0.5):
        assert search_normal(poses, uv, n_dirs=200, polish_levels=3, compiled=False) is None
        assert search_normal(poses, uv, n_dirs=200, polish_levels=3, compiled=True) is None


@pytest.mark.slow
def test_hidden_plane_from_simulated_images(tmp_path):
    """A simulated session (rendered images, the line detector): the estimator gets only the
    probe poses and the candidates, never the floor's pose. Tolerances: mapped points within
    4 jackknife standard deviations of the truth and 3 mm (seed 5: 1.4 mm against a jackknife
    0.72 mm; the known-plane method on the same frames 0.39 mm); scales within 1.5 % (both
    methods read them 0.35-0.45 % high on this session: the simulator's fan geometry and
    speed-of-sound remap are not exactly the 8-parameter model)."""
    from planecal.dataset import load, load_ground_truth
    from planecal.geometry import transform_planes
    from planecal.segmentation.driver import segment_dataset
    from planecal.simulate import simulate_session
    from planecal.unknown_plane import PoseFrame
    from planecal.unknown_plane.model import unit_plane
    from planecal.unknown_plane.uncertainty import image_grid

    cfg = {"session": {"n_intrinsics_images": 3, "n_single_plane": 16, "n_multi_plane": 1, "n_validation": 1, "workers": 2}}
    root = simulate_session(tmp_path / "sim16", seed=5, config=cfg)
    ds, gt = load(root), load_ground_truth(root)
    seg = segment_dataset(ds)["sequences"]["single_plane"]
    frames = []
    for g in gt["sequences"]["single_plane"]["frames"]:  # the poses a tracker would give
        c = seg.get(str(g["id"]), [])
        frames.append(PoseFrame(g["id"], np.asarray(g["camera_from_marker"]),
                                np.asarray([x["segment"] for x in c]).reshape(-1, 2, 2),
                                [np.asarray(x["points"]).reshape(-1, 2) for x in c]))
    out = calibrate_unknown_plane(frames, image_size=ds.ultrasound.image_size)
    truth = gt["calibration_obj"]
    plane = unit_plane(transform_planes(np.asarray(gt["phantoms"]["floor"]["camera_from_phantom"]), ds.phantoms["floor"].planes[0]))
    grid = image_grid(ds.ultrasound.image_size)
    err = np.linalg.norm((grid @ out.calibration.h.T + out.calibration.translation) - (grid @ truth.h.T + truth.translation), axis=1)
    jk = out.outcome.uncertainty["mapped_point_std_mm"]["rms_mm"]
    assert np.sqrt(np.mean(err**2)) < min(3.0, 4 * jk), (err, jk)
    assert np.all(np.abs(out.calibration.scale / truth.scale - 1) < 0.015)
    assert np.degrees(np.arccos(min(1.0, out.plane[:3] @ plane[:3]))) < 0.2


def test_turns_about_the_normal_do_not_hide_a_one_axis_motion():
    """One-axis tilts plus turns about the plane normal: the poses rotate about two axes (the
    rotation pre-check passes) but the marker-frame normals still lie on one cone, so tz and d
    trade off exactly. Where the drifted estimate lands depends on RANSAC's seed: at some the
    eigenvalue ratio catches it, at others it is not small enough and the frame jackknife does
    (hundreds of mm). Every seed must be refused, and the jackknife must catch at least one
    estimate the eigenvalue ratio let through (seeds 0-4: the jackknife refused at 0-4 before
    the shared RANSAC loop, at 2 with it)."""
    from planecal.geometry import make_transform, rotvec_to_matrix
    from planecal.unknown_plane import PoseFrame

    frames, _, plane = unknown_plane_session(np.random.default_rng(0), 30, motion="one_axis")
    rng = np.random.default_rng(1)
    n, p0 = plane[:3], -plane[3] * plane[:3]
    turned = []
    for f in frames:  # a turn about the normal through a point of the plane leaves every line as it was
        R = rotvec_to_matrix(n * np.radians(rng.uniform(-40, 40)))
        turned.append(PoseFrame(f.id, make_transform(R, p0 - R @ p0) @ f.reference_from_marker, f.segments, f.points))
    from planecal.unknown_plane.options import PlaneUnknownOptions

    by = []
    for seed in range(5):
        with pytest.raises(DegenerateConfigurationError, match="plane_d") as exc:
            calibrate_unknown_plane(turned, options=PlaneUnknownOptions().replace(ransac={"seed": seed}))
        by.append("jackknife" if "jackknife" in str(exc.value) else "information")
    assert "jackknife" in by, by


def test_iteration_bound_comes_from_the_config_and_its_warning_names_it():
    from pathlib import Path

    import yaml

    from planecal.unknown_plane.options import PlaneUnknownOptions

    cfg = yaml.safe_load((Path(__file__).resolve().parents[1] / "config" / "config.yaml").read_text())
    opts = PlaneUnknownOptions.from_config(cfg)
    assert opts.unknown_plane.max_iterations == cfg["unknown_plane"]["max_iterations"]
    assert opts.ransac.confidence == cfg["ransac"]["confidence"]
    frames, _, _ = unknown_plane_session(np.random.default_rng(1), 40, noise_px=0.3, outlier_fraction=0.25)
    # a consistent model, but far below the stopping rule (about 60 samples on this session)
    opts = opts.replace(unknown_plane={"max_iterations": 25, "min_iterations": 1})
    out = calibrate_unknown_plane(frames, image_size=(640, 480), options=opts).outcome
    assert not out.confident and out.iterations == 25
    bound = [w for w in out.warnings if "iteration bound" in w]
    assert len(bound) == 1 and "unknown_plane.max_iterations" in bound[0] and "ransac.max_iterations" not in bound[0]
    d = out.diagnostics
    assert d["confident"] is False and bound[0] in d["reasons"] and d["warnings"] == list(out.warnings)


def _true_candidates(frames):
    """Per frame the index of its true line (its segment is its echo points' ends)."""
    return [next(c for c in range(len(f.segments)) if np.allclose(f.segments[c], f.points[c][[0, -1]])) for f in frames]


def test_unknown_plane_ransac_stops_by_the_exact_rule_of_its_sampling(monkeypatch):
    """A mock normal search returns the truth on all-inlier samples and nothing otherwise, so
    the first all-inlier sample finds the model. The shared loop must then stop at
    max(min_iterations, that sample, k) with k the exact requirement e_S(q) / C(F, S) for the
    sampling used: the detector's first candidate of each frame only (q_f = 1 where it is the
    true line, 0 where a spurious candidate ranks first), S = 10 frames. Rank > 0 candidates are
    never drawn, yet a frame whose true line ranks second is an inlier through it."""
    import math

    import planecal.unknown_plane.estimator as E
    from planecal.unknown_plane.robust import ransac_unknown_plane

    frames, cal, plane = unknown_plane_session(np.random.default_rng(11), 40, noise_px=0.0, outlier_fraction=0.6)
    true = _true_candidates(frames)
    ends = {tuple(np.round(np.asarray(f.segments[c]).ravel(), 9)): (i, c) for i, f in enumerate(frames)
            for c in range(len(f.segments))}
    calls = {"n": 0, "first": None, "drawn_ranks": set()}

    def mock(poses, uv, **kw):
        calls["n"] += 1
        picked = [ends[tuple(np.round(uv[2 * j:2 * j + 2].ravel(), 9))] for j in range(len(uv) // 2)]
        calls["drawn_ranks"] |= {c for _, c in picked}
        if all(true[i] == c for i, c in picked):
            calls["first"] = calls["first"] or calls["n"]
            return cal, plane, 0.0
        return None

    monkeypatch.setattr(E, "search_normal", mock)
    res = ransac_unknown_plane(frames, seed=3, min_iterations=5, local_optimization=False)
    # q_f is 0 or 1, so P is hypergeometric: all 10 frames among the I whose first candidate is true
    n_first_true = sum(t == 0 for t in true)
    P = math.comb(n_first_true, 10) / math.comb(len(frames), 10)
    k = math.ceil(math.log(1 - 0.999) / math.log(1 - P))
    assert len(frames) - n_first_true >= 5 and k > 5  # the mask costs samples here
    assert res.iterations == max(5, calls["first"], k), (res.iterations, calls["first"], k)
    assert calls["drawn_ranks"] == {0}
    np.testing.assert_array_equal(res.choice, true)  # second-ranked true lines still count
    assert res.confident


def _tracked(frames, rng, rot_deg=0.03, trans_mm=0.1):
    """Frames whose poses carry a tracking error (rotation and translation RMS per axis)."""
    from planecal.geometry import make_transform, rotvec_to_matrix
    from planecal.unknown_plane import PoseFrame

    return [PoseFrame(f.id, f.reference_from_marker @ make_transform(
        rotvec_to_matrix(np.radians(rng.normal(scale=rot_deg, size=3))), rng.normal(scale=trans_mm, size=3)),
        f.segments, f.points) for f in frames]


def _true_and_stated(out, truth):
    from planecal.trust.metric import image_grid, point_std_mm, to_local

    grid = image_grid((640, 480))
    err = np.linalg.norm(out.calibration.image_to_marker(grid) - truth.image_to_marker(grid), axis=1)
    cov = to_local(out.calibration, np.asarray(out.outcome.uncertainty["covariance"])[:8, :8])
    return err, point_std_mm(out.calibration, cov, grid)


def test_jackknife_covers_the_true_error_on_tracked_sessions():
    """Coverage over 12 sessions (seeds 20-31, 40 frames, +-15 and +-25 deg tilts, 0.3 px points,
    0.1 mm / 0.03 deg tracking error, a quarter of the frames with a spurious candidate) against
    the truth. A calibrated Gaussian error is within 2 stated sigma 95.4-99.3 % of the time; the
    jackknife from 40 frames has ~39 degrees of freedom: required >= 85 % pooled over the 9 x 9
    grid, and the true mean square error over the stated one, pooled over the sessions, within
    [0.5, 1.3]^2 (one session's ratio is a draw of |z| along one or two weak directions, its
    median ~0.7 for a calibrated uncertainty; measured: docs/unknown_plane.md)."""
    inside, sq_err, sq_sd = [], [], []
    for k, seed in enumerate(range(20, 32)):
        rng = np.random.default_rng(seed)
        frames, truth, _ = unknown_plane_session(rng, 40, max_tilt_deg=(15.0, 25.0)[k % 2], outlier_fraction=0.25)
        out = calibrate_unknown_plane(_tracked(frames, rng), image_size=(640, 480))
        assert out.outcome.uncertainty["trustworthy"] is True
        err, sd = _true_and_stated(out, truth)
        inside.append(np.mean(err <= 2 * sd))
        sq_err.append(np.mean(err**2))
        sq_sd.append(np.mean(sd**2))
    pooled = np.sqrt(np.sum(sq_err) / np.sum(sq_sd))
    print("coverage", np.round(inside, 3), "pooled true/stated", pooled)
    assert np.mean(inside) >= 0.85, inside
    assert 0.5 <= pooled <= 1.3, pooled


def test_one_step_jackknife_matches_full_refits_on_weakly_determined_data():
    """+-10 deg tilts and a tracking error: the information matrix's weak direction (depth
    against the plane's offset) is far from the 25 deg of the test above; the one-step
    replicates still give the full refits' mapped-point spread to 5 %."""
    from planecal.unknown_plane.uncertainty import jackknife_covariance, jackknife_refits, worst_direction_std_mm

    rng = np.random.default_rng(9)
    frames, _, _ = unknown_plane_session(rng, 40, max_tilt_deg=10.0)
    frames = _tracked(frames, rng)
    poses = [f.reference_from_marker for f in frames]
    pts = [f.points[0] for f in frames]
    full = refine_unknown_plane(*unknown_plane_session(np.random.default_rng(9), 40, max_tilt_deg=10.0)[1:], poses, pts)
    P, uv, owner = stack_points(poses, pts, with_owner=True)
    g = np.array([[0.0, 0.0], [639.0, 479.0], [320.0, 240.0], [0.0, 479.0]])
    one = worst_direction_std_mm(full.calibration, jackknife_covariance(jackknife_steps(full, P, uv, owner),
                                                                        full.calibration.rotation)[:8, :8], g)
    refit = worst_direction_std_mm(full.calibration, jackknife_covariance(jackknife_refits(full, poses, pts),
                                                                          full.calibration.rotation)[:8, :8], g)
    assert one > 1.0  # weakly determined indeed
    assert one == pytest.approx(refit, rel=0.05)


def test_poorly_determined_direction_is_a_warning_and_not_confident():
    """+-10 deg tilts over 40 frames with a tracking error: determined (not refused) but the
    jackknife's worst direction is several mm: warned, not confident. The +-25 deg sessions of
    test_hidden_plane_and_calibration_recovered carry no warning."""
    rng = np.random.default_rng(2)
    frames, _, _ = unknown_plane_session(rng, 40, max_tilt_deg=10.0)
    out = calibrate_unknown_plane(_tracked(frames, rng), image_size=(640, 480)).outcome
    worst = out.uncertainty["worst_direction_std_mm"]
    assert worst > 1.0
    w = [x for x in out.warnings if x.startswith("poorly determined")]
    assert len(w) == 1 and f"{worst:.2f} mm > 1 mm" in w[0] and "tilt the probe" in w[0]
    assert out.diagnostics["confident"] is False and w[0] in out.diagnostics["reasons"]


def test_uncertainty_is_not_trustworthy_when_ransac_did_not_converge():
    frames, _, _ = unknown_plane_session(np.random.default_rng(1), 40, noise_px=0.3, outlier_fraction=0.25)
    from planecal.unknown_plane.options import PlaneUnknownOptions

    opts = PlaneUnknownOptions().replace(unknown_plane={"max_iterations": 25, "min_iterations": 1})  # as above
    out = calibrate_unknown_plane(frames, image_size=(640, 480), options=opts).outcome
    assert out.uncertainty["trustworthy"] is False
    trust = out.diagnostics["uncertainty_trust"]
    assert trust["trustworthy"] is False and "did not reach its confidence" in trust["reasons"][0]
    assert any(w.startswith("the stated uncertainty is not trustworthy") for w in out.warnings)
    good = calibrate_unknown_plane(frames, image_size=(640, 480)).outcome  # the switch: the default bound
    assert good.uncertainty["trustworthy"] is True and good.diagnostics["uncertainty_trust"]["reasons"] == []


def test_motion_floor_against_a_perturbed_calibration():
    """The floor's map from the offset unknowns (tau, e L, d') to the 11 parameters, checked
    independently: each unknown applied to the calibration and the plane as what it is (a
    translation, a scaling of the image about the marker origin, a plane offset) moves every
    frame's image points off the plane by exactly its design row; the same moves, read back as
    parameter offsets (local_offset), give the floor's covariance."""
    from types import SimpleNamespace

    from planecal.calibration import Calibration
    from planecal.geometry import left_jacobian_inverse, matrix_to_rotvec
    from planecal.trust.conditions import LEVER_MM
    from planecal.trust.motion import offset_covariance
    from planecal.unknown_plane.model import to_reference
    from planecal.unknown_plane.uncertainty import local_offset, motion_floor

    frames, cal, plane = unknown_plane_session(np.random.default_rng(6), 20, noise_px=0.0)
    poses = [f.reference_from_marker for f in frames]
    res = SimpleNamespace(calibration=cal, plane=plane)

    def moved(x):
        e = x[3] / LEVER_MM
        c = Calibration(cal.rotation, cal.translation + x[:3] + e * cal.translation, cal.scale * (1 + e))
        return SimpleNamespace(calibration=c, plane=np.append(plane[:3], plane[3] + x[4] + e * plane[3]))

    cols = []
    for k in range(5):
        x = np.zeros(5)
        x[k] = 1e-4
        m = moved(x)
        for f in frames:  # the design row of offset_covariance, to first order
            T = f.reference_from_marker
            dist = to_reference(m.calibration, np.repeat(T[None], len(f.points[0]), 0), f.points[0]) @ plane[:3] + m.plane[3]
            row = np.concatenate([T[:3, :3].T @ plane[:3], [-(plane[:3] @ T[:3, 3]) / LEVER_MM, 1.0]])
            np.testing.assert_allclose(dist, row @ x, atol=1e-9)
        cols.append(local_offset(res, m) / 1e-4)
    J = np.array(cols).T
    T = np.eye(11)
    T[:3, :3] = left_jacobian_inverse(matrix_to_rotvec(cal.rotation))
    expected = T @ J @ offset_covariance(poses, plane[:3], sigma_mm=0.15) @ J.T @ T.T
    np.testing.assert_allclose(motion_floor(res, poses, sigma_mm=0.15), expected, rtol=1e-4, atol=1e-12)


def test_covariance_max_is_above_both_and_unit_free():
    from planecal.unknown_plane.uncertainty import covariance_max

    rng = np.random.default_rng(0)
    A = (lambda M: M @ M.T)(rng.normal(size=(5, 5)))
    B = (lambda M: M @ M.T)(rng.normal(size=(5, 2)))  # rank 2, as a floor of few directions
    C = covariance_max(A, B)
    assert np.linalg.eigvalsh(C - A).min() > -1e-9 and np.linalg.eigvalsh(C - B).min() > -1e-9
    S = np.diag([1e-3, 1.0, 1e2, 1.0, 1e-1])  # other units
    np.testing.assert_allclose(covariance_max(S @ A @ S, S @ B @ S), S @ C @ S, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(covariance_max(A, 0.0 * B), A, rtol=1e-9)  # no floor: the jackknife


def test_floor_raises_a_jackknife_below_what_the_motion_allows(monkeypatch):
    """15 frames, +-15 deg: the one session in ten whose jackknife (0.93 mm) fell below what the
    motion allows at its per-frame error (floor 2.0 mm) while the truth was 3.8 mm. Floored, the
    truth is within 2 stated sigma; switched off, it is 4 x the statement."""
    import planecal.unknown_plane.uncertainty as unc

    def run():
        rng = np.random.default_rng(8)
        frames, truth, _ = unknown_plane_session(rng, 15, max_tilt_deg=15.0, outlier_fraction=0.25)
        out = calibrate_unknown_plane(_tracked(frames, rng), image_size=(640, 480))
        err, sd = _true_and_stated(out, truth)
        return np.sqrt(np.mean(err**2) / np.mean(sd**2)), np.mean(err <= 2 * sd), out.outcome.uncertainty

    ratio, inside, u = run()
    assert u["motion_floor"]["raised"] and u["motion_floor"]["sigma_mm"] < u["motion_floor"]["tracking_noise_mm"]
    assert ratio < 2.0 and inside == 1.0
    monkeypatch.setattr(unc, "covariance_max", lambda a, b: a)
    ratio_off, inside_off, _ = run()
    assert ratio_off > 3.0 and inside_off < 0.5


def test_jackknife_point_spread_takes_a_replicate_whose_scale_crosses_zero():
    """On weakly determined data a one-step replicate can carry a pixel scale through zero; the
    spread is still reported (it used to raise ValueError from Calibration), and for ordinary
    replicates it is the spread of the replicates' Calibrations."""
    from planecal.unknown_plane.uncertainty import jackknife_point_spread, perturbed

    rng = np.random.default_rng(5)
    cal = Calibration(rotvec_to_matrix([0.1, -0.2, 0.3]), np.array([10.0, -40.0, 5.0]), np.array([0.12, 0.11]))
    grid = rng.uniform(0, 400, size=(25, 2))
    steps = rng.normal(scale=[0.01] * 3 + [0.5] * 3 + [1e-3] * 2 + [0.0] * 3, size=(12, 11))
    got = jackknife_point_spread(cal, steps, grid)
    X = np.stack([grid @ c.h.T + c.translation for c in (perturbed(cal, s) for s in steps)])
    F = len(steps)
    ref = np.sqrt(((F - 1) / F * np.sum((X - X.mean(axis=0)) ** 2, axis=0)).sum(axis=1))
    np.testing.assert_allclose(got["per_point_mm"], ref, rtol=1e-12)
    steps[3, 6] = -3 * cal.scale[0]  # this replicate's ax is negative
    wide = jackknife_point_spread(cal, steps, grid)
    assert np.isfinite(wide["rms_mm"]) and wide["rms_mm"] > got["rms_mm"]
