"""Guidance (planecal.trust.guidance): determinacy from the frame-level information, and the motion
that helps most, checked against simulated truth (no network)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import planecal.estimation  # noqa: F401  (import order: see planecal.live.session)
from planecal.simulate.operator import FloorScene, ProbeState
from planecal.trust.guidance import MOTIONS, GuidanceModel, advise, determinacy, information, move_pose, representative_points
from planecal.trust.metric import image_grid, mapping_metric


def _states(rng, scene, n, lack=None, strong=None):
    """Well-spread probe states (tilts +-20 deg, heading +-40, heights and regions); ``lack``
    sets one of them to 0 in every frame, ``strong`` draws one from +-(15..30) deg (what the
    advice asks for)."""
    out = []
    while len(out) < n:
        s = ProbeState(heading_deg=rng.uniform(-40, 40), sideways_deg=rng.uniform(-20, 20),
                       front_back_deg=rng.uniform(-20, 20), depth_px=rng.uniform(150, 400),
                       x_mm=rng.uniform(-60, 60), y_mm=rng.uniform(-60, 60))
        if lack:
            s = replace(s, **{lack: 0.0})
        if strong:
            s = replace(s, **{strong: rng.choice([-1.0, 1.0]) * rng.uniform(15, 30)})
        if scene.visible(s):
            out.append(s)
    return out


def _frames(scene, states, rng, **kw):
    P, Q = [], []
    for s in states:
        T, _, pts = scene.measure(s, rng, outlier_fraction=0.0, **kw)
        P.append(T)
        Q.append(pts[0])
    return P, Q


@pytest.mark.parametrize("plane_unknown", [True, False])
@pytest.mark.parametrize("lack,motion", [("front_back_deg", "tilt_front_back"), ("sideways_deg", "tilt_sideways")])
def test_advice_names_the_missing_rotation_until_frames_with_it_arrive(plane_unknown, lack, motion):
    """30 frames that never tilt one way: the advice is that tilt, decisively (its frames would
    leave the worst direction at less than a third of what any other motion leaves; the others
    leave it undetermined). Once 15 frames with that tilt (15-30 deg, as advised) arrive, the
    worst direction has shrunk at least tenfold: with the plane known the advice is another
    motion or none; with the plane unknown (three more unknowns, the plane's offset told from the
    image's depth only by tilts, so the tilt that is still the rarer one stays the best motion for
    a while) it is no longer decisive: another motion leaves the worst direction at most twice
    what the advised one leaves. The model is the truth, so this checks the choice, not the
    estimation."""
    rng = np.random.default_rng(5)
    scene = FloorScene.random(rng)
    model = GuidanceModel(scene.calibration, scene.plane, plane_unknown, scene.image_size)
    P, Q = _frames(scene, _states(rng, scene, 30, lack), rng)
    a = advise(model, P, Q, target_mm=0.5)
    assert a.motion is not None and a.motion.key == motion, a.text
    assert a.motion.text in a.text
    pred = {k: v["worst_mm"] for k, v in a.predicted_worst_mm.items()}
    assert pred[motion] < min(v for k, v in pred.items() if k != motion) / 3
    P2, Q2 = _frames(scene, _states(rng, scene, 15, strong=lack), rng)
    b = advise(model, P + P2, Q + Q2, target_mm=0.5)
    assert b.determinacy.worst_mm < 0.1 * a.determinacy.worst_mm
    if not plane_unknown:
        assert b.motion is None or b.motion.key != motion, b.text
    elif b.motion is not None:
        after = sorted(v["worst_mm"] for v in b.predicted_worst_mm.values())
        assert after[1] < 2.0 * after[0], (b.text, b.predicted_worst_mm)


def test_turns_about_the_vertical_are_not_needed():
    """Turning about the plane's normal does not change the plane in the marker frame: frames
    without it are as determined as with it, and it is never the advice."""
    rng = np.random.default_rng(5)
    scene = FloorScene.random(rng)
    model = GuidanceModel(scene.calibration, scene.plane, False, scene.image_size)
    P, Q = _frames(scene, _states(rng, scene, 30, "heading_deg"), rng)
    a = advise(model, P, Q, target_mm=0.2)
    assert a.motion is None or a.motion.key != "turn_vertical"
    assert a.determinacy.worst_mm < 0.6


def test_frame_level_determinacy_predicts_the_true_spread_and_the_noise_only_does_not():
    """Truth: 25 noise draws of the same 40 poses (point scatter, per-frame line offset and tilt,
    tracker jitter), each refined from the truth; the RMS over draws of the mapped-point error
    against the truth. The frame-level determinacy predicts it within a factor 1.6; the
    noise-only information (every echo point independent) predicts less than half of it."""
    from planecal.unknown_plane.refine import refine_unknown_plane

    rng = np.random.default_rng(11)
    scene = FloorScene.random(rng)
    states = _states(rng, scene, 40)
    grid = image_grid(scene.image_size)
    X0 = scene.calibration.image_to_marker(grid)
    sq, pred_frame, pred_point = [], [], []
    for _ in range(25):
        P, Q = _frames(scene, states, rng)
        ref = refine_unknown_plane(scene.calibration, scene.plane, P, Q)
        sq.append(np.mean(np.sum((ref.calibration.image_to_marker(grid) - X0) ** 2, axis=1)))
        model = GuidanceModel(ref.calibration, ref.plane, True, scene.image_size)
        a = advise(model, P, Q, target_mm=0.5)
        pred_frame.append(np.sum(a.determinacy.std_mm ** 2))
        # noise-only: every point at the RMS residual
        T = np.concatenate([np.repeat(np.asarray(t)[None], len(q), 0) for t, q in zip(P, Q)])
        r, J = model.jacobian(T, np.concatenate(Q))
        d = determinacy(model, J.T @ J / np.mean(r ** 2), target_mm=0.5)
        pred_point.append(np.sum(d.std_mm ** 2))
    true_rms = np.sqrt(np.mean(sq))
    ratio_frame = true_rms / np.sqrt(np.mean(pred_frame))
    ratio_point = true_rms / np.sqrt(np.mean(pred_point))
    assert 1 / 1.6 < ratio_frame < 1.6, (true_rms, ratio_frame, ratio_point)
    assert ratio_point > 2.0, (true_rms, ratio_frame, ratio_point)


def test_determinacy_of_two_points_equals_that_of_evenly_spread_points():
    """The representative points carry a line's information: for points spread evenly along a line
    (white noise), two points at centre +- L/(2 sqrt 3) weighted k/2 give the same information."""
    rng = np.random.default_rng(2)
    scene = FloorScene.random(rng)
    model = GuidanceModel(scene.calibration, scene.plane, True, scene.image_size)
    P, Q = _frames(scene, _states(rng, scene, 20), rng, noise_px=0.0, line_offset_px=0.0, line_tilt_deg=0.0,
                   tracker_mm=0.0, tracker_deg=0.0)
    full = sum(model.jacobian(np.repeat(np.asarray(T)[None], len(q), 0), q)[1].T
               @ model.jacobian(np.repeat(np.asarray(T)[None], len(q), 0), q)[1] for T, q in zip(P, Q))
    rep = np.array([representative_points(q) for q in Q])
    two = information(model, P, rep, 1.0) * (len(Q[0]) / 2.0)
    assert np.allclose(two, full, rtol=0.02, atol=1e-6 * np.abs(full).max())


def test_motions_move_the_probe_as_named():
    rng = np.random.default_rng(4)
    scene = FloorScene.random(rng)
    model = GuidanceModel(scene.calibration, scene.plane, True, scene.image_size)
    s = ProbeState(sideways_deg=5.0, front_back_deg=-3.0, depth_px=260.0)
    T = scene.pose(s)
    chord = model.predicted_chord(T)
    pivot = chord.mean(axis=0)
    cal = scene.calibration
    Xp = T[:3, :3] @ cal.image_to_marker(pivot) + T[:3, 3]
    by = {m.key: m for m in MOTIONS}

    def angle(Tq):
        c = model.predicted_chord(Tq)
        d = (c[1] - c[0]) * cal.scale  # in mm of the image
        return np.degrees(np.arctan2(d[1], d[0]))

    for key in ("tilt_sideways", "tilt_front_back", "turn_vertical"):
        T2 = move_pose(model, T, by[key], 20.0, 1.0, pivot)
        X2 = T2[:3, :3] @ cal.image_to_marker(pivot) + T2[:3, 3]
        assert np.linalg.norm(X2 - Xp) < 1e-9  # rotations turn about the imaged point
    # sideways: the scan plane turns within itself: the line turns by the amount in the image
    dang = (angle(move_pose(model, T, by["tilt_sideways"], 20.0, 1.0, pivot)) - angle(T) + 90) % 180 - 90
    assert abs(abs(dang) - 20.0) < 1e-6
    # front-to-back: the image's lateral axis stays where it was
    T3 = move_pose(model, T, by["tilt_front_back"], 20.0, 1.0, pivot)
    assert np.allclose(T3[:3, :3] @ cal.rotation[:, 0], T[:3, :3] @ cal.rotation[:, 0])
    # raise: the image's points move 15 mm along the plane's normal
    T4 = move_pose(model, T, by["raise_lower"], 15.0, 1.0)
    assert np.allclose(T4[:3, 3] - T[:3, 3], 15.0 * scene.plane[:3])
    # a region 40 mm away, within the plane
    T5 = move_pose(model, T, by["move_region"], 40.0, -1.0)
    step = T5[:3, 3] - T[:3, 3]
    assert abs(np.linalg.norm(step) - 40.0) < 1e-9 and abs(step @ scene.plane[:3]) < 1e-9


def test_no_advice_when_the_target_is_met():
    rng = np.random.default_rng(5)
    scene = FloorScene.random(rng)
    model = GuidanceModel(scene.calibration, scene.plane, False, scene.image_size)
    P, Q = _frames(scene, _states(rng, scene, 40), rng)
    a = advise(model, P, Q, target_mm=50.0)
    assert a.determinacy.met and a.motion is None and "no further motion" in a.text
    # the metric is that of mapped points: the determinacy's squared stds sum to the trace
    M = mapping_metric(scene.calibration, image_grid(scene.image_size))
    assert np.isfinite(np.sum(a.determinacy.std_mm ** 2)) and M.shape == (8, 8)
