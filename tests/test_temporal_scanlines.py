"""The video signal of the central scan line and the scan lines' firing times, on simulated
moving acquisitions (scan lines fired in sequence, and not) and on PLUS's real water-tank
buffers; the recording checks (motion along the normal, cycles) and the PLUS setting."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from planecal.errors import DegenerateConfigurationError
from planecal.io.plus import read_sequence
from planecal.temporal import PositionSignal, estimate_lag, temporal_calibration, tracker_position_signal
from planecal.temporal.checks import check_motion, count_cycles
from planecal.temporal.scanline import central_scan_line, top_centre_distance

# one worker runs this module, so that its module-scoped fixtures are built once
pytestmark = pytest.mark.xdist_group("temporal_scanlines")

WATER = Path(__file__).resolve().parents[1] / "data" / "plus-water-tank"
PLUS_BASELINE_LAG_S = -0.0648266  # PlusLib TemporalCalibrationResultsBaseline.xml, 5 ms tolerance
# 8 s of bouncing at 1 Hz (92 frames): on seeds 0-5 the margins below hold by 2x or more (lag
# within 1.2 ms, former signal 7.0-8.0 ms off, firing-time spread under 3 ms)
SMALL = {"scanner": {"n_beams": 128, "sample_mm": 0.2, "image_size": [320, 240], "display_spacing_mm": 0.6},
         "streams": {"duration_s": 8.0, "rock_deg": 0.5}}


def _streams(tmp_path_factory, name, **scanner):
    from planecal.simulate.streams import simulate_streams

    cfg = {"scanner": {**SMALL["scanner"], **scanner}, "streams": dict(SMALL["streams"])}
    out = simulate_streams(tmp_path_factory.mktemp(name) / "streams", seed=3, config=cfg)
    truth = yaml.safe_load((out / "streams_truth.yaml").read_text())
    est, _ = temporal_calibration(read_sequence(out / "video.igs.mha"), read_sequence(out / "tracker.igs.mha"))
    return est, truth


@pytest.fixture(scope="module")
def sweeping(tmp_path_factory):
    """Scan lines fired right to left over 85 ms (as measured on the PLUS recording), stamped at the middle."""
    return _streams(tmp_path_factory, "sweeping", line_sweep_s=0.085, first_line="right", stamp_at="middle")


@pytest.fixture(scope="module")
def simultaneous(tmp_path_factory):
    """The same motion with every scan line fired at the stamp's instant: the cause switched off."""
    return _streams(tmp_path_factory, "simultaneous", line_sweep_s=0.0)


def _old_signal_lag(est, width=SMALL["scanner"]["image_size"][0]):
    """The lag of the former video signal (perpendicular distance from the image's top centre)."""
    return estimate_lag(est.video.with_values(top_centre_distance(est.video.lines, width)), est.tracker).tracker_lag_s


# --------------------------------------------------------------------------- simulated moving acquisitions
@pytest.mark.slow
def test_central_scan_line_recovers_the_lag_and_the_old_signal_is_biased(sweeping):
    """Known lag -65 ms, scan lines fired in sequence: the central scan line's depth recovers it
    within 2 ms; the perpendicular distance from the top centre (the former signal) is off by
    more than 4 ms (measured: 7.0-8.0 ms on seeds 0-5)."""
    est, truth = sweeping
    assert truth["central_line_lag_s"] == pytest.approx(-0.065)
    assert est.scan_line.geometry.kind == "curvilinear" and est.scan_line.source == "recording"
    assert abs(est.tracker_lag_s - truth["central_line_lag_s"]) < 2e-3, est.tracker_lag_s
    old = _old_signal_lag(est)
    assert abs(old - truth["central_line_lag_s"]) > 4e-3, old


@pytest.mark.slow
def test_sweep_time_direction_and_each_scan_lines_own_time(sweeping):
    """The firing times are measured: 85 ms right to left; each scan line's own lag spans
    tens of ms across the image, and timed by the model they agree with the central one."""
    est, truth = sweeping
    sw = est.sweep
    assert sw.detected and sw.first_line == "right"
    assert abs(sw.sweep_s - truth["line_sweep_s"]) < max(3 * sw.sweep_std_s, 0.006), (sw.sweep_s, sw.sweep_std_s)
    assert abs(sw.correlation) > 0.95
    raw = [r["raw_lag_s"] for r in sw.scan_line_lags]
    timed = [r["timed_lag_s"] for r in sw.scan_line_lags]
    assert raw[0] - raw[-1] > 0.05  # right first: the left scan lines are seen later
    assert max(abs(t - est.tracker_lag_s) for t in timed) < 5e-3, timed
    assert sw.residual_tilt_std_deg < 0.3 * sw.tilt_std_deg


@pytest.mark.slow
def test_without_sequential_firing_the_effect_goes_away(simultaneous):
    """Switch the cause off (all scan lines at once): no sweep is detected, the tilts no longer
    follow the depth rate, and the former signal is no longer biased."""
    est, truth = simultaneous
    assert truth["line_sweep_s"] == 0.0
    assert abs(est.tracker_lag_s - truth["central_line_lag_s"]) < 2e-3
    assert abs(_old_signal_lag(est) - truth["central_line_lag_s"]) < 2e-3
    sw = est.sweep
    assert not sw.detected and sw.first_line is None and sw.sweep_s < 0.01
    raw = [r["raw_lag_s"] for r in sw.scan_line_lags]
    assert max(raw) - min(raw) < 5e-3


def test_line_offsets_reference_point():
    from planecal.simulate.streams import line_offsets

    np.testing.assert_allclose(line_offsets(5, 0.08, "left", "start"), [0, 0.02, 0.04, 0.06, 0.08])
    np.testing.assert_allclose(line_offsets(5, 0.08, "right", "middle"), [0.04, 0.02, 0, -0.02, -0.04])
    np.testing.assert_allclose(line_offsets(5, 0.08, "left", "end"), [-0.08, -0.06, -0.04, -0.02, 0])


def test_per_line_poses_equal_to_the_frame_pose_give_the_same_image():
    """The firing-time option leaves a still probe's frames unchanged (the default session's)."""
    from planecal.simulate import Session
    from planecal.simulate.ultrasound import UltrasoundSimulator

    s = Session(0, {"session": {"n_single_plane": 1, "n_multi_plane": 1, "n_validation": 1, "n_intrinsics_images": 3},
                    **{"scanner": SMALL["scanner"]}})
    us = UltrasoundSimulator(s.model, s.cfg)
    T = s.poses["single_plane"][0].tank_from_probe
    a = us.simulate(s.setup.scenes["single_plane"], T, np.random.default_rng(1)).bmode
    b = us.simulate(s.setup.scenes["single_plane"], T, np.random.default_rng(1), line_poses=np.repeat(T[None], us.nb, 0)).bmode
    assert np.array_equal(a, b)
    moved = np.repeat(T[None], us.nb, 0)
    moved[:, 2, 3] += np.linspace(-3, 3, us.nb)  # the probe rises 6 mm during the sweep
    c = us.simulate(s.setup.scenes["single_plane"], T, np.random.default_rng(1), line_poses=moved).bmode
    assert not np.array_equal(a, c)


def test_central_scan_line_of_a_linear_and_a_curvilinear_fan():
    lin = np.zeros((100, 200), np.uint8)
    lin[10:90, 40:161] = 255
    c = central_scan_line(lin)
    assert c.geometry.kind == "linear" and c.lateral == pytest.approx(100.0) and c.extent == pytest.approx(120.0)
    # a line v = 50 + 0.1 (u - 100) crosses the central column at row 50: range from the face, the
    # mask's top edge half a pixel above its first row (9.5)
    assert c.ranges(np.array([[0.1, -1.0, 50 - 10.0]]))[0] == pytest.approx(40.5, abs=1e-9)
    from planecal.simulate.config import load_config
    from planecal.simulate.probe import ProbeModel

    m = ProbeModel.from_config(load_config())
    cf = central_scan_line(m.fan_mask())
    assert cf.geometry.kind == "curvilinear"
    np.testing.assert_allclose(cf.geometry.apex_px, m.apex_px, atol=1.5)
    assert abs(cf.lateral) < 0.01 and cf.extent == pytest.approx(2 * m.half_angle, rel=0.02)


# --------------------------------------------------------------------------- recording checks
def _poses(t, z, x=None):
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, 2, 3] = z
    if x is not None:
        T[:, 0, 3] = x
    return T


def test_count_cycles():
    t = np.linspace(0, 10, 500)
    assert count_cycles(np.sin(2 * np.pi * 0.5 * t)) == 5.0
    assert count_cycles(t) == 0.0
    noisy = np.sin(2 * np.pi * t) + 0.1 * np.random.default_rng(0).normal(size=t.size)
    assert count_cycles(noisy) == 10.0


def test_motion_checks_pass_up_and_down_refuse_sliding_and_ramps():
    rng = np.random.default_rng(0)
    tv = np.sort(rng.uniform(0, 12, 140))
    s = np.arange(-1, 13, 0.02)
    z = lambda t: 8 * np.sin(2 * np.pi * 0.7 * t) + 3 * np.sin(2 * np.pi * 1.13 * t)  # noqa: E731
    depth = lambda t: -4.0 * z(t) + rng.normal(0, 0.3, np.size(t))  # noqa: E731

    def run(video_z, poses):
        video = PositionSignal(tv, depth(tv) if video_z is None else video_z, "px", np.arange(tv.size))
        tracker = tracker_position_signal(s, poses)
        return check_motion(video, tracker, s, poses, 0.0)

    ok = run(None, _poses(s, z(s)))
    assert ok.normal_share > 0.95 and ok.cycles > 5 and not ok.warnings
    # sliding 25 mm sideways while bobbing 3 mm: the principal motion is along the plane
    slide = _poses(s, 3 * np.sin(2 * np.pi * 1.13 * s), x=25 * np.sin(2 * np.pi * 0.4 * s))
    with pytest.raises(DegenerateConfigurationError, match="not mostly perpendicular"):
        run(-4.0 * 3 * np.sin(2 * np.pi * 1.13 * tv), slide)
    # one slow descent: no cycle
    with pytest.raises(DegenerateConfigurationError, match="not periodic enough"):
        run(-4.0 * (2.0 * tv), _poses(s, 2.0 * s))
    # four cycles: accepted, with the advice to record longer
    few = run(-4.0 * 8 * np.sin(2 * np.pi * (4 / 12) * tv), _poses(s, 8 * np.sin(2 * np.pi * (4 / 12) * s)))
    assert 3 <= few.cycles < 5 and any("at least 5" in w for w in few.warnings)


# --------------------------------------------------------------------------- PLUS's setting
def test_plus_local_time_offset_key_is_the_device_set_exports():
    """lag.json's PLUS value is the one ``planecal export-plus --lag`` writes (one derivation of the
    sign: planecal.io.plus_config, tested against a clock model in tests/test_plus_export.py)."""
    from planecal.io.plus_config import video_local_time_offset_sec
    from planecal.temporal import driver

    for lag in (-0.0648, 0.0, 0.137):
        assert driver.plus_video_local_time_offset_sec(lag) == video_local_time_offset_sec(lag)
    assert driver.plus_video_local_time_offset_sec(0.07) == pytest.approx(0.07)  # the video device gets +lag


# --------------------------------------------------------------------------- PLUS's real buffers
def _plus_line_rows(images, n_scanlines=40):
    """A second implementation of PLUS's video signal (vtkPlusLineSegmentationAlgo, no clip
    rectangle): 40 vertical scan lines, the centre of gravity of the largest run above half the
    maximum on each, a line fitted to those points (RANSAC with a 0.5 px band, then total least
    squares on its inliers), and its row at x = width / 2 (pixel index coordinates)."""
    F, H, W = images.shape
    cols = (np.arange(n_scanlines) * (W - 1) / (n_scanlines - 1)).astype(int)
    rng = np.random.default_rng(0)
    rows = np.empty(F)
    for f in range(F):
        pts = []
        for x in cols:
            p = images[f, :, x].astype(float)
            if p.max() <= 0:
                continue
            above = p > 0.5 * p.max()
            edges = np.flatnonzero(np.diff(np.concatenate([[0], above.astype(int), [0]])))
            runs = edges.reshape(-1, 2)
            a, b = max(runs, key=lambda r: p[r[0]:r[1]].sum())
            k = np.arange(a, b)
            pts.append((x, (k * p[k]).sum() / p[k].sum()))
        pts = np.asarray(pts)
        best = None
        for _ in range(300):
            i, j = rng.choice(len(pts), 2, replace=False)
            d = pts[j] - pts[i]
            n = np.array([-d[1], d[0]]) / np.hypot(*d)
            inl = np.abs((pts - pts[i]) @ n) <= 0.5
            best = inl if best is None or inl.sum() > best.sum() else best
        c = pts[best].mean(axis=0)
        direction = np.linalg.svd(pts[best] - c)[2][0]
        rows[f] = c[1] + (0.5 * W - c[0]) / direction[0] * direction[1]
    return rows


def _plus_alignment(video_t, video_y, tracker_t, tracker_p, max_lag=0.5, resolution=0.001):
    """A second implementation of vtkPlusTemporalCalibrationAlgo's alignment, literally: the
    tracker's principal-axis signal over the common range shrunk by the maximum lag, clamped
    linear interpolation, the video normalised (mean, std) over the frames inside each shifted
    window, -SSD, a coarse grid of one frame period then ``resolution`` over +-3 periods, both
    signs of the tracker signal, the smaller |lag| adopted."""
    lo, hi = max(video_t[0], tracker_t[0]), min(video_t[-1], tracker_t[-1])
    keep = (video_t >= lo) & (video_t <= hi)
    tv, yv = video_t[keep], video_y[keep]
    sel = (tracker_t >= lo + max_lag) & (tracker_t <= hi - max_lag)
    pos, tt = tracker_p[sel], tracker_t[sel]
    axis = np.linalg.svd(pos - pos.mean(axis=0), full_matrices=False)[2][0]
    ym = pos @ axis

    def best(lags, sign):
        scores = []
        for off in lags:
            st = tv + off
            win = yv[(tv >= st[0]) & (tv <= st[-1])]
            f = (yv - win.mean()) / win.std(ddof=1)
            m = np.interp(st, tt, sign * ym)
            scores.append(-np.sum((f - (m - m.mean()) / m.std(ddof=1)) ** 2))
        return lags[int(np.argmax(scores))]

    period = (tv[-1] - tv[0]) / (tv.size - 1)
    out = []
    for sign in (1.0, -1.0):
        c = best(np.arange(-max_lag, max_lag + 1e-12, period), sign)
        out.append(best(np.arange(c - 3 * period, c + 3 * period + 1e-12, resolution), sign))
    return min(out, key=abs)


@pytest.mark.slow
def test_plus_baseline_reproduced_by_a_second_implementation():
    """PLUS's line detection and alignment re-implemented reproduce PLUS's baseline on the
    vendored buffers (-64.827 ms for -64.8266 ms); planecal's alignment of the same video signal
    is within 1.5 ms of it (measured -63.97 ms): what is left between planecal and PLUS is the
    alignment, not the signal."""
    from planecal.io.plus_transforms import resolve_transform

    v = read_sequence(WATER / "WaterTankBottomTranslationVideoBuffer.igs.mha")
    t = read_sequence(WATER / "WaterTankBottomTranslationTrackerBuffer-trimmed.igs.mha")
    T, ok, _, _ = resolve_transform(t)
    rows = _plus_line_rows(v.images)
    plus = _plus_alignment(v.timestamps, rows, t.timestamps[ok], T[ok, :3, 3])
    assert abs(plus - PLUS_BASELINE_LAG_S) < 2e-4, plus
    tracker = tracker_position_signal(t.timestamps, T, ok, time_range=(v.timestamps[0] - 0.5, v.timestamps[-1] + 0.5))
    ours = estimate_lag(PositionSignal(v.timestamps, rows, "px", np.arange(v.n_frames)), tracker).tracker_lag_s
    assert 0.3e-3 < abs(ours - plus) < 1.5e-3, (ours, plus)


@pytest.mark.slow
def test_real_water_tank_within_plus_tolerance_and_sweep_found(tmp_path):
    """PLUS's own test: TrackerLagSec -0.0648266 s with a 5 ms tolerance. The central scan
    line gives it (measured -63.97 ms); the former signal did not (-71.1 ms). The scan lines
    are fired right to left over 85 ms (the frame period is 85-87 ms)."""
    from planecal.temporal.driver import run_temporal

    doc, est = run_temporal(WATER / "WaterTankBottomTranslationVideoBuffer.igs.mha",
                            WATER / "WaterTankBottomTranslationTrackerBuffer-trimmed.igs.mha", tmp_path / "lag.json")
    assert abs(doc["tracker_lag_s"] - PLUS_BASELINE_LAG_S) < 5e-3, doc["tracker_lag_s"]
    assert doc["scan_line"]["kind"] == "linear" and doc["scan_line"]["central_column_px"] == pytest.approx(409.0, abs=2)
    old = _old_signal_lag(est, width=820)
    assert abs(old - PLUS_BASELINE_LAG_S) > 5e-3
    sw = doc["scan_line_timing"]
    assert sw["detected"] and sw["first_line"] == "right" and 0.075 < sw["sweep_s"] < 0.095
    assert doc["motion"]["motion_share_along_normal"] > 0.5 and doc["motion"]["cycles"] >= 5
    saved = json.loads((tmp_path / "lag.json").read_text())
    assert saved["scan_line_timing"]["first_line"] == "right" and "plus_video_local_time_offset_sec" in saved
