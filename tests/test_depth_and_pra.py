"""Table 1's definitions on hand-made points: depth from the probe face along the scan line,
the paper's in-plane PRA, the distance to the true wire crossing, bands and totals."""

from __future__ import annotations

import numpy as np
import pytest

from planecal import Calibration
from planecal.evaluation import SoundSpeedCorrection, depth_band_labels
from planecal.scan_geometry import ScanGeometry
from planecal.study.evaluate import ValidationPoints, evaluate_calibration
from planecal.study.tables import table1


def test_depth_is_measured_from_the_face_along_the_scan_line():
    # curvilinear: apex 200 px above the image centre column, face radius 50 mm, 0.25 mm/px
    g = ScanGeometry("curvilinear", np.array([0.25, 0.25]), apex_px=np.array([320.0, -200.0]), radius_mm=50.0)
    uv = np.array([
        [320.0, 0.0],      # on the central line, 200 px = 50 mm from the apex: on the face
        [320.0, 360.0],    # 560 px = 140 mm from the apex: 90 mm deep
        [320.0 + 300.0, 200.0],  # off axis: (300, 400) px from the apex = 500 px = 125 mm: 75 mm deep
    ])
    np.testing.assert_allclose(g.depth_mm(uv), [0.0, 90.0, 75.0], atol=1e-12)
    # the top image row is not the face: row 0 off the central line is below it
    assert g.depth_mm(np.array([[620.0, 0.0]]))[0] == pytest.approx(0.25 * np.hypot(300, 200) - 50.0)
    # linear probe: row distance from the face row times the row spacing
    lin = ScanGeometry("linear", np.array([0.2, 0.3]), face_row=12.0)
    np.testing.assert_allclose(lin.depth_mm(np.array([[5.0, 12.0], [100.0, 112.0]])), [0.0, 30.0])


def hand_points(uv, true_xyz, wire_point, wire_dir):
    V = len(uv)
    eye = np.broadcast_to(np.eye(4), (V, 4, 4)).copy()
    return ValidationPoints(
        frame=np.arange(V), wire=np.array(["W"] * V, dtype=object), uv=np.asarray(uv, float), station_from_marker=eye,
        wire_point=np.asarray(wire_point, float), wire_direction=np.asarray(wire_dir, float), depth_mm=np.zeros(V),
        true_uv=np.asarray(uv, float), true_xyz=np.asarray(true_xyz, float), true_pose=eye,
    )


def test_in_plane_pra_and_true_crossing_distance():
    """Identity calibration and poses: the scan plane is z = 0 of the station frame and a
    pixel (u, v) maps to (u, v, 0) mm."""
    cal = Calibration(np.eye(3), np.zeros(3), (1.0, 1.0))
    s = 1 / np.sqrt(2)
    pts = hand_points(
        uv=[[11.0, 20.0], [10.0, 20.0]],
        # the true crossings: 0.5 mm off the plane, and 2 mm off it
        true_xyz=[[10.0, 20.0, 0.5], [10.0, 20.0, 2.0]],
        # wire 1 along z through (10, 20); wire 2 tilted 45 deg in y-z, through (10, 22, 2)
        wire_point=[[10.0, 20.0, 5.0], [10.0, 22.0, 2.0]],
        wire_dir=[[0.0, 0.0, 1.0], [0.0, s, s]],
    )
    ev = evaluate_calibration(cal, pts, SoundSpeedCorrection(ratio=1.0, method="none"))
    # PRA: to the wire's intersection with the calibrated plane, (10, 20, 0) for both wires
    np.testing.assert_allclose(ev["pra_mm"], [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ev["reprojection_px"], [1.0, 0.0], atol=1e-12)
    # to the true crossing, in 3-D: the out-of-plane part counts
    np.testing.assert_allclose(ev["true_crossing_mm"], [np.hypot(1.0, 0.5), 2.0], atol=1e-12)


def test_bands_beyond_the_last_and_the_total_counts_every_point():
    labels = depth_band_labels([0.0, 39.99, 40.0, 119.9, 120.0, 120.5, -1.0, np.nan])
    assert labels == ["0-40 mm", "0-40 mm", "40-80 mm", "80-120 mm", "80-120 mm", "> 120 mm", None, None]
    pts = [
        {"sequence": "s", "n_frames": "10", "trial": "0", "band": b, "pra_mm": str(p), "true_crossing_mm": str(t)}
        for b, p, t in [("0-40 mm", 1.0, 2.0), ("80-120 mm", 2.0, 3.0), ("> 120 mm", 6.0, 7.0), ("", 3.0, "nan")]
    ]
    row = table1(pts, "s", rows=(10,), paper=True)[0]
    assert row["0-40 mm"][:2] == (1.0, 0.0) and row["> 120 mm"] == (6.0, 0.0, 1)
    assert row["total"][0] == pytest.approx(3.0) and row["total"][2] == 4  # every point
    assert row["true total"][0] == pytest.approx(4.0) and row["true total"][2] == 3  # where there is truth
    assert row["paper total"] == (2.20, 1.97) and row["paper > 120 mm"] is None and row["40-80 mm"][2] == 0


@pytest.mark.parametrize("kind", ["curvilinear", "linear"])
def test_range_on_line_of_many_segments_is_each_segment_alone(kind):
    """``range_on_line`` over (F, 2, 2) segments and (F, K) scan lines gives, row by row, what
    one segment at a time gives (the competing-model check uses the batched form), NaN where
    a scan line runs parallel to the segment."""
    if kind == "curvilinear":
        geo = ScanGeometry("curvilinear", np.array([0.2, 0.2]), apex_px=np.array([320.0, -150.0]), radius_mm=40.0)
    else:
        geo = ScanGeometry("linear", np.array([0.2, 0.25]), face_row=10.0)
    rng = np.random.default_rng(3)
    seg = rng.uniform([0, 50], [640, 480], size=(12, 2, 2))
    seg[0, 1, 0] = seg[0, 0, 0]  # a segment along a column: parallel to a linear probe's scan lines
    lat, _ = geo.scan_coordinates(rng.uniform([0, 50], [640, 480], size=(12, 7, 2)))
    batched = geo.range_on_line(seg, lat)
    one_by_one = np.stack([geo.range_on_line(s, la) for s, la in zip(seg, lat)])
    np.testing.assert_array_equal(np.isnan(batched), np.isnan(one_by_one))
    np.testing.assert_allclose(batched, one_by_one, rtol=1e-13, equal_nan=True)
    assert np.isfinite(batched).sum() > 40
