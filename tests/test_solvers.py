"""Minimal solvers against the ground truth of generated instances, a second derivation
(the paper's eq. 14 construction), a vectorised twin, and OpenCV's P3P."""

import itertools
import zlib

import cv2
import numpy as np
import pytest

from planecal import Calibration
from planecal.geometry import skew
from planecal.simulate.instances import random_calibration, random_instance, random_segment, realistic_instance
from planecal.solvers import solve_known_scale, solve_minimal, solve_minimal_batch
from planecal.solvers.batch_kernel import AVAILABLE as COMPILED_AVAILABLE
from planecal.solvers.p3p import p3p_signed

#: The batch solver's two paths: the array code (the reference) and the compiled kernel (numba).
BATCH_PATHS = [pytest.param(False, id="numpy"),
               pytest.param(True, id="compiled", marks=pytest.mark.skipif(not COMPILED_AVAILABLE, reason="numba not installed"))]


def rel_error(a: Calibration, b: Calibration) -> float:
    return float(np.abs(a.matrix - b.matrix).max() / np.abs(b.matrix).max())


def constraint_residual(cal: Calibration, planes, segments) -> float:
    """Largest distance (mm) of a mapped end point from its plane."""
    X = cal.image_to_marker(segments)  # (K, 2, 3)
    n = planes[:, None, :3] / np.linalg.norm(planes[:, None, :3], axis=-1, keepdims=True)
    d = planes[:, None, 3] / np.linalg.norm(planes[:, :3], axis=-1)[:, None]
    return float(np.abs((X * n).sum(-1) + d).max())


def check_valid_solution(cal: Calibration, planes, segments):
    R = cal.rotation
    assert np.abs(R.T @ R - np.eye(3)).max() < 1e-9
    assert np.linalg.det(R) > 0
    assert np.all(cal.scale > 0)
    # relative to the size of the mapped points
    size = np.abs(cal.image_to_marker(segments)).max() + 1.0
    assert constraint_residual(cal, planes, segments) < 1e-7 * size


# --------------------------------------------------------------------------- Algorithm 2
@pytest.mark.parametrize("generator", ["random", "realistic"])
def test_minimal_finds_ground_truth_noise_free(generator):
    rng = np.random.default_rng(20261213)
    # a few hundred instances here; python -m planecal.bench checks the same on 10,000
    n, found, counts = 1_000 if generator == "random" else 300, 0, []
    for _ in range(n):
        if generator == "random":
            inst = random_instance(rng)
        else:
            full = realistic_instance(rng, n_frames=4)
            inst = full
        sols = solve_minimal(inst.planes, inst.segments)
        counts.append(len(sols))
        assert len(sols) <= 2
        for s in sols:
            check_valid_solution(s, inst.planes, inst.segments)
        found += any(rel_error(s, inst.truth) < 1e-6 for s in sols)
    assert found / n >= 0.999, f"ground truth found in {found}/{n} instances"


def eq14_solutions(planes, segments):
    """The paper's construction (eq. 14), written independently of the library.

    For each pair (i, j): p_ij = l_i x l_j (homogeneous), d_ij = n_i x n_j, and for each
    third plane k the point M_ijk; [d_ij]x (H p_ij + w_ij t - w_ij M_ijk) = 0, i.e.
    (p_ij^T kron [d_ij]x) (h1, h2, t) = w_ij [d_ij]x M_ijk. All 12 instances are stacked;
    the solution family is the 2-dimensional null space of the augmented matrix.
    """
    n, d = planes[:, :3], planes[:, 3]
    hom = np.concatenate([segments, np.ones((4, 2, 1))], axis=-1)
    lines = np.cross(hom[:, 0], hom[:, 1])
    rows, rhs = [], []
    for i, j in itertools.combinations(range(4), 2):
        p = np.cross(lines[i], lines[j])
        p = p / np.linalg.norm(p)
        dij = np.cross(n[i], n[j])
        Dx = skew(dij)
        for k in set(range(4)) - {i, j}:
            N3 = np.stack([n[i], n[j], n[k]])
            M = np.linalg.solve(N3, -np.array([d[i], d[j], d[k]]))
            rows.append(np.kron(p[None, :], Dx))
            rhs.append(p[2] * Dx @ M)
    A = np.concatenate(rows)
    b = np.concatenate(rhs)
    aug = np.concatenate([A, -b[:, None]], axis=1)
    _, sv, Vt = np.linalg.svd(aug)
    y1, y2 = Vt[-1], Vt[-2]
    # x = (alpha y1 + gamma y2) with last coordinate 1: one free parameter
    # h1.h2 = 0 on y(s) = y1 + s y2 (scaled so that y[9] = 1) -> quadratic in s
    def h1h2(s):
        y = y1 + s * y2
        y = y / y[9]
        return y[0:3] @ y[3:6]

    # h1.h2 as a function of s is a ratio of quadratics: numerator q(s) = (y1+s y2)_h1 . (y1+s y2)_h2
    a = y2[0:3] @ y2[3:6]
    bq = y1[0:3] @ y2[3:6] + y2[0:3] @ y1[3:6]
    c = y1[0:3] @ y1[3:6]
    sols = []
    for s in np.roots([a, bq, c]):
        if abs(s.imag) > 1e-9 * (1 + abs(s.real)):
            continue
        y = y1 + s.real * y2
        y = y / y[9]
        h1, h2, t = y[0:3], y[3:6], y[6:9]
        assert abs(h1h2(s.real)) < 1e-6 * np.linalg.norm(h1) * np.linalg.norm(h2)
        sols.append(Calibration.from_h(h1, h2, t))
    return sols, sv


def test_endpoint_system_equals_eq14_construction():
    rng = np.random.default_rng(7)
    compared = 0
    for _ in range(300):
        inst = random_instance(rng, noise_px=1.0)  # noisy: the equivalence is exact anyway
        mine = solve_minimal(inst.planes, inst.segments, on_complex="drop")
        theirs, sv = eq14_solutions(inst.planes, inst.segments)
        # the 12 instances of eq. 14 hold exactly 8 independent constraints (paper 4.2)
        assert sv[8] < 1e-8 * sv[0] and sv[7] > 1e-8 * sv[0]
        assert len(mine) == len(theirs)
        for s in theirs:
            assert min(rel_error(m, s) for m in mine) < 1e-7
        compared += len(theirs)
    assert compared > 300


@pytest.mark.parametrize("compiled", BATCH_PATHS)
def test_batch_matches_minimal(compiled):
    rng = np.random.default_rng(11)
    insts = [random_instance(rng, noise_px=rng.choice([0.0, 0.5])) for _ in range(500)]
    P = np.array([i.planes for i in insts])
    S = np.array([i.segments for i in insts])
    batch = solve_minimal_batch(P, S, compiled=compiled)
    assert batch.rotation.shape == (500, 2, 3, 3)
    assert batch.translation.shape == (500, 2, 3)
    assert batch.scale.shape == (500, 2, 2)
    assert batch.valid.shape == (500, 2)
    for k, inst in enumerate(insts):
        ref = solve_minimal(inst.planes, inst.segments)
        got = batch.calibrations(k)
        assert len(got) == len(ref), k
        for r in ref:
            assert min(rel_error(g, r) for g in got) < 1e-9, k


@pytest.mark.parametrize("compiled", BATCH_PATHS)
def test_batch_finds_ground_truth(compiled):
    rng = np.random.default_rng(5)
    insts = [random_instance(rng) for _ in range(2_000)]  # 100,000 in python -m planecal.bench
    batch = solve_minimal_batch(np.array([i.planes for i in insts]), np.array([i.segments for i in insts]),
                                compiled=compiled)
    found = sum(any(rel_error(c, i.truth) < 1e-6 for c in batch.calibrations(k)) for k, i in enumerate(insts))
    assert found / len(insts) >= 0.999


# --------------------------------------------------------------------------- degeneracies
def degenerate_instance(kind: str, rng):
    cal = random_calibration(rng)
    if kind == "parallel_lines":
        # every image line horizontal: a translational ambiguity along the lines (Fig. 6a)
        segs = np.array([[[50.0, v], [600.0, v]] for v in (60.0, 170.0, 280.0, 430.0)])
        X = cal.image_to_marker(segs)
        planes = []
        for x in X:
            D = x[1] - x[0]
            n = np.cross(D, rng.normal(size=3))
            n /= np.linalg.norm(n)
            planes.append(np.append(n, -n @ x[0]))
    else:
        segs = np.array([random_segment(rng) for _ in range(4)])
        X = cal.image_to_marker(segs)
        M = cal.image_to_marker(np.array([320.0, 240.0])) + rng.normal(size=3) * 30
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        planes = []
        for x in X:
            D = x[1] - x[0]
            if kind == "parallel_intersections":
                n = np.cross(D, axis)  # every normal orthogonal to one axis (Fig. 6b)
            else:  # coincident triple points: every plane through M (Fig. 6c)
                n = np.cross(D, M - x[0])
            n /= np.linalg.norm(n)
            planes.append(np.append(n, -n @ x[0]))
    return np.array(planes), segs, cal


@pytest.mark.parametrize("kind", ["parallel_lines", "parallel_intersections", "coincident_points"])
def test_degenerate_configurations_give_no_solution(kind):
    rng = np.random.default_rng(zlib.crc32(kind.encode()))
    for _ in range(50):
        planes, segs, cal = degenerate_instance(kind, rng)
        # the truth does satisfy the data: the configuration is consistent but ambiguous
        assert constraint_residual(cal, planes, segs) < 1e-8 * (1 + np.abs(cal.translation).max())
        assert solve_minimal(planes, segs) == []
        b = solve_minimal_batch(planes[None], segs[None])
        assert not b.valid.any()
        assert np.all(np.isnan(b.rotation))


def test_fewer_than_four_and_nan_give_no_solution():
    rng = np.random.default_rng(0)
    inst = random_instance(rng)
    assert solve_minimal(inst.planes[:3], inst.segments[:3]) == []
    assert solve_minimal(np.zeros((0, 4)), np.zeros((0, 2, 2))) == []
    for bad in ("plane", "segment"):
        P, S = inst.planes.copy(), inst.segments.copy()
        (P if bad == "plane" else S)[2].flat[1] = np.nan
        assert solve_minimal(P, S) == []
        assert not solve_minimal_batch(P[None], S[None]).valid.any()
        assert solve_known_scale(P[:3], S[:3], inst.truth.scale) == []
    # a batch mixing good and bad samples keeps the good ones
    P = np.stack([inst.planes, inst.planes])
    S = np.stack([inst.segments, inst.segments])
    S[1, 0, 0, 0] = np.inf
    v = solve_minimal_batch(P, S).valid
    assert v[0].any() and not v[1].any()
    with pytest.raises(ValueError):
        solve_minimal(np.zeros((4, 3)), np.zeros((4, 2, 2)))


# --------------------------------------------------------------------------- Algorithm 1
def test_known_scale_finds_ground_truth_noise_free():
    rng = np.random.default_rng(99)
    n, found, max_count = 300, 0, 0  # 10,000 in python -m planecal.bench
    for _ in range(n):
        inst = random_instance(rng, n=3)
        sols = solve_known_scale(inst.planes, inst.segments, inst.truth.scale)
        max_count = max(max_count, len(sols))
        assert len(sols) <= 8
        for s in sols:
            check_valid_solution(s, inst.planes, inst.segments)
            np.testing.assert_allclose(s.scale, inst.truth.scale)
        found += any(rel_error(s, inst.truth) < 1e-6 for s in sols)
    assert found / n >= 0.999, f"ground truth found in {found}/{n}"
    assert max_count == 8  # depths of both signs: more than a camera P3P's 4


def test_known_scale_degenerate():
    rng = np.random.default_rng(4)
    cal = random_calibration(rng)
    # parallel image lines
    segs = np.array([[[50.0, v], [600.0, v]] for v in (60.0, 200.0, 400.0)])
    planes = np.array([np.append(np.cross(x[1] - x[0], rng.normal(size=3)) / np.linalg.norm(np.cross(x[1] - x[0], rng.normal(size=3))), 0) for x in cal.image_to_marker(segs)])
    assert solve_known_scale(planes, segs, cal.scale) == []
    # coplanar normals (no common point of the three planes)
    p, s, c = degenerate_instance("parallel_intersections", rng)
    assert solve_known_scale(p[:3], s[:3], c.scale) == []
    # concurrent lines
    centre = np.array([320.0, 240.0])
    segs = np.array([[centre + 200 * np.array([np.cos(a), np.sin(a)]), centre - 150 * np.array([np.cos(a), np.sin(a)])] for a in (0.1, 1.0, 2.0)])
    from planecal.simulate.instances import plane_through_segment

    planes = np.array([plane_through_segment(rng, c, sg) for sg in segs])
    assert solve_known_scale(planes, segs, c.scale) == []
    assert solve_known_scale(planes[:2], segs[:2], c.scale) == []


def test_p3p_step_matches_opencv():
    """The signed P3P of Algorithm 1 against cv2.solveP3P where all depths are positive.

    Camera frame = marker frame moved to the common point M and rotated so that every
    direction d_ij (sign chosen towards its point) has positive z; object points = the
    scan-plane points P'_ij. OpenCV's solutions (R, t) give camera-frame points whose
    norms are the depths.
    """
    from planecal.simulate.instances import random_instance
    from planecal.solvers.known_scale import _p3p_instance

    rng = np.random.default_rng(1234)
    compared = 0
    while compared < 200:
        inst = random_instance(rng, n=3)
        cal = inst.truth
        got = _p3p_instance(inst.planes, inst.segments, cal.scale)
        if got is None:
            continue
        M, dirs, pts = got
        world = pts @ cal.rotation.T + cal.translation  # true P_ij in the marker frame
        depth = np.einsum("ij,ij->i", world - M, dirs)
        b = dirs * np.sign(depth)[:, None]
        z = b.sum(0)
        z /= np.linalg.norm(z)
        if np.min(b @ z) < 0.2:
            continue  # cannot all be in front of one camera with a sane field of view
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        Rc = np.stack([x, np.cross(z, x), z])  # rows: camera axes in the marker frame
        bc = b @ Rc.T
        img = (bc[:, :2] / bc[:, 2:]).astype(np.float64)
        n_cv, rvecs, tvecs = cv2.solveP3P(pts.astype(np.float64), img, np.eye(3), None, flags=cv2.SOLVEPNP_P3P)
        cv_depths = []
        for k in range(n_cv):
            Rk, _ = cv2.Rodrigues(np.asarray(rvecs[k], dtype=np.float64).reshape(3, 1))
            cam = pts @ Rk.T + tvecs[k].ravel()
            cv_depths.append(np.linalg.norm(cam, axis=1))
        ours = p3p_signed(dirs, [np.linalg.norm(pts[0] - pts[1]), np.linalg.norm(pts[0] - pts[2]), np.linalg.norm(pts[1] - pts[2])])
        # our signed depths along the flipped bearings
        ours_pos = [s * np.sign(depth) for s in ours if np.all(s * np.sign(depth) > 0)]
        assert len(ours_pos) == n_cv
        for c in cv_depths:
            assert min(np.abs(o - c).max() / np.abs(c).max() for o in ours_pos) < 1e-5
        assert min(np.abs(o - np.abs(depth)).max() for o in ours_pos) < 1e-6 * (1 + np.abs(depth).max())
        compared += 1


@pytest.mark.parametrize("compiled", BATCH_PATHS)
def test_inconsistent_data_never_returns_a_non_solution(compiled):
    """Random planes and random segments: whatever is returned solves the equations."""
    rng = np.random.default_rng(77)
    returned = 0
    for _ in range(400):  # 10,000 in python -m planecal.bench
        n = rng.normal(size=(4, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        planes = np.concatenate([n, rng.uniform(-200, 200, (4, 1))], axis=1)
        segs = np.array([random_segment(rng) for _ in range(4)])
        for s in solve_minimal(planes, segs):
            check_valid_solution(s, planes, segs)
            returned += 1
        b = solve_minimal_batch(planes[None], segs[None], compiled=compiled)
        for s in b.calibrations(0):
            check_valid_solution(s, planes, segs)
    assert returned > 200  # most random instances have real solutions


@pytest.mark.parametrize("compiled", BATCH_PATHS)
def test_empty_batch(compiled):
    b = solve_minimal_batch(np.zeros((0, 4, 4)), np.zeros((0, 4, 2, 2)), compiled=compiled)
    assert b.rotation.shape == (0, 2, 3, 3) and b.valid.shape == (0, 2)


def _matrices(sol):
    M = np.zeros(sol.rotation.shape[:2] + (4, 4))
    M[..., :3, :2] = sol.h
    M[..., :3, 2] = sol.rotation[..., :, 2]
    M[..., :3, 3] = sol.translation
    M[..., 3, 3] = 1
    return M


@pytest.mark.skipif(not COMPILED_AVAILABLE, reason="numba not installed")
@pytest.mark.parametrize("on_complex", ["drop", "nearest"])
def test_compiled_batch_equals_the_array_code(on_complex):
    """The compiled kernel against the array code (the reference) on random instances, noise-free
    and with 0.5 px, degenerate and non-finite ones included: the same solution slots, valid and
    approximate, and the same solutions. Relative difference of the 4x4 matrices: <= 1e-12
    wherever the array code reproduces the ground truth to 1e-13 (most solutions); elsewhere the
    two codes' different summation orders (numpy's pairwise sums and BLAS products against
    sequential sums) are amplified by the conditioning of that root: <= 1e-12 for 98 % of all
    solutions, <= 1e-7 for every one."""
    rng = np.random.default_rng(21)
    insts = [random_instance(rng, noise_px=rng.choice([0.0, 0.5])) for _ in range(4000)]
    P = np.array([i.planes for i in insts])
    S = np.array([i.segments for i in insts])
    P[5, 2] = np.nan  # non-finite
    S[6, 1, 1] = S[6, 1, 0]  # a zero-length segment
    P[7, :, :3] = P[7, 0, :3]  # all planes parallel
    ref = solve_minimal_batch(P, S, on_complex=on_complex, compiled=False)
    got = solve_minimal_batch(P, S, on_complex=on_complex, compiled=True)
    assert np.array_equal(got.valid, ref.valid) and np.array_equal(got.approximate, ref.approximate)
    assert not ref.valid[5:8].any()
    T = np.array([i.truth.matrix for i in insts])
    size = np.abs(T).max(axis=(-1, -2))[:, None]
    diff = (np.abs(_matrices(got) - _matrices(ref)).max(axis=(-1, -2)) / size)[ref.valid]
    truth_err = (np.abs(_matrices(ref) - T[:, None]).max(axis=(-1, -2)) / size)[ref.valid]
    assert np.all(np.isnan(got.rotation[~ref.valid]))
    assert diff[truth_err < 1e-13].max() <= 1e-12
    assert np.mean(diff <= 1e-12) >= 0.98
    assert diff.max() <= 1e-7
