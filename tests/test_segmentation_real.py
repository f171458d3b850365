"""Plane-echo detection on a real recording: PLUS's SingleWallCalibrationTest.mha.

100 frames of a real water-tank floor. The reference is an independent, deliberately simple
detector written here: per image column the row of the intensity maximum (sub-pixel by a
parabola through the peak), then a seeded RANSAC line fit and a least-squares refit on its
inliers. A frame counts as found when some candidate's line lies within 2 px RMS of the
reference line, the RMS being taken over the candidate's extent clipped to the reference's
(perpendicular distances to the reference line at every integer column of the overlap), and
the overlap covers at least half of the reference extent.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from planecal.io.plus import read_sequence
from planecal.segmentation import detect_segments

REAL = Path(__file__).resolve().parents[1] / "data" / "plus-single-wall" / "SingleWallCalibrationTest.mha"


def reference_line(img: np.ndarray, rng: np.random.Generator):
    """(m, q, u0, u1): v = m u + q fitted to per-column peaks; extent of the inliers."""
    from scipy.ndimage import gaussian_filter1d

    g = gaussian_filter1d(img.astype(np.float64), 1.0, axis=0)
    peak = g.max(axis=0)
    cols = np.nonzero(peak >= 0.3 * peak.max())[0]
    rows = g[:, cols].argmax(axis=0)
    inner = (rows > 0) & (rows < img.shape[0] - 1)
    cols, rows = cols[inner], rows[inner]
    y0, y1, y2 = g[rows - 1, cols], g[rows, cols], g[rows + 1, cols]
    den = y0 - 2 * y1 + y2
    v = rows + np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1), 0.0)
    u = cols.astype(np.float64)
    best = None
    for _ in range(300):
        i, j = rng.choice(len(u), 2, replace=False)
        if u[i] == u[j]:
            continue
        m = (v[j] - v[i]) / (u[j] - u[i])
        q = v[i] - m * u[i]
        inl = np.abs(v - (m * u + q)) / np.hypot(1, m) < 2.0
        if best is None or inl.sum() > best.sum():
            best = inl
    m, q = np.polyfit(u[best], v[best], 1)
    return m, q, u[best].min(), u[best].max()


def agrees(cand, ref) -> bool:
    m, q, r0, r1 = ref
    u0, u1 = sorted(cand.segment[:, 0])
    lo, hi = max(u0, r0), min(u1, r1)
    if hi - lo < 0.5 * (r1 - r0):
        return False
    u = np.arange(np.ceil(lo), np.floor(hi) + 1)
    a, b, c = cand.line
    v_c = -(a * u + c) / b
    d = (v_c - (m * u + q)) / np.hypot(1, m)  # perpendicular distance to the reference line
    return float(np.sqrt(np.mean(d**2))) <= 2.0


def test_tank_floor_found_in_real_frames():
    seq = read_sequence(REAL)
    rng = np.random.default_rng(0)
    found, n_cands, times = 0, [], []
    first = 0
    for img in seq.images:
        ref = reference_line(img, rng)
        t = time.process_time()
        cands = detect_segments(img)
        times.append(time.process_time() - t)
        ok = [k for k, c in enumerate(cands) if agrees(c, ref)]
        found += bool(ok)
        first += bool(ok) and ok[0] == 0
        n_cands.append(len(cands))
    n = len(seq.images)
    print(f"real data: found {found}/{n}, ranked first {first}/{n}, "
          f"{np.mean(n_cands):.2f} candidates/frame, {1e3 * np.mean(times):.1f} ms/frame (CPU)")
    assert found / n >= 0.95
    assert first / n >= 0.9
    assert np.mean(n_cands) <= 2.0


WATER_TANK = REAL.parents[1] / "plus-water-tank" / "WaterTankBottomTranslationVideoBuffer.igs.mha"
PLUS_BASELINE = Path(__file__).resolve().parent / "data" / "plus" / "LineSegmentationResultsBaseline.xml"


def test_water_tank_lines_agree_with_plus_own_segmentation():
    """PLUS's baseline of its own line segmentation on the water-tank video buffer
    (``LineSegmentationResultsBaseline.xml``, PlusLibData: its ``vtkLineSegmentationAlgoTest``; an
    independent detector, validated by PLUS): the detector's first candidate within 5 px of
    PLUS's line origin and 3 degrees of its direction in 196 of the 201 frames (measured before and
    after the detector's loops were compiled), some candidate in 200."""
    from planecal.bench.segmentation import plus_baseline_agreement, read_plus_baseline

    base = read_plus_baseline(PLUS_BASELINE)
    seq = read_sequence(WATER_TANK)
    assert len(base) == seq.n_frames == 201
    first, any_, missed = plus_baseline_agreement({i: detect_segments(seq.images[i]) for i in base}, base)
    assert first >= 196 and any_ >= 200, (first, any_, missed)
