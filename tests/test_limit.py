"""The Cramer-Rao bound (planecal.evaluation.limit) against a Monte-Carlo of the refiner.

The model holds exactly: a realistic 30-frame instance (planecal.simulate.instances), end points
moved by isotropic Gaussian noise, every frame's plane moved by a random probe-pose error
(``T_est = T_true @ [R(omega), tau]``), and the LM refinement (planecal.estimation.refine, which the
bound does not use) run from the truth on each draw.
"""

from __future__ import annotations

import numpy as np
import pytest

from planecal.evaluation.limit import (
    NoiseModel,
    crlb,
    fisher_information,
    image_grid,
    mapped_point_jacobian,
    mapped_rms_mm,
    measurement_jacobians,
    pose_error,
    pose_error_covariance,
    pose_perturbation,
)
from planecal.geometry import invert_rigid, make_transform, rotvec_to_matrix, transform_planes
from planecal.refine import refine
from planecal.simulate.instances import realistic_instance

# one worker runs this module, so that its module-scoped fixtures are built once
pytestmark = pytest.mark.xdist_group("limit")

LINE_PX = 0.5                     # end-point noise, px (the default session: ~0.3-0.6 px)
POSE_COV = np.diag([np.radians(0.03) ** 2] * 3 + [0.1**2] * 3)  # 0.03 deg, 0.1 mm per axis (session-like)
RUNS = 300


@pytest.fixture(scope="module")
def monte_carlo():
    rng = np.random.default_rng(1)
    inst = realistic_instance(rng, n_frames=30)
    cal = inst.truth
    L = np.linalg.cholesky(POSE_COV)
    errs = []
    for _ in range(RUNS):
        segs = inst.segments + rng.normal(scale=LINE_PX, size=inst.segments.shape)
        xi = rng.normal(size=(len(inst.planes), 6)) @ L.T
        planes = np.array([transform_planes(invert_rigid(pose_perturbation(x)), p) for x, p in zip(xi, inst.planes)])
        errs.append(refine(cal, planes, list(segs)).calibration.params() - cal.params())
    return inst, np.array(errs)


def _nees_ratio(errs, bound):
    """Mean of e^T B^-1 e over the runs, / 8: 1 when the estimate's covariance is the bound."""
    Fi = np.linalg.inv(bound)
    return float(np.mean(np.einsum("ri,ij,rj->r", errs, Fi, errs))) / 8.0


def test_refined_covariance_attains_the_bound(monte_carlo):
    inst, errs = monte_carlo
    cal = inst.truth
    B = crlb(cal, inst.planes, list(inst.segments), NoiseModel(LINE_PX, POSE_COV))
    # NEES / 8 is tr(B^-1 C) / 8 for the sample covariance C; if C = B its relative standard
    # deviation over RUNS draws is sqrt(2 / (8 RUNS)) = 2.9 %: the 15 % tolerance is 5 sd, so
    # a pass is not luck and a miss by more than 15 % is a real disagreement.
    assert np.sqrt(2 / (8 * RUNS)) < 0.15 / 4
    assert 0.85 < _nees_ratio(errs, B) < 1.15
    # the mapped-point mean square over the image (a quadratic form e^T A e): its relative sd
    # is sqrt(2 tr((AB)^2)) / tr(AB) / sqrt(RUNS) under the bound; check it is < 15 % / 3
    Jm = mapped_point_jacobian(cal, image_grid())           # (81, 3, 8)
    A = np.einsum("pki,pkj->ij", Jm, Jm) / len(Jm)           # mean square = e^T A e
    AB = A @ B
    rel_sd = np.sqrt(2 * np.trace(AB @ AB)) / np.trace(AB) / np.sqrt(RUNS)
    assert rel_sd < 0.05
    ms_mc = float(np.mean(np.einsum("ri,ij,rj->r", errs, A, errs)))
    assert ms_mc == pytest.approx(mapped_rms_mm(cal, B) ** 2, rel=0.15)
    # per parameter (looser: each variance alone has sd sqrt(2 / RUNS) = 8 %, so 3 sd = 25 %)
    ratio = np.mean(errs**2, axis=0) / np.diag(B)
    assert np.all((ratio > 0.75) & (ratio < 1.25)), ratio


def test_bound_with_the_wrong_noise_fails(monte_carlo):
    """The same check rejects a bound without the tracking noise, or with the line noise
    doubled: the Monte-Carlo test can fail."""
    inst, errs = monte_carlo
    cal, segs = inst.truth, list(inst.segments)
    no_tracking = crlb(cal, inst.planes, segs, NoiseModel(LINE_PX))
    assert _nees_ratio(errs, no_tracking) > 1.15
    double_line = crlb(cal, inst.planes, segs, NoiseModel(2 * LINE_PX, POSE_COV))
    assert _nees_ratio(errs, double_line) < 0.85


def test_shared_phantom_term_matches_the_dense_covariance():
    """Woodbury on the shared phantom-pose error equals inverting the full residual covariance."""
    rng = np.random.default_rng(4)
    inst = realistic_instance(rng, n_frames=8)
    M = np.array([make_transform(rotvec_to_matrix(rng.normal(scale=0.5, size=3)), rng.normal(scale=100, size=3))
                  for _ in inst.planes])
    S_p = np.diag([np.radians(0.05) ** 2] * 3 + [0.2**2] * 3)
    noise = NoiseModel(0.4, POSE_COV, S_p)
    F = fisher_information(inst.truth, inst.planes, list(inst.segments), noise, M)
    J, K, G, idx = measurement_jacobians(inst.truth, inst.planes, list(inst.segments), M)
    C = 0.4**2 * np.eye(len(J)) + G @ S_p @ G.T
    for i in np.unique(idx):
        s = np.flatnonzero(idx == i)
        C[np.ix_(s, s)] += K[s] @ POSE_COV @ K[s].T
    dense = J.T @ np.linalg.solve(C, J)
    np.testing.assert_allclose(F, dense, rtol=1e-8, atol=1e-10 * np.abs(dense).max())
    # and the shared error only adds uncertainty
    F0 = fisher_information(inst.truth, inst.planes, list(inst.segments), NoiseModel(0.4, POSE_COV), M)
    assert np.all(np.linalg.eigvalsh(F0 - F) > -1e-9 * np.abs(F0).max())


def test_pose_error_round_trip():
    rng = np.random.default_rng(2)
    T = make_transform(rotvec_to_matrix(rng.normal(size=3)), rng.normal(size=3) * 100)
    xi = np.array([1e-3, -2e-3, 5e-4, 0.2, -0.1, 0.3])
    np.testing.assert_allclose(pose_error(T @ pose_perturbation(xi), T), xi, atol=1e-12)
    C = pose_error_covariance(np.stack([T @ pose_perturbation(xi), T @ pose_perturbation(-xi)]), np.stack([T, T]))
    np.testing.assert_allclose(C, np.outer(xi, xi), atol=1e-12)


def test_singular_geometry_is_refused():
    """Frames that do not determine all 8 parameters (all planes parallel) give no bound."""
    rng = np.random.default_rng(3)
    inst = realistic_instance(rng, n_frames=6)
    same = np.repeat(inst.planes[:1], len(inst.planes), axis=0)
    with pytest.raises(np.linalg.LinAlgError):
        crlb(inst.truth, same, list(inst.segments), NoiseModel(0.5))


def test_endpoint_covariance_generalises_the_independent_model():
    """``endpoint_cov = line_px^2 I`` is the independent-point model; a correlated one equals
    the information of the end errors' sum and difference, which are independent with
    variances 2 s^2 (1 + rho) and 2 s^2 (1 - rho)."""
    rng = np.random.default_rng(5)
    inst = realistic_instance(rng, n_frames=10)
    segs = list(inst.segments)
    F_iid = fisher_information(inst.truth, inst.planes, segs, NoiseModel(0.5, POSE_COV))
    F_cov = fisher_information(inst.truth, inst.planes, segs, NoiseModel(0.0, POSE_COV, endpoint_cov=0.25 * np.eye(2)))
    np.testing.assert_allclose(F_cov, F_iid, rtol=1e-10)
    s2, rho = 0.25, 0.8
    F_corr = fisher_information(inst.truth, inst.planes, segs,
                                NoiseModel(0.0, endpoint_cov=s2 * np.array([[1.0, rho], [rho, 1.0]])))
    J, _, _, idx = measurement_jacobians(inst.truth, inst.planes, segs)
    F_ref = np.zeros((8, 8))
    for i in np.unique(idx):
        j0, j1 = J[idx == i]
        F_ref += np.outer(j0 + j1, j0 + j1) / (2 * s2 * (1 + rho)) + np.outer(j0 - j1, j0 - j1) / (2 * s2 * (1 - rho))
    np.testing.assert_allclose(F_corr, F_ref, rtol=1e-8)
    with pytest.raises(ValueError):
        fisher_information(inst.truth, inst.planes, [np.vstack([s, s]) for s in segs], NoiseModel(0.0, endpoint_cov=np.eye(2)))
