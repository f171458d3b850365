"""The functions behind the headline numbers, against values derived by hand.

PRA (``planecal.evaluation.pra.pra``), the scan-line remap (``planecal.scan_geometry``),
Table 1 (``planecal.study.tables.table1``) and the trial seeds (``planecal.study.trials``).
Tolerances are rounding-level (1e-9 relative to mm-sized quantities) unless stated.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from planecal import Calibration
from planecal.evaluation.pra import pra
from planecal.evaluation.sound_speed import SoundSpeedCorrection
from planecal.scan_geometry import ScanGeometry, estimate_scan_geometry
from planecal.study.tables import table1, table1_csv, table1_markdown
from planecal.study.trials import draw_frames, trial_seed

AX, AY = 0.3, 0.25
R_CAL = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
T_CAL = np.array([10.0, -20.0, 30.0])
UV = np.array([[200.0, 150.0], [400.0, 300.0], [320.0, 60.0], [90.0, 420.0]])


def _poses(n=4):
    """station_from_marker (n, 4, 4): fixed, hand-chosen rigid motions."""
    out = []
    for k in range(n):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec([0.1 * k, -0.4 + 0.2 * k, 0.7 - 0.1 * k]).as_matrix()
        T[:3, 3] = [50.0 * k, -30.0, 600.0 + 10 * k]
        out.append(T)
    return np.array(out)


def _true_points(cal, T, uv):
    """Station-frame points (V, 3) of ``uv`` under ``cal`` and poses ``T``."""
    X = cal.image_to_marker(uv)
    return np.einsum("vij,vj->vi", T[:, :3, :3], X) + T[:, :3, 3]


@pytest.fixture
def truth():
    return Calibration(rotation=R_CAL, translation=T_CAL, scale=(AX, AY))


def test_pra_is_zero_at_the_true_calibration(truth):
    T = _poses()
    X = _true_points(truth, T, UV)
    normal = T[:, :3, :3] @ R_CAL[:, 2]
    oblique = normal + 0.8 * (T[:, :3, :3] @ R_CAL[:, 0]) - 0.3 * (T[:, :3, :3] @ R_CAL[:, 1])
    for d in (normal, oblique):
        res = pra(truth, T, UV, X + 7.0 * d, d)
        assert np.abs(res.pra_mm).max() < 1e-9
        assert np.abs(res.reprojection_px).max() < 1e-9
        np.testing.assert_allclose(res.intersection, X, atol=1e-9)


def test_pra_of_an_in_plane_offset(truth):
    """t + delta r1 (in the scan plane), wire along the plane normal: the reconstructed point
    moves by delta r1, the calibrated plane is the same plane, so the wire still meets it at
    the true point: PRA = delta; the true point maps back to u - delta / ax: reprojection
    delta / ax."""
    delta = 1.5
    off = Calibration(rotation=R_CAL, translation=T_CAL + delta * R_CAL[:, 0], scale=(AX, AY))
    T = _poses()
    X = _true_points(truth, T, UV)
    n = T[:, :3, :3] @ R_CAL[:, 2]
    res = pra(off, T, UV, X - 3.0 * n, n)
    np.testing.assert_allclose(res.pra_mm, delta, rtol=1e-9)
    np.testing.assert_allclose(res.reprojection_px, delta / AX, rtol=1e-9)  # 5 px
    np.testing.assert_allclose(res.intersection_uv, UV - [delta / AX, 0.0], atol=1e-9)


def test_pra_of_an_offset_along_the_normal(truth):
    """t + delta r3, wire at angle theta to the normal in the (r1, r3) plane: the reconstructed
    point is X + delta n; the calibrated plane n.(Y - X) = delta meets the wire X + s d at
    s = delta / cos(theta), i.e. at X + delta (n + tan(theta) r1): PRA = delta tan(theta).
    A wire along the normal (theta = 0) does not see this offset at all."""
    delta, theta = 2.0, np.radians(30.0)
    off = Calibration(rotation=R_CAL, translation=T_CAL + delta * R_CAL[:, 2], scale=(AX, AY))
    T = _poses()
    X = _true_points(truth, T, UV)
    n, r1 = T[:, :3, :3] @ R_CAL[:, 2], T[:, :3, :3] @ R_CAL[:, 0]
    d = np.cos(theta) * n + np.sin(theta) * r1
    res = pra(off, T, UV, X + 4.0 * d, d)
    np.testing.assert_allclose(res.pra_mm, delta * np.tan(theta), rtol=1e-9)  # 1.1547 mm
    np.testing.assert_allclose(res.reprojection_px, delta * np.tan(theta) / AX, rtol=1e-9)
    blind = pra(off, T, UV, X + 4.0 * n, n)
    assert np.abs(blind.pra_mm).max() < 1e-9


def test_pra_of_a_scale_error(truth):
    """ax (1 + e), wire along the normal: the reconstructed point moves by e ax u along r1,
    the plane does not move: PRA = e ax u; the true point shows at u / (1 + e)."""
    e = 0.01
    off = Calibration(rotation=R_CAL, translation=T_CAL, scale=(AX * (1 + e), AY))
    T = _poses()
    X = _true_points(truth, T, UV)
    n = T[:, :3, :3] @ R_CAL[:, 2]
    res = pra(off, T, UV, X + n, n)
    np.testing.assert_allclose(res.pra_mm, e * AX * UV[:, 0], rtol=1e-9)  # 0.6 mm at u = 200
    np.testing.assert_allclose(res.reprojection_px, UV[:, 0] * e / (1 + e), rtol=1e-9)


def test_pra_without_correction_equals_method_none(truth):
    T = _poses()
    X = _true_points(truth, T, UV) + 0.4
    d = T[:, :3, :3] @ R_CAL[:, 2] + 0.2
    a = pra(truth, T, UV, X, d)
    b = pra(truth, T, UV, X, d, SoundSpeedCorrection(ratio=1.03, method="none"))
    np.testing.assert_array_equal(a.pra_mm, b.pra_mm)
    assert np.all(a.pra_mm > 0.1)


def test_pra_of_a_wire_in_the_scan_plane_is_nan(truth):
    T = _poses(1)
    X = _true_points(truth, T, UV[:1])
    d = T[:, :3, :3] @ R_CAL[:, 0]
    assert np.isnan(pra(truth, T, UV[:1], X, d).pra_mm).all()


# --------------------------------------------------------------------------- scan-line remap
CURVED = ScanGeometry("curvilinear", np.array([0.3, 0.3]), apex_px=np.array([320.0, -100.0]), radius_mm=20.0)
LINEAR = ScanGeometry("linear", np.array([0.2, 0.25]), face_row=10.0)


def test_remap_hand_values():
    # straight below the apex, 200 px = 60 mm from it, 40 mm beyond the face: 20 + 1.05 * 40 = 62 mm
    np.testing.assert_allclose(CURVED.remap([320.0, 100.0], 1.05), [320.0, -100.0 + 62.0 / 0.3], atol=1e-9)
    # a point on the face does not move
    np.testing.assert_allclose(CURVED.remap([320.0, -100.0 + 20.0 / 0.3], 1.05), [320.0, -100.0 + 20.0 / 0.3], atol=1e-9)
    # linear: 100 rows below the face row become 105
    np.testing.assert_allclose(LINEAR.remap([33.0, 110.0], 1.05), [33.0, 115.0], atol=1e-12)


def test_remap_keeps_the_scan_line_and_scales_range_beyond_the_face():
    rng = np.random.default_rng(3)
    uv = np.column_stack([rng.uniform(0, 640, 50), rng.uniform(0, 480, 50)])
    k = 1.03
    out = CURVED.remap(uv, k)
    x, y = (uv - CURVED.apex_px) * 0.3, (out - CURVED.apex_px) * 0.3
    np.testing.assert_allclose(np.arctan2(y[:, 0], y[:, 1]), np.arctan2(x[:, 0], x[:, 1]), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(y, axis=1) - 20.0, k * (np.linalg.norm(x, axis=1) - 20.0), rtol=1e-12)


@pytest.mark.parametrize("geometry", [CURVED, LINEAR], ids=["curvilinear", "linear"])
def test_remap_round_trips(geometry):
    rng = np.random.default_rng(4)
    uv = np.column_stack([rng.uniform(0, 640, 200), rng.uniform(0, 480, 200)])
    for k in (0.97, 1.03, 1540.0 / 1482.0):
        np.testing.assert_allclose(geometry.remap(geometry.remap(uv, k), 1.0 / k), uv, atol=1e-9)
    np.testing.assert_allclose(geometry.remap(uv, 1.0), uv, atol=1e-12)


def test_remap_matches_the_scanners_physics():
    """The simulator's probe displays true range rho at R + (c0 / c)(rho - R): a point shown at
    p_val in a medium of speed c_val shows at p_cal in one of c_cal; the remap with the scan
    geometry read off the fan mask takes one to the other (0.05 px: the apex and radius are
    estimated from a pixelated mask)."""
    from planecal.simulate.config import default_config
    from planecal.simulate.probe import ProbeModel

    model = ProbeModel.from_config(default_config())
    c_cal, c_val = 1482.0, 1526.46
    X = model.pixel_to_probe(model.fan_pixels(step=16), 1540.0)
    p_cal, p_val = model.probe_to_pixel(X, c_cal), model.probe_to_pixel(X, c_val)
    exact = ScanGeometry("curvilinear", np.array(model.spacing), apex_px=np.array(model.apex_px), radius_mm=model.radius)
    np.testing.assert_allclose(exact.remap(p_val, c_val / c_cal), p_cal, atol=1e-9)
    est = estimate_scan_geometry(model.fan_mask(), model.spacing)
    assert est.kind == "curvilinear"
    assert np.abs(est.remap(p_val, c_val / c_cal) - p_cal).max() < 0.05


# --------------------------------------------------------------------------- Table 1
def _point(n, trial, band, pra_mm, sequence="single_plane"):
    return {"sequence": sequence, "n_frames": str(n), "trial": str(trial), "band": band, "pra_mm": str(pra_mm)}


def test_table1_from_hand_made_rows():
    pts = [
        _point(10, 0, "0-40 mm", 1.0), _point(10, 0, "0-40 mm", 3.0), _point(10, 1, "40-80 mm", 2.0),
        _point(10, 1, "80-120 mm", 5.0), _point(10, 1, "", 100.0),  # in no band: in the total only
        _point(20, 0, "40-80 mm", 1.5), _point(20, 0, "40-80 mm", 2.5),
        _point(10, 0, "0-40 mm", 50.0, sequence="multi_plane"),  # another sequence
    ]
    trials = [{"sequence": "single_plane", "n_frames": "10", "status": s} for s in ("ok", "ok", "failed")]
    tab = table1(pts, "single_plane", rows=(10, 20), trials=trials, paper=True)
    r10, r20 = tab
    assert (r10["n_frames"], r10["trials"], r10["points"]) == (10, 2, 5)
    # 0-40: {1, 3}: mean 2, sample std sqrt(((1-2)^2 + (3-2)^2) / 1) = sqrt(2)
    np.testing.assert_allclose(r10["0-40 mm"], (2.0, np.sqrt(2.0), 2))
    assert r10["40-80 mm"] == (2.0, 0.0, 1)
    assert r10["80-120 mm"] == (5.0, 0.0, 1)
    # total, every point: {1, 3, 2, 5, 100}: mean 22.2, sample variance
    # (21.2^2 + 19.2^2 + 20.2^2 + 17.2^2 + 77.8^2) / 4 = 7574.8 / 4
    np.testing.assert_allclose(r10["total"], (22.2, np.sqrt(7574.8 / 4.0), 5))
    assert r10["> 120 mm"][2] == 0
    assert r10["paper 0-40 mm"] == (2.27, 2.02)
    assert r20["trials"] == 0  # no trial rows of N = 20 given
    np.testing.assert_allclose(r20["40-80 mm"], (2.0, np.sqrt(0.5), 2))
    assert r20["0-40 mm"][2] == 0 and np.isnan(r20["0-40 mm"][0])
    csv = table1_csv(tab).splitlines()
    assert csv[0].startswith('n_frames,trials,points,"0-40 mm mean","0-40 mm std","0-40 mm n","40-80 mm mean"')
    assert csv[1].startswith("10,2,5,2.0000,1.4142,2,2.0000,0.0000,1,5.0000,0.0000,1,,,0,22.2000,43.5167,5,")
    assert csv[1].endswith(",2.27,2.02,1.99,2.02,2.35,1.87,2.20,1.97")


def test_table1_shows_the_papers_values_only_when_asked():
    """``paper``: a dataset that reproduces the paper's set-up; otherwise (a user's acquisition)
    no column, no cell and no sentence of the paper's Table 1."""
    pts = [_point(10, 0, "0-40 mm", 1.0), _point(10, 1, "40-80 mm", 2.0)]
    with_paper, without = (table1(pts, "single_plane", rows=(10,), paper=p) for p in (True, False))
    assert "2.27" in table1_csv(with_paper) and "paper 0-40 mm mean" in table1_csv(with_paper)
    md = table1_markdown(with_paper, "t")
    assert "(paper)" in md and "Vasconcelos" in md and "2.27 ± 2.02" in md
    assert not any(k.startswith("paper") for k in without[0])
    assert "paper" not in table1_csv(without) and "2.27" not in table1_csv(without)
    md = table1_markdown(without, "t")
    assert "(paper)" not in md and "Vasconcelos" not in md and "| N | 0-40 mm | 40-80 mm | 80-120 mm | total |" in md
    assert table1_csv(without).splitlines()[1] == table1_csv(with_paper).splitlines()[1].rsplit(",", 8)[0]


def test_table1_note_counts_the_trials_left_out():
    """Refused, skipped and failed trials are counted per N in the note (the averages are over
    the ``ok`` ones only); an N beyond the sequence (trial "") is no trial."""
    pts = [_point(10, 0, "0-40 mm", 1.0), _point(20, 0, "0-40 mm", 2.0)]
    st = {"10": ["ok", "refused", "refused", "skipped", "failed"], "20": ["ok", "ok", "refused"]}
    trials = [{"sequence": "single_plane", "n_frames": n, "trial": str(k), "status": s}
              for n, ss in st.items() for k, s in enumerate(ss)]
    trials.append({"sequence": "single_plane", "n_frames": "30", "trial": "", "status": "skipped"})
    tab = table1(pts, "single_plane", rows=(10, 20, 30), trials=trials)
    assert [(r["trials"], r["refused"], r["skipped"], r["failed"]) for r in tab] == [(1, 2, 1, 1), (2, 1, 0, 0), (0, 0, 0, 0)]
    md = table1_markdown(tab, "t")
    assert "N = 10: 2 refused, 1 skipped, 1 failed; N = 20: 1 refused, 0 skipped, 0 failed; N = 30: 0 refused" in md
    assert "(1, 2, 0 successful trials)" in md
    assert "Trials left out" not in table1_markdown(table1(pts, "single_plane", rows=(10,)), "t")  # no trial rows


# --------------------------------------------------------------------------- trial seeds
def test_trial_seeds_are_stable():
    """Pinned: a change here changes every trial of the study (and its tables)."""
    ss = trial_seed(2026, "sim_default", "single_plane", 10, 0)
    assert ss.entropy == [2026, 2125329052, 1345803121, 10, 0]  # crc32 of the names
    assert draw_frames(range(60), 10, ss) == PINNED_DRAW
    assert draw_frames(range(60), 10, trial_seed(2026, "sim_default", "single_plane", 10, 0)) == PINNED_DRAW
    assert draw_frames(range(60), 10, trial_seed(2026, "sim_default", "single_plane", 10, 1)) != PINNED_DRAW
    assert draw_frames(range(60), 10, trial_seed(2026, "sim_default", "single_plane", 20, 3)) == [2, 4, 7, 13, 29, 32, 41, 42, 53, 54]
    assert draw_frames([5, 3, 9, 1], 4, ss) == [1, 3, 5, 9]


PINNED_DRAW = [10, 11, 16, 17, 26, 27, 34, 35, 36, 43]
