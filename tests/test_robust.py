"""RANSAC: inliers and accuracy against simulation truth, determinism, the stopping rule."""

import itertools
import math

import numpy as np
import pytest

import planecal.estimation.ransac as robust
from planecal import CalibrationFailedError, InsufficientMeasurementsError
from planecal.estimation.options import RansacOptions
from planecal.geometry import rotation_angle_deg
from planecal.refine import refine
from planecal.robust import ransac, required_iterations
from planecal.simulate.instances import realistic_instance


def accuracy(cal, truth):
    return (
        rotation_angle_deg(cal.rotation, truth.rotation),
        np.linalg.norm(cal.translation - truth.translation),
        np.abs(cal.scale / truth.scale - 1).max() * 100,
    )


@pytest.mark.parametrize("seed", range(5))
def test_ransac_with_outliers_finds_right_inliers(seed):
    rng = np.random.default_rng(100 + seed)
    inst = realistic_instance(rng, n_frames=40, noise_px=0.5, outlier_fraction=0.4)
    assert (~inst.inlier).mean() > 0.3  # 40 % of frames hold a wrong candidate
    res = ransac(inst.planes, inst.segments, threshold_px=3.0, seed=seed, frames=inst.frames)
    np.testing.assert_array_equal(res.inliers, inst.inlier)
    ref = refine(res.calibration, inst.planes[res.inliers], list(inst.segments[res.inliers]))
    rot, trans, scale = accuracy(ref.calibration, inst.truth)
    assert rot < 0.5 and trans < 1.0 and scale < 1.0, (rot, trans, scale)
    rot, trans, scale = accuracy(res.calibration, inst.truth)  # LO already refines
    assert rot < 0.5 and trans < 1.0 and scale < 1.0, (rot, trans, scale)


def test_ransac_is_deterministic():
    rng = np.random.default_rng(5)
    inst = realistic_instance(rng, n_frames=30, noise_px=0.5, outlier_fraction=0.3)
    a = ransac(inst.planes, inst.segments, threshold_px=3.0, seed=3, frames=inst.frames)
    b = ransac(inst.planes, inst.segments, threshold_px=3.0, seed=3, frames=inst.frames)
    assert a.calibration == b.calibration and a.iterations == b.iterations
    np.testing.assert_array_equal(a.inliers, b.inliers)


def test_one_inlier_per_frame_and_plane():
    """Two candidates near the true line in one frame: only one may be an inlier."""
    rng = np.random.default_rng(6)
    inst = realistic_instance(rng, n_frames=20, noise_px=0.3)
    dup_plane = inst.planes[0]
    dup_seg = inst.segments[0] + np.array([[0.0, 0.8], [0.0, 0.8]])  # 0.8 px below
    planes = np.concatenate([inst.planes, dup_plane[None]])
    segs = np.concatenate([inst.segments, dup_seg[None]])
    frames = np.concatenate([inst.frames, inst.frames[:1]])
    res = ransac(planes, segs, threshold_px=3.0, seed=0, frames=frames)
    assert res.inliers[[0, -1]].sum() == 1
    assert res.inliers.sum() == 20


def test_multi_plane_line_takes_one_plane():
    rng = np.random.default_rng(8)
    inst = realistic_instance(rng, n_frames=20, noise_px=0.3)
    other = inst.planes[::-1].copy()  # a second, wrong plane paired with every line
    planes = np.concatenate([inst.planes, other])
    segs = np.concatenate([inst.segments, inst.segments])
    frames = np.concatenate([inst.frames, inst.frames])
    plane_ids = np.r_[np.zeros(20, int), np.ones(20, int)]
    res = ransac(planes, segs, threshold_px=3.0, seed=0, frames=frames, plane_ids=plane_ids)
    assert res.inliers[:20].all() and not res.inliers[20:].any()


def test_errors_on_insufficient_or_hopeless_data():
    rng = np.random.default_rng(9)
    inst = realistic_instance(rng, n_frames=10, noise_px=0.3)
    with pytest.raises(InsufficientMeasurementsError):
        ransac(inst.planes[:3], inst.segments[:3], threshold_px=3.0)
    with pytest.raises(InsufficientMeasurementsError):
        ransac(inst.planes, inst.segments, threshold_px=3.0, frames=np.arange(10) % 3)
    bad = inst.segments.copy()
    bad[:7] = np.nan
    with pytest.raises(InsufficientMeasurementsError):
        ransac(inst.planes, bad, threshold_px=3.0)
    # every candidate wrong: random segments far from the truth
    wrong = rng.uniform(0, 480, size=inst.segments.shape)
    with pytest.raises(CalibrationFailedError):
        ransac(inst.planes, wrong, threshold_px=0.5, seed=1, options=RansacOptions(max_iterations=300))
    with pytest.raises(ValueError):
        ransac(inst.planes, inst.segments, threshold_px=-1)


def test_required_iterations_is_the_exact_probability():
    # every frame holds one measurement: the hypergeometric probability
    for N, I in [(20, 12), (50, 10), (8, 5), (30, 30)]:
        q = np.r_[np.ones(I), np.zeros(N - I)]
        P = math.comb(I, 4) / math.comb(N, 4)
        want = 1 if P == 1 else math.ceil(math.log(1 - 0.99) / math.log(1 - P))
        assert required_iterations(q, 0.99) == want
        # the Fischler-Bolles approximation undersamples (more so for small sets)
        if 0 < P < 1:
            approx = math.ceil(math.log(1 - 0.99) / math.log(1 - (I / N) ** 4))
            assert approx <= want
    # frames with several candidates: brute force over all 4-subsets of frames
    q = np.array([1.0, 0.5, 0.5, 1 / 3, 1.0, 0.0, 1.0, 0.25])
    P = np.mean([np.prod(q[list(c)]) for c in itertools.combinations(range(8), 4)])
    assert required_iterations(q, 0.95) == math.ceil(math.log(0.05) / math.log(1 - P))
    assert required_iterations(np.zeros(6), 0.99) == np.inf


def test_stopping_rule_iteration_count(monkeypatch):
    """A mock solver that returns the truth exactly on all-inlier samples.

    RANSAC must then stop at max(min_iterations, first all-inlier sample, k) where k is
    the hypergeometric requirement for the true inlier set.
    """
    rng = np.random.default_rng(10)
    N, I = 24, 14
    inst = realistic_instance(rng, n_frames=N)
    segs = inst.segments.copy()
    is_in = np.zeros(N, bool)
    is_in[rng.choice(N, I, replace=False)] = True
    segs[~is_in] = rng.uniform(0, 480, size=((~is_in).sum(), 2, 2))
    real = robust.solve_minimal_batch
    calls = {"n": 0, "first": None}

    def mock(P, S, **kwargs):
        out = real(P, S, **kwargs)
        rot, tr, sc, val = out.rotation.copy(), out.translation.copy(), out.scale.copy(), out.valid.copy()
        for k in range(len(P)):
            calls["n"] += 1
            idx = [int(np.flatnonzero((segs == s).all(axis=(1, 2)))[0]) for s in S[k]]
            if is_in[idx].all():
                if calls["first"] is None:
                    calls["first"] = calls["n"]
                rot[k, 0], tr[k, 0], sc[k, 0], val[k] = inst.truth.rotation, inst.truth.translation, inst.truth.scale, [True, False]
            else:
                val[k] = False  # garbage never wins
        return type(out)(rot, tr, sc, val, out.approximate)

    monkeypatch.setattr(robust, "solve_minimal_batch", mock)
    res = ransac(inst.planes, segs, threshold_px=2.0, seed=4,
                 options=RansacOptions(batch_size=1, min_iterations=5, local_optimization=False, confidence=0.99))
    np.testing.assert_array_equal(res.inliers, is_in)
    P = math.comb(I, 4) / math.comb(N, 4)
    k = math.ceil(math.log(0.01) / math.log(1 - P))
    assert res.iterations == max(5, calls["first"], k)


def test_degenerate_motion_raises_a_named_error():
    """Pure translation of the probe over the floor: every image line parallel (Fig. 6a)."""
    from planecal import DegenerateConfigurationError
    from planecal.geometry import clip_line_to_image, invert_rigid, make_transform, transform_planes
    from planecal.simulate.instances import realistic_calibration

    cal = realistic_calibration()
    floor = np.array([0.0, 0.0, 1.0, 0.0])
    R = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]).T
    planes, segs = [], []
    for k in range(12):
        t = np.array([10.0 * k, 5.0 * k, -(60.0 + 2.0 * k)])  # probe y (depth) points along +Z here
        station_from_marker = make_transform(R, t) @ invert_rigid(cal.marker_from_probe)
        pl = transform_planes(invert_rigid(station_from_marker), floor)
        planes.append(pl)
        segs.append(clip_line_to_image(cal.plane_to_image_line(pl)))
    with pytest.raises(DegenerateConfigurationError):
        ransac(np.array(planes), np.array(segs), threshold_px=3.0, options=RansacOptions(max_iterations=200))
    # with the default bound it refuses after the bail-out, not after 100 000 samples
    from planecal.estimation.ransac import DEGENERATE_BAIL_OUT

    with pytest.raises(DegenerateConfigurationError, match=r"all (\d+) minimal samples") as exc:
        ransac(np.array(planes), np.array(segs), threshold_px=3.0)
    drawn = int(__import__("re").search(r"all (\d+) minimal samples", str(exc.value)).group(1))
    assert DEGENERATE_BAIL_OUT <= drawn < 2 * DEGENERATE_BAIL_OUT


def test_exactly_four_frames_gives_the_minimal_answer_flagged():
    rng = np.random.default_rng(12)
    inst = realistic_instance(rng, n_frames=4)
    res = ransac(inst.planes, inst.segments, threshold_px=3.0, seed=0)
    assert not res.confident  # nothing beyond the minimal sample supports it
    from planecal.solvers import solve_minimal

    sols = solve_minimal(inst.planes, inst.segments)
    assert any(np.allclose(res.calibration.matrix, s.matrix, atol=1e-6) for s in sols)


def test_sample_mask_keeps_demoted_measurements_out_of_samples_but_scored():
    """Masked measurements are never drawn (a recording solver sees every sample) and can
    still be inliers; an all-True mask changes nothing."""
    rng = np.random.default_rng(12)
    inst = realistic_instance(rng, n_frames=20, noise_px=0.3, outlier_fraction=0.3)
    mask = np.ones(len(inst.planes), bool)
    mask[np.flatnonzero(inst.inlier)[:5]] = False  # five true lines demoted
    seen = []

    def recording(P, S):
        seen.append(S.copy())
        return robust.solve_minimal_batch(P, S, on_complex="nearest")

    res = ransac(inst.planes, inst.segments, threshold_px=3.0, seed=2, frames=inst.frames, sample_mask=mask, solver=recording)
    drawn = np.concatenate(seen).reshape(-1, 2, 2)
    for k in np.flatnonzero(~mask):
        assert not np.any(np.all(drawn == inst.segments[k], axis=(1, 2)))
    np.testing.assert_array_equal(res.inliers, inst.inlier)  # the demoted true lines still count
    a = ransac(inst.planes, inst.segments, threshold_px=3.0, seed=2, frames=inst.frames)
    b = ransac(inst.planes, inst.segments, threshold_px=3.0, seed=2, frames=inst.frames, sample_mask=np.ones(len(mask), bool))
    assert a.calibration == b.calibration and a.iterations == b.iterations


def test_solver_and_sample_size_are_arguments():
    """A 5-measurement solver (Algorithm 2 on the first 4, as a stand-in) runs in the same loop."""
    rng = np.random.default_rng(13)
    inst = realistic_instance(rng, n_frames=20, noise_px=0.3, outlier_fraction=0.2)
    sizes = set()

    def five(P, S):
        sizes.add(P.shape[1])
        return robust.solve_minimal_batch(P[:, :4], S[:, :4], on_complex="nearest")

    res = ransac(inst.planes, inst.segments, threshold_px=3.0, seed=0, frames=inst.frames, solver=five, sample_size=5)
    assert sizes == {5}
    np.testing.assert_array_equal(res.inliers, inst.inlier)


def test_problem_subset_scores_as_the_subset_checked_afresh():
    """``Problem.subset`` (the competing-model search's measurement set) against a second
    construction: ``check_inputs`` on the subset's arrays. Same ids' order, hence the same slot
    assignment and MSAC cost for any model, with several candidates per frame and two planes."""
    from planecal.estimation.scoring import Scorer, cal_arrays, check_inputs

    rng = np.random.default_rng(21)
    inst = realistic_instance(rng, n_frames=20, noise_px=0.3, outlier_fraction=0.5)
    planes = np.concatenate([inst.planes, inst.planes[::-1]])
    segs = np.concatenate([inst.segments, inst.segments])
    frames = np.concatenate([inst.frames, inst.frames])
    plane_ids = np.r_[np.zeros(len(inst.planes), int), np.ones(len(inst.planes), int)]
    full = check_inputs(planes, segs, 3.0, 0.99, frames, None, plane_ids, None, 4)
    keep = rng.random(len(full.idx)) < 0.6
    sub = full.subset(keep)
    fresh = check_inputs(planes[full.idx[keep]], segs[full.idx[keep]], 3.0, 0.99, frames[full.idx[keep]], None,
                         plane_ids[full.idx[keep]], None, 4)
    for a in ("frame_idx", "slot", "line", "planes", "segments"):
        np.testing.assert_array_equal(getattr(sub, a), getattr(fresh, a), err_msg=a)
    assert sub.sampleable.all() and sub.n_frames == fresh.n_frames
    for cal in (inst.truth, robust.Calibration(inst.truth.rotation, inst.truth.translation + 2.0, inst.truth.scale)):
        r1, e1 = Scorer(sub.planes, sub.segments, sub.slot, sub.line, 3.0).errors(*cal_arrays(cal))
        r2, e2 = Scorer(fresh.planes, fresh.segments, fresh.slot, fresh.line, 3.0).errors(*cal_arrays(cal))
        a = Scorer(sub.planes, sub.segments, sub.slot, sub.line, 3.0).assign(r1[0], e1[0])
        b = Scorer(fresh.planes, fresh.segments, fresh.slot, fresh.line, 3.0).assign(r2[0], e2[0])
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1]


def test_the_loop_keeps_no_refined_model_the_sampling_cannot_draw():
    """A refinement that walks onto measurements no sample can draw (here: a refined model
    whose inliers are all unsampleable, cheaper than anything) is not kept: its stopping rule
    would be infinite and the search would run to max_iterations. The loop keeps the unrefined
    model and stops at min_iterations; switching the check off, it runs to the bound."""
    from planecal.estimation.robust_loop import FrameSampler, run_ransac

    frame_idx = np.repeat(np.arange(10), 2)  # 10 frames, a sampleable and a demoted measurement each
    sampleable = np.tile([True, False], 10)

    class Fake:
        sample_size = 4

        def generate(self, samples):
            return samples

        def score(self, hyps):
            return np.full((len(hyps), 1), 10.0), np.full((len(hyps), 1), 10), len(hyps)

        def hypothesis(self, hyps, k, j):
            return "sampled"

        def evaluate(self, model):
            return sampleable.copy(), 10.0  # the sampled model: every sampleable measurement

        def refine(self, model, inl, cost, best_inliers=None):
            return "walked", ~sampleable, 1.0  # onto the demoted ones, and cheaper

    run = run_ransac(Fake(), FrameSampler(frame_idx, sampleable, 4, np.random.default_rng(0)), confidence=0.99,
                     min_iterations=20, max_iterations=500)
    assert run.model == "sampled" and run.iterations == 20 and run.reached


@pytest.mark.skipif(not __import__("planecal.estimation.scoring_kernel", fromlist=["x"]).AVAILABLE,
                    reason="numba not installed")
@pytest.mark.parametrize("shared", [False, True], ids=["one_plane_per_line", "lines_paired_with_every_plane"])
def test_compiled_scorer_equals_the_array_code(shared):
    """The compiled MSAC cost, wide support and bail-out hits against the array code (the
    reference, ``Scorer.errors`` then ``scores``/``support``) on hypotheses near the truth, far
    from it, with non-finite and degenerate measurements: the same supports and hits, costs
    equal to 1e-12 relative (the two sum in different orders)."""
    from planecal.estimation.scoring import Scorer, check_inputs
    from planecal.geometry import rotvec_to_matrix

    rng = np.random.default_rng(31)
    inst = realistic_instance(rng, n_frames=30, noise_px=0.5, outlier_fraction=0.3)
    planes, segs, frames = inst.planes, inst.segments.copy(), inst.frames
    plane_ids = np.zeros(len(planes), int)
    if shared:  # each line paired with a second plane too, 0.2 mm off (multi-plane data): within
        # the threshold of both, so that the one-plane-per-line step decides
        planes = np.concatenate([planes, planes + np.r_[0.0, 0.0, 0.0, 0.2]])
        segs = np.concatenate([segs, segs])
        frames = np.concatenate([frames, frames])
        plane_ids = np.r_[plane_ids, np.ones(len(inst.planes), int)]
    prob = check_inputs(planes, segs, 3.0, 0.99, frames, None, plane_ids, None, 4)
    segs_used = prob.segments.copy()
    segs_used[3] = np.nan  # a non-finite residual: an outlier in both codes
    planes_used = prob.planes.copy()
    planes_used[5, :3] = [0.0, 0.0, 1.0]  # a plane whose image line can be degenerate
    H = 300
    truth = inst.truth
    R = rotvec_to_matrix(rng.normal(scale=np.r_[np.full(100, 0.002), np.full(200, 0.3)][:, None], size=(H, 3))) @ truth.rotation
    t = truth.translation + rng.normal(scale=np.r_[np.full(100, 0.5), np.full(200, 20.0)][:, None], size=(H, 3))
    s = truth.scale * (1 + rng.normal(scale=0.01, size=(H, 2)))
    s[7] = 0.0  # every line degenerate: g = 0
    kw = dict(planes=planes_used, segments=segs_used, slot=prob.slot, line=prob.line, threshold=3.0)
    ref, got = Scorer(**kw, compiled=False), Scorer(**kw, compiled=True)
    assert ref.shared_lines == shared
    c_ref, w_ref = ref.score_and_support(R, t, s, 9.0)
    c_got, w_got = got.score_and_support(R, t, s, 9.0)
    r, e = ref.errors(R, t, s)
    np.testing.assert_array_equal(c_ref, ref.scores(r, e))  # the reference is the array code
    np.testing.assert_array_equal(w_got, w_ref)
    np.testing.assert_allclose(c_got, c_ref, rtol=1e-12, atol=0)
    assert w_ref[7] == 0 and np.median(w_ref[:100]) > 20 and np.median(w_ref[100:]) < 5  # degenerate, near, far
    np.testing.assert_array_equal(got.hits(R, t, s, 9.0), ref.hits(R, t, s, 9.0))
    np.testing.assert_array_equal(ref.hits(R, t, s, 9.0), (e <= 9.0).sum(axis=1))
    for k in list(range(0, 100, 7)) + [7, 150, 299]:  # one hypothesis: the inliers and cost of the assignment
        inl_ref, cost_ref = ref.assign_model(R[k], t[k], s[k])
        inl_got, cost_got = got.assign_model(R[k], t[k], s[k])
        np.testing.assert_array_equal(inl_got, inl_ref)
        np.testing.assert_allclose(cost_got, cost_ref, rtol=1e-12)
        np.testing.assert_allclose(cost_ref, c_ref[k], rtol=1e-12)
        assert inl_ref.sum() == ref.assign(r[k], e[k])[0].sum()
        np.testing.assert_array_equal(got.assign_model(R[k], t[k], s[k], 9.0)[0], ref.assign(r[k], e[k], 9.0)[0])
    if shared:  # the step is exercised: without it the slots of the second plane fill too
        lone = Scorer(**kw, compiled=False)
        lone.shared_lines = False
        assert (lone.score_and_support(R, t, s, 9.0)[1] > w_ref)[:100].mean() > 0.5


@pytest.mark.skipif(not robust.gauss_newton_kernel.AVAILABLE, reason="numba not installed")
def test_compiled_gauss_newton_step_equals_the_array_code():
    """The local optimisation's compiled step against the array code (the reference) from
    perturbed models on 50 simulated instances: the same model to 1e-12 relative, the same
    predicted change; singular normal equations (all points on one plane through one line)
    raise LinAlgError in both."""
    from planecal.estimation.refine import residuals_and_jacobian
    from planecal.geometry import rotvec_to_matrix

    rng = np.random.default_rng(17)
    lower = 0
    for _ in range(50):
        inst = realistic_instance(rng, n_frames=int(rng.integers(5, 40)), noise_px=0.5)
        n, d = np.repeat(inst.planes[:, :3], 2, axis=0), np.repeat(inst.planes[:, 3], 2)
        p = inst.segments.reshape(-1, 2)
        T = inst.truth
        R = rotvec_to_matrix(rng.normal(scale=0.02, size=3)) @ T.rotation
        t = T.translation + rng.normal(scale=2.0, size=3)
        s = T.scale * (1 + rng.normal(scale=0.02, size=2))
        ref = robust.gauss_newton_step(R, t, s, n, d, p, compiled=False)
        got = robust.gauss_newton_step(R, t, s, n, d, p, compiled=True)
        for a, b in zip(got[:3], ref[:3]):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
        np.testing.assert_allclose(got[3], ref[3], rtol=1e-10)
        cost = [float(np.sum(residuals_and_jacobian(*m, n, d, p)[0] ** 2)) for m in ((R, t, s), got[:3])]
        lower += cost[1] < cost[0]
    assert lower == 50  # each a step down the cost (the instances are not trivial)
    # planes whose normals are orthogonal to the image's u axis: ax does not act (a zero column)
    flat = (np.tile([0.0, 0.6, 0.8], (8, 1)), rng.normal(size=8), rng.uniform(0, 400, size=(8, 2)))
    for compiled in (False, True):
        with pytest.raises(np.linalg.LinAlgError):
            robust.gauss_newton_step(np.eye(3), np.zeros(3), np.ones(2), *flat, compiled=compiled)
