"""The physics prior on candidates: echoes behind the surface are demoted, a real surface is not.

Geometry: the simulator's curvilinear probe (apex 162 px above the image, face radius 60 mm,
0.3 mm/px) and a linear probe. Lines are built in the scan geometry itself: a plane at
distance h from the apex with normal angle phi is the image line of ranges
rho(theta) = h / cos(theta - phi); a back face of a plate is the same line at h + 4.5 mm
(8 mm PMMA shown at 1540 / 2730), a reverberation the line at twice the face-to-surface range.
Every "protected" case is paired with the parameter change that makes the prior shadow the
real surface after all, so that each test can fail.
"""

import numpy as np
import pytest
from conftest import calibration_options

from planecal.estimation.options import CompetingOptions
from planecal.estimation.procedure import calibrate_sequence
from planecal.measurements.plane_lines import FrameMeasurements, SequenceMeasurements
from planecal.measurements.prior import PriorOptions, shadowing
from planecal.scan_geometry import ScanGeometry
from planecal.simulate.instances import realistic_instance

CURVED = ScanGeometry("curvilinear", np.array([0.3, 0.3]), apex_px=np.array([319.5, -162.3]), radius_mm=60.0)
LINEAR = ScanGeometry("linear", np.array([0.2, 0.2]), face_row=10.0)


def line(geo, h_mm, phi_deg, lat0, lat1):
    """Segment (2, 2) px: curvilinear: the plane at distance h from the apex between scan-line
    angles lat0..lat1 (deg); linear: depth h below the face, tilted phi, columns lat0..lat1 (mm)."""
    s = geo.spacing_mm
    if geo.kind == "linear":
        u = np.array([lat0, lat1]) / s[0]
        depth = h_mm + np.tan(np.radians(phi_deg)) * np.array([lat0, lat1])
        return np.stack([u, geo.face_row + depth / s[1]], axis=1)
    th = np.radians([lat0, lat1])
    rho = h_mm / np.cos(th - np.radians(phi_deg))
    return geo.apex_px + np.stack([rho * np.sin(th), rho * np.cos(th)], axis=1) / s


@pytest.mark.parametrize("geo, face", [(CURVED, 60.0), (LINEAR, 0.0)])
def test_back_face_and_reverberation_are_shadowed(geo, face):
    depth = 40.0
    front = line(geo, face + depth, 5.0, -20, 20) if geo is CURVED else line(geo, depth, 5.0, 10, 90)
    back = line(geo, face + depth + 4.5, 5.0, -18, 19) if geo is CURVED else line(geo, depth + 4.5, 5.0, 12, 88)
    reverb = line(geo, face + 2 * depth, 5.0, -15, 15) if geo is CURVED else line(geo, 2 * depth, 5.0, 20, 80)
    # the back face is the brighter, cleaner line (as in the simulator and in real plates)
    S, w = np.array([back, front, reverb]), np.array([1.5, 1.0, 0.6])
    shadow_of, gap = shadowing(S, w, geo)
    np.testing.assert_array_equal(shadow_of, [1, -1, 1])
    assert gap[0] == pytest.approx(4.5, abs=0.3)  # the median gap along the scan lines
    assert gap[2] == pytest.approx(depth, abs=0.5 if geo is CURVED else 0.3)
    # switched off, nothing is shadowed
    assert (shadowing(S, w, geo, PriorOptions(enabled=False))[0] == -1).all()


def test_deeper_true_plane_behind_a_tilted_shallow_line_is_kept():
    """A shallow wrong line crossing the same scan lines at 15 deg: the true plane behind it
    stays. With the angle tolerance opened to 20 deg the prior would shadow it."""
    true = line(CURVED, 110.0, 5.0, -20, 20)
    wrong = line(CURVED, 100.0, 20.0, -20, 20)
    S, w = np.array([true, wrong]), np.array([1.0, 1.5])
    assert shadowing(S, w, CURVED)[0][0] == -1
    assert shadowing(S, w, CURVED, PriorOptions(max_angle_deg=20.0))[0][0] == 1


def test_deeper_true_plane_beside_a_shallow_line_is_kept():
    """A parallel shallow line over other scan lines (20 % overlap): the true plane stays; with
    the overlap requirement at 10 % it would be shadowed."""
    true = line(CURVED, 110.0, 5.0, -5, 20)
    wrong = line(CURVED, 106.0, 5.0, -25, 0)
    S, w = np.array([true, wrong]), np.array([1.0, 1.5])
    assert shadowing(S, w, CURVED)[0][0] == -1
    assert shadowing(S, w, CURVED, PriorOptions(min_overlap=0.1))[0][0] == 1


def test_deeper_true_plane_below_a_faint_line_is_kept():
    """A faint parallel line (speckle, score 10 % of the surface's) above the surface does not
    hide it; without the strength condition it would."""
    true = line(CURVED, 110.0, 5.0, -20, 20)
    faint = line(CURVED, 106.0, 5.0, -20, 20)
    S, w = np.array([true, faint]), np.array([1.0, 0.1])
    assert shadowing(S, w, CURVED)[0][0] == -1
    assert shadowing(S, w, CURVED, PriorOptions(min_strength_ratio=0.0))[0][0] == 1


def _sequence(inst, extra: dict, geo, prior=True):
    """SequenceMeasurements of a bench instance, with extra (segment, score) per frame."""
    frames = []
    for f in np.unique(inst.frames):
        k = np.flatnonzero(inst.frames == f)
        S = [inst.segments[i] for i in k]
        w = [1.0] * len(k)
        for seg, score in extra.get(int(f), []):
            S.append(seg)
            w.append(score)
        S, w = np.array(S), np.array(w)
        pts = [s[0] + np.linspace(0, 1, 20)[:, None] * (s[1] - s[0]) for s in S]
        frames.append(FrameMeasurements(int(f), inst.planes[k[:1]], S, w, pts, shadowing(S, w, geo)[0] if prior else None))
    return SequenceMeasurements("s", "single_plane", frames, geometry=geo)


def test_shadowed_true_plane_still_supports_the_calibration():
    """In 40 % of the frames a strong spurious line lies 2-6 mm (random) above the true line,
    parallel, over the same columns: the prior shadows the true line there. Demoted, not
    deleted, it still counts: every frame's true line is an inlier and the calibration is
    right. Deleting the shadowed candidates instead loses those frames (the test's failure
    mode, checked here too)."""
    rng = np.random.default_rng(3)
    inst = realistic_instance(rng, n_frames=20, noise_px=0.3)
    geo = ScanGeometry("linear", inst.truth.scale.copy(), face_row=0.0)
    extra = {}
    for f in range(8):
        k = int(np.flatnonzero(inst.frames == f)[0])
        up = rng.uniform(2.0, 6.0) / inst.truth.scale[1]
        extra[f] = [(inst.segments[k] - [0.0, up], 2.0)]
    meas = _sequence(inst, extra, geo)
    assert sum(int(f.demoted.sum()) for f in meas.frames) == 8  # the true line of each of the 8 frames
    out = calibrate_sequence(meas, options=calibration_options(refine_points="endpoints", threshold_px=3.0))
    assert len(out.inlier_frames) == 20
    assert all(c == 0 for _, c, _ in out.inliers)  # candidate 0 is the true line in every frame
    assert np.linalg.norm(out.calibration.translation - inst.truth.translation) < 1.0
    assert not out.diagnostics["competing_models"]["found"]
    # deleting the demoted candidates instead would lose the 8 frames' true lines
    deleted = SequenceMeasurements("s", "single_plane", [
        FrameMeasurements(f.id, f.planes, f.segments[~f.demoted], f.scores[~f.demoted],
                          [p for p, d in zip(f.points, f.demoted) if not d]) for f in meas.frames])
    out_del = calibrate_sequence(deleted, options=calibration_options(refine_points="endpoints", threshold_px=3.0, competing=CompetingOptions(enabled=False)))
    assert len(out_del.inlier_frames) <= 12
