"""Baselines (linear closed form, known-scale RANSAC, LM from linear) and the methods study."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import calibration_options

from planecal import DegenerateConfigurationError, InsufficientMeasurementsError
from planecal.estimation.baselines import endpoint_normal_equations, known_scale_solver, linear_calibration
from planecal.evaluation import calibration_error
from planecal.measurements.plane_lines import FrameMeasurements, SequenceMeasurements
from planecal.robust import ransac
from planecal.simulate.instances import random_instance, realistic_instance
from planecal.solvers import solve_known_scale
from planecal.solvers.known_scale import solve_known_scale_batch


def close_to_truth(cal, truth, tol_deg=1e-6, tol_mm=1e-6, tol_pct=1e-6):
    e = calibration_error(cal, truth)
    return e.rotation_deg < tol_deg and e.translation_mm < tol_mm and np.abs(e.scale_pct).max() < tol_pct


def test_normal_equations_match_the_stacked_rows():
    """A^T A and A^T b against the rows of eq. (*) stacked one by one (9 unknowns
    (s h1, s h2, t + H c)), for an arbitrary normalisation."""
    rng = np.random.default_rng(0)
    inst = random_instance(rng, n=7)
    centre, scale = np.array([300.0, 220.0]), 173.0
    rows, rhs = [], []
    for plane, seg in zip(inst.planes, inst.segments):
        n, d = plane[:3], plane[3]
        for u, v in seg:
            uh, vh = (u - centre[0]) / scale, (v - centre[1]) / scale
            rows.append([uh * n[0], uh * n[1], uh * n[2], vh * n[0], vh * n[1], vh * n[2], n[0], n[1], n[2]])
            rhs.append(-d)
    A, b = np.array(rows), np.array(rhs)
    AtA, Atb, btb = endpoint_normal_equations(inst.planes, inst.segments, centre, scale)
    np.testing.assert_allclose(AtA, A.T @ A, rtol=1e-12, atol=1e-12 * np.abs(A.T @ A).max())
    np.testing.assert_allclose(Atb, A.T @ b, rtol=1e-12, atol=1e-12 * np.abs(A.T @ b).max())
    assert btb == pytest.approx(b @ b, rel=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_linear_recovers_the_truth_without_noise(seed):
    rng = np.random.default_rng(seed)
    inst = realistic_instance(rng, n_frames=12)
    res = linear_calibration(inst.planes, inst.segments)
    assert close_to_truth(res.calibration, inst.truth, 1e-6, 1e-6, 1e-6)
    assert abs(res.cosine) < 1e-9 and res.rms_mm < 1e-4 and not res.warnings


def test_linear_flags_outliers_and_refuses_too_little():
    rng = np.random.default_rng(3)
    inst = realistic_instance(rng, n_frames=20, outlier_fraction=0.4)
    res = linear_calibration(inst.planes, inst.segments)
    assert res.warnings and "outliers" in res.warnings[0]
    assert not close_to_truth(res.calibration, inst.truth, 1.0, 5.0, 5.0)
    with pytest.raises(InsufficientMeasurementsError, match="at least 5"):
        linear_calibration(inst.planes[:4], inst.segments[:4])
    # 4 distinct measurements repeated: rank 8 of 9 (the minimal case's one-parameter family)
    four = realistic_instance(rng, n_frames=4)
    with pytest.raises(DegenerateConfigurationError, match="do not determine"):
        linear_calibration(np.tile(four.planes, (3, 1)), np.tile(four.segments, (3, 1, 1)))


@pytest.mark.parametrize("kind", ["realistic", "random"])
def test_known_scale_batch_agrees_with_algorithm_1(kind):
    """Every batch solution satisfies the measurements and is one of solve_known_scale's;
    the truth is among the batch solutions nearly always (the batch does not retry other
    reference points, so it may lose a root when a depth is ~0)."""
    rng = np.random.default_rng(7)
    found, total = 0, 60
    for _ in range(total):
        inst = realistic_instance(rng, n_frames=3) if kind == "realistic" else random_instance(rng, n=3)
        b = solve_known_scale_batch(inst.planes[None], inst.segments[None], inst.truth.scale)
        ref = solve_known_scale(inst.planes, inst.segments, inst.truth.scale)
        sols = b.calibrations(0)
        assert len(sols) <= len(ref)
        for c in sols:
            lines = c.plane_to_image_line(inst.planes)
            dist = np.abs(np.einsum("kj,kij->ki", lines[:, :2], inst.segments) + lines[:, 2:])
            assert dist.max() < 1e-6
            assert min(np.abs(c.matrix - r.matrix).max() for r in ref) < 1e-6
        found += any(close_to_truth(c, inst.truth, 1e-5, 1e-5, 1e-5) for c in sols)
    assert found >= total - 2, found


def test_known_scale_batch_rejects_degenerate_samples():
    rng = np.random.default_rng(1)
    inst = random_instance(rng, n=3)
    P = np.stack([inst.planes, inst.planes, inst.planes])
    S = np.stack([inst.segments, inst.segments, inst.segments])
    P[1, 2] = P[1, 1]  # two equal planes: no single common point
    S[2, 1] = S[2, 0] + [5.0, 0.0]  # ... and a sample with parallel lines
    S[2, 1, 1] = S[2, 1, 0] + (S[2, 0, 1] - S[2, 0, 0])
    b = solve_known_scale_batch(P, S, inst.truth.scale)
    assert b.valid[0].any() and not b.valid[1].any() and not b.valid[2].any()
    assert np.isnan(b.rotation[1]).all()


def test_known_scale_ransac_recovers_the_truth_among_outliers():
    rng = np.random.default_rng(5)
    inst = realistic_instance(rng, n_frames=20, outlier_fraction=0.3)
    res = ransac(inst.planes, inst.segments, threshold_px=2.0, seed=0, frames=inst.frames,
                 solver=known_scale_solver(inst.truth.scale), sample_size=3)
    np.testing.assert_array_equal(res.inliers, inst.inlier)
    assert close_to_truth(res.calibration, inst.truth, 1e-5, 1e-4, 1e-5)


def sequence_of(inst) -> SequenceMeasurements:
    """The instance as a calibration sequence (one plane per frame; candidates as echo points)."""
    frames = []
    for f in np.unique(inst.frames):
        k = np.flatnonzero(inst.frames == f)
        frames.append(FrameMeasurements(int(f), inst.planes[k[:1]], inst.segments[k], np.ones(len(k)),
                                        [np.linspace(s[0], s[1], 12) for s in inst.segments[k]]))
    return SequenceMeasurements("seq", "single_plane", frames)


def run_study(inst, scale, n_frames):
    from planecal.study.methods import METHODS, estimate_methods
    from planecal.study.trials import run_trials

    meas = sequence_of(inst)
    rows = run_trials(meas, "d", n_frames, 2, 1, options=calibration_options(threshold_px=2.0))
    oracle = {(int(f), c, 0): bool(inst.inlier[np.flatnonzero(inst.frames == f)[c]])
              for f in np.unique(inst.frames) for c in range(int((inst.frames == f).sum()))}
    est = estimate_methods(replace(meas, nominal_spacing_mm=tuple(scale)), rows, oracle=oracle,
                           options=calibration_options(threshold_px=2.0))
    assert [e["method"] for e in est] == list(METHODS) * 2
    for e in est:  # same trials: same N and trial index as the trial rows
        assert (e["N"], e["trial"]) in {(int(r["n_frames"]), int(r["trial"])) for r in rows}
    return est


def test_every_method_recovers_the_truth_without_noise():
    from planecal.study.evaluate import calibration_from_row

    rng = np.random.default_rng(11)
    inst = realistic_instance(rng, n_frames=16)
    for e in run_study(inst, inst.truth.scale, 12):
        assert e["status"] == "ok", e
        assert close_to_truth(calibration_from_row(e), inst.truth, 1e-5, 1e-4, 1e-5), e["method"]


def test_outliers_separate_the_methods_that_reject_them():
    """With wrong candidates: the RANSAC methods and the oracles still find the truth (the
    oracle selection is used), the all-candidate ones do not; a wrong nominal scale (5 %)
    only seeds known_scale_ransac, whose refinement still reaches the truth."""
    from planecal.study.evaluate import calibration_from_row

    rng = np.random.default_rng(12)
    inst = realistic_instance(rng, n_frames=20, outlier_fraction=0.3)
    for e in run_study(inst, inst.truth.scale * 1.05, 20):
        ok = close_to_truth(calibration_from_row(e), inst.truth, 1e-4, 1e-3, 1e-4)
        assert ok == (e["method"] not in ("linear_all", "lm_all")), e["method"]
