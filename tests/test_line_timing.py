"""Echo points of a moving probe corrected for their scan lines' firing times: exact synthetic
frames (each point on the line its scan line saw at its own instant) against the truth."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import calibration_options

from planecal.estimation.procedure import calibrate_sequence
from planecal.geometry import clip_line_to_image, invert_rigid, make_transform, rotvec_to_matrix, skew, transform_planes
from planecal.measurements import FrameMeasurements, SequenceMeasurements
from planecal.measurements.line_timing import (
    LineTiming,
    calibrate_with_line_timing,
    correct_points,
    marker_twists,
    sweep_motion_mm,
    unmodelled_motion_warning,
)
from planecal.scan_geometry import ScanGeometry
from planecal.simulate.instances import realistic_calibration

SIZE = (640, 480)
SWEEP_S = 0.085
FLOOR = np.array([0.0, 0.0, 1.0, 0.0])
TIMING = LineTiming(-SWEEP_S / (SIZE[0] - 1), ScanGeometry("linear", np.ones(2), face_row=0.0), 0.5 * (SIZE[0] - 1))


def _moved(T, twist, dt):
    """``T exp(dt [omega, v])`` for a constant body velocity (the exact screw motion), (K, 4, 4)
    for times ``dt`` (K,) (SE(3) exponential: Rodrigues, and ``V`` for the translation)."""
    dt = np.atleast_1d(np.asarray(dt, float))
    phi = np.outer(dt, twist[:3])
    th = np.linalg.norm(phi, axis=1)[:, None, None]
    K = skew(phi)
    safe = np.where(th > 1e-12, th, 1.0)
    V = (np.eye(3) + np.where(th > 1e-12, (1 - np.cos(safe)) / safe**2, 0.5) * K
         + np.where(th > 1e-12, (safe - np.sin(safe)) / safe**3, 1 / 6) * (K @ K))
    E = np.tile(np.eye(4), (dt.size, 1, 1))
    E[:, :3, :3] = rotvec_to_matrix(phi)
    E[:, :3, 3] = np.einsum("kij,kj->ki", V, np.outer(dt, twist[3:]))
    return T @ E


def _frame(rng, cal, twist):
    """A station_from_marker pose at the reference time whose floor line crosses the image, and
    the echo points each scan line saw at its own instant (exact, noise-free)."""
    marker_from_probe = cal.marker_from_probe
    while True:
        base = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]).T
        R_sp = base @ rotvec_to_matrix(np.radians(rng.uniform(-25, 25, 3)))
        target = rng.uniform([0.3 * SIZE[0], 0.3 * SIZE[1]], [0.7 * SIZE[0], 0.8 * SIZE[1]])
        Xp = np.array([cal.scale[0] * target[0], cal.scale[1] * target[1], 0.0])
        t_sp = np.array([*rng.uniform(-80, 80, 2), 0.0]) - R_sp @ Xp
        t_sp[2] = -(R_sp @ Xp)[2]
        T = make_transform(R_sp, t_sp) @ invert_rigid(marker_from_probe)  # station_from_marker at t_c
        line = cal.plane_to_image_line(transform_planes(invert_rigid(T), FLOOR))
        seg = clip_line_to_image(line, SIZE, margin=2.0)
        if seg is not None and abs(seg[1, 0] - seg[0, 0]) > 0.6 * SIZE[0]:
            break
    u = np.arange(seg[:, 0].min() + 2, seg[:, 0].max() - 2, 4.0)
    Tu = _moved(T, twist, TIMING.offsets(np.stack([u, np.zeros_like(u)], 1)))
    L = cal.plane_to_image_line(transform_planes(invert_rigid(Tu), FLOOR))
    v = -(L[:, 0] * u + L[:, 2]) / L[:, 1]
    keep = (v >= 0) & (v < SIZE[1])
    return T, line, np.stack([u[keep], v[keep]], 1)


def _twist(rng, speed_mm_s=60.0, spin_deg_s=20.0):
    w = rng.normal(size=3)
    v = rng.normal(size=3)
    return np.concatenate([np.radians(spin_deg_s) * w / np.linalg.norm(w), speed_mm_s * v / np.linalg.norm(v)])


def test_corrected_points_lie_on_the_reference_time_line():
    rng = np.random.default_rng(0)
    cal = realistic_calibration()
    for _ in range(5):
        tw = _twist(rng)
        T, line, pts = _frame(rng, cal, tw)
        plane = transform_planes(invert_rigid(T), FLOOR)
        raw = np.abs(pts @ line[:2] + line[2])
        fixed = correct_points(pts, tw, plane, cal, TIMING)
        after = np.abs(fixed @ line[:2] + line[2])
        assert raw.max() > 2.0  # the sweep moves the ends by px
        assert after.max() < 0.02 * raw.max() + 1e-3, (raw.max(), after.max())
        np.testing.assert_allclose(fixed[:, 0], pts[:, 0])  # linear probe: along the column


def test_marker_twists_against_a_screw_motion():
    rng = np.random.default_rng(2)
    tw = _twist(rng)
    T0 = make_transform(rotvec_to_matrix([0.3, -0.2, 0.1]), [10.0, -5.0, 200.0])
    t = np.arange(0, 1.0, 0.02)
    poses = _moved(T0, tw, t)
    est, ok = marker_twists(t, poses, [0.3, 0.51, 2.0])
    assert ok.tolist() == [True, True, False]
    np.testing.assert_allclose(est[0], tw, rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(est[1], tw, rtol=1e-3, atol=1e-6)


def _sequence(rng, cal, n=30, noise_px=0.15):
    frames, twists = [], {}
    for i in range(n):
        tw = _twist(rng)
        T, _, pts = _frame(rng, cal, tw)
        pts = pts + rng.normal(0, noise_px, pts.shape)
        seg = np.array([pts[0], pts[-1]])
        frames.append(FrameMeasurements(i, transform_planes(invert_rigid(T), FLOOR)[None], seg[None], np.ones(1), [pts]))
        twists[i] = tw
    return SequenceMeasurements("moving", "single_plane", frames, image_size=SIZE), twists


def _error_mm(cal, truth):
    grid = np.stack(np.meshgrid(np.linspace(0, SIZE[0] - 1, 9), np.linspace(0, SIZE[1] - 1, 7)), -1).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum((grid @ (cal.h - truth.h).T + cal.translation - truth.translation) ** 2, 1))))


def test_calibration_of_a_moving_sweep_with_and_without_the_firing_times():
    """Frames acquired at 60 mm/s and 20 deg/s with an 85 ms sweep: the uncorrected calibration
    is off by mm, the corrected one by what the 0.15 px noise leaves (compare the same frames
    acquired still)."""
    rng = np.random.default_rng(4)
    truth = realistic_calibration()
    meas, twists = _sequence(rng, truth)
    opts = calibration_options(seed=0, uncertainty=False)
    run = lambda m: calibrate_sequence(m, options=opts)  # noqa: E731
    plain = run(meas)
    fixed, report = calibrate_with_line_timing(meas, twists, TIMING, run)
    e_plain, e_fixed = _error_mm(plain.calibration, truth), _error_mm(fixed.calibration, truth)
    assert e_plain > 0.5 and e_fixed < 0.1, (e_plain, e_fixed)
    assert fixed.rms_px < 0.5 * plain.rms_px
    assert report["frames_over_tolerance"] == len(meas.frames) and report["sweep_motion_mm"]["p50"] > 0.5
    # a second correction pass changes the calibration by far less than the first
    p = [np.array(x["params"]) for x in report["passes"]]
    assert np.abs(p[2] - p[1]).max() < 0.1 * np.abs(p[1] - p[0]).max()
    # a still probe (zero twists): nothing to correct, and no warning
    still = {i: np.zeros(6) for i in twists}
    assert max(sweep_motion_mm(meas, still, fixed.calibration, TIMING).values()) == pytest.approx(0.0, abs=1e-12)
    assert unmodelled_motion_warning(meas, still, plain.calibration, TIMING) is None
    warning = unmodelled_motion_warning(meas, twists, plain.calibration, TIMING)
    assert warning is not None and f"{len(meas.frames)} of {len(meas.frames)} frames" in warning
    slow = {i: 0.01 * tw for i, tw in twists.items()}  # 0.6 mm/s: well under the tolerance
    assert unmodelled_motion_warning(meas, slow, plain.calibration, TIMING) is None


def test_unknown_plane_calibration_of_a_moving_sweep():
    """The PLUS-recording path (plane unknown): 40 frames at 30 mm/s and 10 deg/s, 85 ms sweep.
    Uncorrected the calibration is off by the motion (measured 0.72 mm with the shared RANSAC loop,
    2.8 mm with the earlier unknown-plane search, which stopped elsewhere in the weak direction);
    corrected as for a still probe (0.03 mm, the noise's share)."""
    from planecal.measurements.line_timing import corrected_pose_frames
    from planecal.unknown_plane import calibrate_unknown_plane
    from planecal.unknown_plane.model import PoseFrame

    rng = np.random.default_rng(4)
    truth = realistic_calibration()
    frames, twists = [], {}
    for i in range(40):
        tw = _twist(rng, 30.0, 10.0)
        T, _, pts = _frame(rng, truth, tw)
        pts = pts + rng.normal(0, 0.15, pts.shape)
        frames.append(PoseFrame(i, T, np.array([pts[0], pts[-1]])[None], [pts]))
        twists[i] = tw
    up = calibrate_unknown_plane(frames, jackknife=False)
    plain = _error_mm(up.calibration, truth)
    for _ in range(2):
        up = calibrate_unknown_plane(corrected_pose_frames(frames, twists, up.calibration, up.plane, TIMING),
                                     jackknife=False)
    fixed = _error_mm(up.calibration, truth)
    assert plain > 0.5 and fixed < 0.1 and plain > 10 * fixed, (plain, fixed)


def test_unmodelled_motion_check_refits_the_inliers_with_a_sweep_modelled():
    """The check's hypothetical (:func:`planecal.unknown_plane.moving.refit_inliers`): the
    uncorrected calibration's inliers refitted by LM with the frames corrected for a sweep. With
    the true sweep it lands where a full calibration of the corrected frames does (on the truth,
    as for a still probe); with the opposite sweep it moves the calibration away from the truth.
    The correction of all of a sequence's points at once equals the frame-by-frame one."""
    from planecal.geometry import transform_planes
    from planecal.measurements.line_timing import corrected_pose_frames
    from planecal.unknown_plane import calibrate_unknown_plane
    from planecal.unknown_plane.model import PoseFrame
    from planecal.unknown_plane.moving import inlier_frames, refit_inliers

    rng = np.random.default_rng(4)
    truth = realistic_calibration()
    frames, twists = [], {}
    for i in range(40):
        tw = _twist(rng, 30.0, 10.0)
        T, _, pts = _frame(rng, truth, tw)
        pts = pts + rng.normal(0, 0.15, pts.shape)
        wrong = np.stack([pts[:, 0], 60.0 + 0.4 * pts[:, 0]], 1)  # a second candidate, wrong: left out of the refit
        frames.append(PoseFrame(i, T, np.array([[pts[0], pts[-1]], [wrong[0], wrong[-1]]]), [pts, wrong]))
        twists[i] = tw
    up = calibrate_unknown_plane(frames, jackknife=False)
    plain = _error_mm(up.calibration, truth)
    inl = inlier_frames(frames, up)
    assert len(inl) == len(up.outcome.inlier_frames) >= 20
    assert all(len(f.segments) == 1 and f.points[0] is frames[f.id].points[0] for f in inl)
    fixed = refit_inliers(inl, up, twists, TIMING)
    full = calibrate_unknown_plane(corrected_pose_frames(frames, twists, up.calibration, up.plane, TIMING),
                                   jackknife=False).calibration
    opposite = refit_inliers(inl, up, twists, LineTiming(-TIMING.seconds_per_lateral, TIMING.geometry,
                                                          TIMING.lateral_centre))
    assert plain > 0.5 and _error_mm(fixed, truth) < 0.2 * plain, (plain, _error_mm(fixed, truth))
    assert _error_mm(fixed, full) < 0.05
    assert _error_mm(opposite, truth) > plain
    # the batched correction against correct_points frame by frame (the reference)
    out = corrected_pose_frames(frames[:5], twists, up.calibration, up.plane, TIMING)
    for f, g in zip(frames[:5], out):
        pl = transform_planes(invert_rigid(f.reference_from_marker), up.plane)
        for a, b in zip(f.points, g.points):
            np.testing.assert_allclose(b, correct_points(a, twists[f.id], pl, up.calibration, TIMING), atol=1e-12)
        for a, b in zip(f.segments, g.segments):
            np.testing.assert_allclose(b, correct_points(a, twists[f.id], pl, up.calibration, TIMING), atol=1e-12)


def test_timing_from_a_lag_document():
    """``planecal temporal``'s lag.json gives the timing: on the water-tank recording's numbers
    (central column 409, 85 ms over 402 columns, right first) the right edge is fired 42.5 ms
    before the centre; an undetected sweep gives no offsets."""
    doc = {"scan_line": {"kind": "linear", "lateral": 409.0, "central_column_px": 409.0},
           "scan_line_timing": {"detected": True, "seconds_per_lateral": -0.085 / 402}}
    t = LineTiming.from_lag_document(doc)
    np.testing.assert_allclose(t.offsets(np.array([[409.0, 100.0], [610.0, 50.0], [208.0, 300.0]])),
                               [0.0, -0.0425, 0.0425])
    doc["scan_line_timing"]["detected"] = False
    assert np.all(LineTiming.from_lag_document(doc).offsets(np.array([[610.0, 50.0]])) == 0)
    with pytest.raises(ValueError, match="scan_line_timing"):
        LineTiming.from_lag_document({"tracker_lag_s": -0.064})
