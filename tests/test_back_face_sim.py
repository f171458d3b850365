"""Simulated sessions whose plate back face shows in every frame calibrate to the front face.

The simulator's plate back face (``surfaces.second_surface`` raised from 0.35 to 0.9) is a
clean line 4.5 mm below the surface in every frame. Measurements are the real segmentation
of the simulated images; to keep the test fast the marker poses are the simulation's true
ones (tracking is tested elsewhere) and the camera renders at a quarter of its pixels.
Seed 8 with 10 frames is a session that RANSAC alone calibrates to the back face (checked
below: that is the failure the prior and the check remove).
"""

import numpy as np
import pytest
from conftest import calibration_options

from planecal.calibration import Calibration
from planecal.estimation.options import CompetingOptions
from planecal.estimation.procedure import calibrate_sequence
from planecal.evaluation.accuracy import calibration_error
from planecal.evaluation.quality import LINE_TOL_PX, segment_rms_to_echo
from planecal.geometry import invert_rigid, transform_planes
from planecal.measurements.plane_lines import FrameMeasurements, SequenceMeasurements
from planecal.measurements.prior import sequence_geometry, shadowing

# one worker runs this module, so that its module-scoped fixtures are built once
pytestmark = pytest.mark.xdist_group("back_face_sim")

SMALL_CAMERA = {"image_size": [346, 258], "pixel_um": 25.8}


def session(tmp_path_factory, seed, n_frames):
    from planecal.dataset import load, load_ground_truth
    from planecal.segmentation.driver import segment_dataset
    from planecal.simulate import simulate_session

    cfg = {"session": {"n_intrinsics_images": 3, "n_single_plane": n_frames, "n_multi_plane": 1, "n_validation": 1,
                       "workers": 2},
           "camera": SMALL_CAMERA, "surfaces": {"second_surface": 0.9}}
    root = simulate_session(tmp_path_factory.mktemp("backface") / f"s{seed}", seed=seed, config=cfg)
    ds, gt = load(root), load_ground_truth(root)
    seg = segment_dataset(ds)["sequences"]["single_plane"]
    return ds, gt, seg, sequence_geometry(ds, "single_plane")


def measurements(ds, gt, seg, geo, prior: bool) -> SequenceMeasurements:
    """The single-plane measurements with the true marker and phantom poses."""
    seq = ds.sequences["single_plane"]
    camera_from_phantom = np.asarray(gt["phantoms"][seq.phantom]["camera_from_phantom"], float)
    planes = ds.phantoms[seq.phantom].planes
    frames = []
    for f in gt["sequences"]["single_plane"]["frames"]:
        cands = seg[str(f["id"])]
        S = np.asarray([c["segment"] for c in cands], float).reshape(-1, 2, 2)
        w = np.asarray([c["score"] for c in cands], float)
        pm = transform_planes(invert_rigid(np.asarray(f["camera_from_marker"], float)) @ camera_from_phantom, planes)
        frames.append(FrameMeasurements(int(f["id"]), pm, S, w, [np.asarray(c["points"], float).reshape(-1, 2) for c in cands],
                                        shadowing(S, w, geo)[0] if prior else None))
    return SequenceMeasurements("single_plane", "single_plane", frames, geometry=geo)


def on_true_echo(gt, meas, out) -> list:
    """Per inlier: whether its candidate lies on the true (front-face) echo."""
    echo = {int(f["id"]): [np.asarray(e, float) for e in f.get("echo") or [] if e is not None and len(e) >= 2]
            for f in gt["sequences"]["single_plane"]["frames"]}
    fm = {f.id: f for f in meas.frames}
    return [min((segment_rms_to_echo(fm[i].segments[c], e)[0] for e in echo[i]), default=np.inf) <= LINE_TOL_PX
            for i, c, _ in out.inliers]


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    return session(tmp_path_factory, seed=8, n_frames=10)


def test_back_face_shows_in_every_frame_and_only_it_is_demoted(short):
    ds, gt, seg, geo = short
    meas = measurements(ds, gt, seg, geo, prior=True)
    assert all(f.demoted.any() for f in meas.frames)
    # nothing the prior demoted is the true echo
    for f, g in zip(meas.frames, gt["sequences"]["single_plane"]["frames"]):
        echoes = [np.asarray(e, float) for e in g.get("echo") or [] if e is not None and len(e) >= 2]
        for k in np.flatnonzero(f.demoted):
            assert min(segment_rms_to_echo(f.segments[k], e)[0] for e in echoes) > LINE_TOL_PX


def test_short_session_calibrates_to_the_front_face(short):
    ds, gt, seg, geo = short
    truth = Calibration.from_dict(gt["calibration"])
    # RANSAC alone: the back face, 4.5 mm off (the failure this test guards against)
    meas_off = measurements(ds, gt, seg, geo, prior=False)
    off = calibrate_sequence(meas_off, options=calibration_options(competing=CompetingOptions(enabled=False)))
    assert not any(on_true_echo(gt, meas_off, off))
    assert calibration_error(off.calibration, truth).mapping_rms_mm > 3.0
    # the prior, the check, and both: the front face (10 frames: ~0.6 mm RMS mapping error)
    for prior, check in ((True, False), (False, True), (True, True)):
        meas = measurements(ds, gt, seg, geo, prior=prior)
        out = calibrate_sequence(meas, options=calibration_options(competing=CompetingOptions(enabled=check)))
        assert all(on_true_echo(gt, meas, out)), (prior, check)
        assert len(out.inliers) == 10
        assert calibration_error(out.calibration, truth).mapping_rms_mm < 1.5, (prior, check)
        rec = out.diagnostics["competing_models"]
        if check:  # the back-face model is found and recorded, 4.5 mm behind
            assert rec["found"] and rec["depth_offset"] == pytest.approx(4.6, abs=0.4)
            # with the prior RANSAC's own model is the front face: resolved, information only;
            # without it RANSAC took the back face and was overruled: a warning (the choice was open)
            assert rec["resolved"] is prior
            assert any("two consistent surfaces" in w for w in out.warnings) is (not prior)


@pytest.fixture(scope="module")
def long(tmp_path_factory):
    return session(tmp_path_factory, seed=9, n_frames=16)


def test_long_session_calibrates_to_the_front_face_and_records_the_back_face(long):
    ds, gt, seg, geo = long
    truth = Calibration.from_dict(gt["calibration"])
    meas = measurements(ds, gt, seg, geo, prior=True)
    assert all(f.demoted.any() for f in meas.frames)  # a back face behind the surface in every frame
    out = calibrate_sequence(meas)
    assert all(on_true_echo(gt, meas, out)) and len(out.inliers) == 16
    assert calibration_error(out.calibration, truth).mapping_rms_mm < 1.0  # 16 frames: ~0.3 mm
    rec = out.diagnostics["competing_models"]
    kept = [m for m in rec["models"] if m["kept"]]
    assert rec["found"] and kept[0]["role"] == "ransac"
    assert rec["depth_offset"] == pytest.approx(4.6, abs=0.4) and rec["offset_mm"] == pytest.approx(4.5, abs=0.5)
    assert len([m for m in rec["models"] if not m["kept"]][0]["inlier_frames"]) >= 8
    # the first-echo rule resolved it: a note, not a warning, and not a reason (the issue: every
    # strong-back-face calibration was "not confident" although 0.27-0.88 mm from the truth)
    assert rec["resolved"] is True and rec["line_angle_deg"] < 1.0
    assert not any("two consistent surfaces" in w for w in out.warnings)
    assert out.diagnostics["confident"] is True, out.diagnostics["reasons"]
