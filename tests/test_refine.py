"""Levenberg-Marquardt refinement: Jacobian, convergence, and covariance vs Monte Carlo."""

import numpy as np
import pytest

from planecal import Calibration, DegenerateConfigurationError, InsufficientMeasurementsError
from planecal.estimation.refine import refine, residuals_and_jacobian
from planecal.geometry import rotvec_to_matrix
from planecal.simulate.instances import realistic_instance


def line_points(inst, per_line=12):
    """Points along each true segment (noise-free)."""
    s = np.linspace(0, 1, per_line)[:, None]
    return [seg[0] + s * (seg[1] - seg[0]) for seg in inst.segments]


def stack(planes, points):
    n = np.concatenate([np.repeat(p[None, :3], len(q), 0) for p, q in zip(planes, points)])
    d = np.concatenate([np.full(len(q), p[3]) for p, q in zip(planes, points)])
    return n, d, np.concatenate(points)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    inst = realistic_instance(rng, n_frames=10)
    pts = [p + rng.normal(scale=2.0, size=p.shape) for p in line_points(inst)]
    n, d, p = stack(inst.planes, pts)
    cal = inst.truth
    R, t, s = cal.rotation, cal.translation, cal.scale
    _, J = residuals_and_jacobian(R, t, s, n, d, p)
    h = 1e-6
    for k in range(8):
        e = np.zeros(8)
        e[k] = h

        def at(step):
            return residuals_and_jacobian(rotvec_to_matrix(step[:3]) @ R, t + step[3:6], s + step[6:8], n, d, p)[0]

        fd = (at(e) - at(-e)) / (2 * h)
        np.testing.assert_allclose(J[:, k], fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_noise_free_refinement_returns_to_truth():
    rng = np.random.default_rng(1)
    for _ in range(5):
        inst = realistic_instance(rng, n_frames=20)
        truth = inst.truth
        start = Calibration(
            rotvec_to_matrix(np.radians(rng.normal(scale=2.0, size=3))) @ truth.rotation,
            truth.translation + rng.normal(scale=3.0, size=3),
            truth.scale * (1 + rng.normal(scale=0.03, size=2)),
        )
        res = refine(start, inst.planes, line_points(inst))
        assert res.converged
        assert res.rms_px < 1e-8
        np.testing.assert_allclose(res.calibration.matrix, truth.matrix, atol=1e-7)


def test_covariance_agrees_with_monte_carlo_spread():
    rng = np.random.default_rng(2)
    inst = realistic_instance(rng, n_frames=25)
    clean = line_points(inst, per_line=20)
    sigma = 1.0
    params, covs, rms = [], [], []
    for _ in range(200):
        noisy = [p + rng.normal(scale=sigma, size=p.shape) for p in clean]
        res = refine(inst.truth, inst.planes, noisy)
        params.append(res.calibration.params())
        covs.append(res.covariance)
        rms.append(res.rms_px)
    params = np.array(params)
    empirical = params.std(axis=0, ddof=1)
    predicted = np.sqrt(np.diag(np.mean(covs, axis=0)))
    ratio = empirical / predicted
    assert np.all(np.abs(ratio - 1) < 0.2), ratio
    # the full matrix too: correlations agree (rotation and translation are coupled)
    emp_corr = np.corrcoef(params.T)
    pred = np.mean(covs, axis=0)
    pred_corr = pred / np.outer(predicted, predicted)
    assert np.abs(emp_corr - pred_corr).max() < 0.2
    # the residual-based noise estimate is the simulated one (m >> 8 points)
    assert abs(np.mean(rms) / sigma - 1) < 0.05


def test_rms_is_the_point_line_distance():
    rng = np.random.default_rng(3)
    inst = realistic_instance(rng, n_frames=12)
    pts = [p + rng.normal(scale=0.7, size=p.shape) for p in line_points(inst)]
    res = refine(inst.truth, inst.planes, pts)
    lines = res.calibration.plane_to_image_line(inst.planes)
    dist = np.concatenate([q @ l[:2] + l[2] for q, l in zip(pts, lines)])
    assert res.rms_px == pytest.approx(np.sqrt(np.mean(dist**2)), rel=1e-9)
    assert 0.5 < res.rms_px < 0.9


def test_degenerate_and_insufficient_raise():
    rng = np.random.default_rng(4)
    inst = realistic_instance(rng, n_frames=10)
    pts = line_points(inst)
    # the same plane and line repeated: the motion does not constrain all 8 parameters
    with pytest.raises(DegenerateConfigurationError):
        refine(inst.truth, np.repeat(inst.planes[:1], 10, 0), [pts[0]] * 10)
    with pytest.raises(InsufficientMeasurementsError):
        refine(inst.truth, inst.planes[:2], [pts[0][:3], pts[1][:3]])
    with pytest.raises(ValueError):
        refine(inst.truth, inst.planes[:3], pts[:2])


def test_unusable_planes_are_left_out():
    rng = np.random.default_rng(5)
    inst = realistic_instance(rng, n_frames=12)
    pts = line_points(inst)
    planes = inst.planes.copy()
    planes[3] = np.nan
    res = refine(inst.truth, planes, pts)
    ref = refine(inst.truth, np.delete(inst.planes, 3, 0), pts[:3] + pts[4:])
    np.testing.assert_allclose(res.calibration.matrix, ref.calibration.matrix)


def test_optimum_and_covariance_match_scipy_least_squares_on_every_point():
    """The refinement evaluates its cost from the lines' moments; scipy's least_squares on the
    per-point distances (a second implementation of the same cost) finds the same optimum, the
    same residual RMS and the same J^T J (noisy points, 400 per line, 30 frames)."""
    from scipy.optimize import least_squares

    rng = np.random.default_rng(7)
    inst = realistic_instance(rng, n_frames=30)
    pts = [p + rng.normal(scale=0.5, size=p.shape) for p in line_points(inst, per_line=400)]
    n, d, p = stack(inst.planes, pts)
    truth = inst.truth
    start = Calibration(rotvec_to_matrix(np.radians([1.0, -0.5, 0.7])) @ truth.rotation,
                        truth.translation + [2.0, -1.0, 1.5], truth.scale * [1.02, 0.98])
    res = refine(start, inst.planes, pts)
    R0 = truth.rotation

    def fun(x):
        return residuals_and_jacobian(rotvec_to_matrix(x[:3]) @ R0, x[3:6], x[6:8], n, d, p)[0]

    x0 = np.concatenate([np.zeros(3), start.translation, start.scale])
    # trust-region reflective: scipy 1.13's MINPACK "lm" stops 9e-7 px^2 short of the optimum here
    ls = least_squares(fun, x0, method="trf", x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    ref = Calibration(rotvec_to_matrix(ls.x[:3]) @ R0, ls.x[3:6], ls.x[6:8])
    np.testing.assert_allclose(res.calibration.matrix, ref.matrix, atol=1e-9)
    assert res.rms_px == pytest.approx(np.sqrt(np.mean(ls.fun**2)), rel=1e-9)
    r, J = residuals_and_jacobian(res.calibration.rotation, res.calibration.translation, res.calibration.scale, n, d, p)
    np.testing.assert_allclose(res.residuals, r, atol=1e-9)
    sigma2 = float(r @ r) / (len(r) - 8)
    cov_local = sigma2 * np.linalg.inv(J.T @ J)
    # t and the scales: the covariance's rotation block is mapped to rotation vectors
    np.testing.assert_allclose(np.sqrt(np.diag(res.covariance))[3:], np.sqrt(np.diag(cov_local))[3:], rtol=1e-6)
