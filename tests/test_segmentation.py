"""Plane-echo detection on synthetic B-mode frames with known lines, PEARL, edge cases.

The frames are made here (independently of ``planecal.simulate``): a curvilinear fan, fully
developed speckle (complex Gaussian field through an anisotropic PSF: Rayleigh envelope), the
plane echo as a bright band of given thickness with speckle modulation, a shadow below it,
its reverberation at twice the range from the probe face, distractor lines, bubbles, residual
attenuation after TGC, and log compression.
"""

from __future__ import annotations

import numpy as np
import pytest

from planecal.errors import ConfigError
from planecal.geometry import point_line_distance
from planecal.segmentation import (
    Candidate,
    SegmentationOptions,
    detect_segments,
    detect_segments_debug,
    estimate_fan_mask,
    pearl,
)

# ----------------------------------------------------------------------------- frames


def line_through_points(p, q):
    l = np.cross(np.append(p, 1.0), np.append(q, 1.0))
    return l / np.hypot(l[0], l[1])


def make_frame(rng, H=480, W=640, line=None, *, thickness=2.0, echo_db=25.0, reverb_db=None,
               distractor=None, distractor_db=20.0, fan=True, shadow=0.2, dr_db=50.0,
               atten_db=8.0, bubbles=0, speckle=True):
    """A synthetic B-mode frame.

    Returns (image (H, W) uint8, fan mask (H, W) bool, visible echo extent (2, 2) or None).
    ``line`` is the echo's centre line (a, b, c); ``distractor`` = (a, b, c, t0, t1), a bright
    line segment between positions t0, t1 along its direction (-b, a).
    """
    import cv2

    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    apex = np.array([W / 2.0, -0.35 * H])
    r = np.hypot(u - apex[0], v - apex[1])
    phi = np.arctan2(u - apex[0], v - apex[1])
    r0, r1 = 0.38 * H, 1.33 * H
    mask = (r >= r0) & (r <= r1) & (np.abs(phi) <= np.radians(33)) if fan else np.ones((H, W), bool)
    if speckle:
        z = rng.standard_normal((H, W)) + 1j * rng.standard_normal((H, W))
        zr = cv2.GaussianBlur(z.real, (0, 0), sigmaX=2.0, sigmaY=0.9)
        zi = cv2.GaussianBlur(z.imag, (0, 0), sigmaX=2.0, sigmaY=0.9)
        spk = np.hypot(zr, zi)
        spk /= np.sqrt(np.mean(spk**2))
    else:
        spk = np.full((H, W), 1e-3)
    amp = spk.copy()
    ext = None
    mod = 0.75 + 0.25 * (spk if speckle else 1.0)
    if line is not None:
        a, b, c = line
        d = a * u + b * v + c
        below = np.sign(d) != np.sign(a * apex[0] + b * apex[1] + c)
        amp = np.where(below & (np.abs(d) > 2 * thickness), amp * shadow, amp)
        amp = amp + 10 ** (echo_db / 20) * np.exp(-0.5 * (d / thickness) ** 2) * mod
        if reverb_db is not None:
            # range (from the apex) of the echo along each pixel's beam, doubled from the face
            dirx, diry = np.sin(phi), np.cos(phi)
            with np.errstate(divide="ignore", invalid="ignore"):
                r_echo = -(a * apex[0] + b * apex[1] + c) / (a * dirx + b * diry)
            r_rev = r0 + 2.0 * (r_echo - r0)
            ok = np.isfinite(r_rev) & (r_echo > r0)
            drev = np.where(ok, r - r_rev, np.inf)
            amp = amp + 10 ** ((echo_db + reverb_db) / 20) * np.exp(-0.5 * (drev / thickness) ** 2) * mod
        on = mask & (np.abs(d) < 0.5)
        if on.any():
            pts = np.stack([u[on], v[on]], 1)
            s = pts @ np.array([-b, a])
            ext = np.array([pts[np.argmin(s)], pts[np.argmax(s)]])
    if distractor is not None:
        a, b, c, t0, t1 = distractor
        d = a * u + b * v + c
        t = -b * u + a * v
        amp = amp + 10 ** (distractor_db / 20) * np.exp(-0.5 * (d / 1.5) ** 2) * ((t > t0) & (t < t1))
    for _ in range(bubbles):
        cu, cv_ = rng.uniform(0.2 * W, 0.8 * W), rng.uniform(0.2 * H, 0.8 * H)
        amp = amp + 10 ** (25 / 20) * np.exp(-0.5 * ((u - cu) ** 2 + (v - cv_) ** 2) / 2.0**2)
    amp = amp * 10 ** (-atten_db * np.clip((r - r0) / (r1 - r0), 0, 1) / 20)
    db = 20 * np.log10(np.maximum(amp, 1e-6)) + dr_db
    img = np.clip(db / (dr_db + 30.0) * 255.0, 0, 255)
    img[~mask] = 0
    return img.astype(np.uint8), mask, ext


def rms_to(line, pts):
    return float(np.sqrt(np.mean(point_line_distance(line, pts) ** 2)))


def matching(cands, true_line, tol=2.0):
    """Indices of candidates whose points lie within ``tol`` px RMS of the true line."""
    return [i for i, c in enumerate(cands) if rms_to(true_line, c.points) <= tol]


DEFAULT_LINE = line_through_points([100.0, 250.0], [600.0, 320.0])


# ----------------------------------------------------------------------------- API


def test_candidate_fields_and_conventions():
    rng = np.random.default_rng(0)
    img, mask, ext = make_frame(rng, line=DEFAULT_LINE)
    cands = detect_segments(img)
    assert cands and all(isinstance(c, Candidate) for c in cands)
    for c in cands:
        assert c.segment.shape == (2, 2) and c.line.shape == (3,) and c.points.ndim == 2
        assert c.points.shape[1] == 2 and c.inlier_count == len(c.points) >= 3
        assert abs(np.hypot(c.line[0], c.line[1]) - 1) < 1e-12
        assert np.isfinite(c.score) and c.score > 0
        # the end points lie on the line, one point per scan column
        assert np.all(np.abs(point_line_distance(c.line, c.segment)) < 1e-9)
        assert len(np.unique(np.rint(c.points[:, 0]))) == len(c.points)
        assert c.segment[0, 0] <= c.segment[1, 0]
    assert [c.score for c in cands] == sorted((c.score for c in cands), reverse=True)


def test_clean_speckle_frame_line_is_accurate_and_first():
    rng = np.random.default_rng(1)
    img, mask, ext = make_frame(rng, line=DEFAULT_LINE, thickness=2.0, echo_db=25)
    cands = detect_segments(img, mask)
    assert matching(cands, DEFAULT_LINE, 2.0)[:1] == [0]
    best = cands[0]
    assert rms_to(DEFAULT_LINE, best.points) < 0.5
    # the segment spans the visible echo (the fan cuts it), to within a few px
    assert np.linalg.norm(best.segment[0] - ext[np.argmin(ext[:, 0])]) < 8
    assert np.linalg.norm(best.segment[1] - ext[np.argmax(ext[:, 0])]) < 8
    # the fitted line agrees with the truth along the segment, not just at the points
    assert np.abs(point_line_distance(DEFAULT_LINE, best.segment)).max() < 1.0


@pytest.mark.parametrize("angle_deg", [-30.0, -12.0, 0.0, 20.0, 35.0])
def test_thick_oblique_echo(angle_deg):
    rng = np.random.default_rng(int(angle_deg) + 100)
    t = np.radians(angle_deg)
    c0 = np.array([320.0, 260.0])
    d = np.array([np.cos(t), np.sin(t)])
    line = line_through_points(c0 - 100 * d, c0 + 100 * d)
    img, mask, ext = make_frame(rng, line=line, thickness=6.0, echo_db=20)
    cands = detect_segments(img)
    hits = matching(cands, line, 2.0)
    assert hits, [rms_to(line, c.points) for c in cands]
    assert cands[hits[0]].length > 0.6 * np.linalg.norm(ext[1] - ext[0])


def test_reverberation_is_not_preferred_over_the_echo():
    rng = np.random.default_rng(2)
    line = line_through_points([100.0, 170.0], [600.0, 200.0])
    img, mask, ext = make_frame(rng, line=line, reverb_db=-8.0, echo_db=22)
    cands = detect_segments(img)
    assert matching(cands, line, 2.0)[:1] == [0]
    # the reverberation is there and found too (RANSAC will reject it), but lower
    assert len(cands) >= 2


def test_distractor_line_and_bubbles():
    rng = np.random.default_rng(3)
    dl = line_through_points([200.0, 100.0], [400.0, 200.0])
    img, mask, ext = make_frame(rng, line=DEFAULT_LINE, distractor=(*dl, -1e9, 1e9),
                                distractor_db=22, bubbles=3)
    cands = detect_segments(img)
    assert matching(cands, DEFAULT_LINE, 2.0)
    assert matching(cands, dl, 2.0)  # kept for RANSAC, a separate candidate
    assert len(cands) <= SegmentationOptions().max_candidates


def test_brighter_distractor_crossing_the_echo():
    rng = np.random.default_rng(4)
    dl = line_through_points([150.0, 380.0], [560.0, 180.0])
    img, mask, ext = make_frame(rng, line=DEFAULT_LINE, distractor=(*dl, -1e9, 1e9), distractor_db=28,
                                echo_db=18)
    cands = detect_segments(img)
    assert matching(cands, DEFAULT_LINE, 2.0)


@pytest.mark.parametrize("seed", range(4))
def test_no_plane_gives_nothing(seed):
    rng = np.random.default_rng(50 + seed)
    img, mask, _ = make_frame(rng, line=None, bubbles=3, fan=seed % 2 == 0, atten_db=4.0 * seed)
    assert detect_segments(img) == []
    assert detect_segments(img, mask) == []


def test_with_and_without_mask():
    rng = np.random.default_rng(5)
    img, mask, _ = make_frame(rng, line=DEFAULT_LINE)
    est = estimate_fan_mask(img)
    assert (est == mask).mean() > 0.97
    for m in (None, mask, mask.astype(np.uint8) * 255):
        cands = detect_segments(img, m)
        assert matching(cands, DEFAULT_LINE, 1.0)[:1] == [0]


def test_no_fan_full_frame_speckle():
    rng = np.random.default_rng(6)
    img, _, _ = make_frame(rng, line=DEFAULT_LINE, fan=False)
    assert matching(detect_segments(img), DEFAULT_LINE, 1.0)[:1] == [0]


def test_anechoic_frame_without_speckle():
    """Like a real water tank: black except the echo (no fan visible)."""
    rng = np.random.default_rng(7)
    img, _, _ = make_frame(rng, line=DEFAULT_LINE, speckle=False, fan=True, thickness=1.5)
    assert (img > 0).mean() < 0.1
    cands = detect_segments(img)
    assert matching(cands, DEFAULT_LINE, 0.5)[:1] == [0]


@pytest.mark.parametrize("H, W", [(333, 517), (150, 201), (720, 960), (1024, 1280)])
def test_odd_and_large_sizes(H, W):
    rng = np.random.default_rng(H)
    line = line_through_points([0.15 * W, 0.5 * H], [0.85 * W, 0.62 * H])
    img, mask, ext = make_frame(rng, H=H, W=W, line=line, thickness=2.0 * H / 480)
    cands = detect_segments(img)
    assert matching(cands, line, 2.0 * max(1.0, H / 480))[:1] == [0]


def test_steep_streak_is_not_a_plane():
    """A ring-down streak runs along a scan line: never a plane's specular echo."""
    rng = np.random.default_rng(8)
    streak = line_through_points([330.0, 0.0], [350.0, 479.0])  # ~88 deg from the rows
    img, mask, _ = make_frame(rng, line=DEFAULT_LINE, distractor=(*streak, -1e9, 1e9), distractor_db=28)
    cands = detect_segments(img)
    assert matching(cands, DEFAULT_LINE, 2.0)
    assert not matching(cands, streak, 5.0)


@pytest.mark.parametrize("img", [np.zeros((480, 640), np.uint8), np.full((480, 640), 77, np.uint8),
                                 np.zeros((5, 5), np.uint8), np.full((1, 1), 255, np.uint8),
                                 np.zeros((0, 0), np.uint8), np.zeros((7, 300), np.uint8)])
def test_degenerate_images(img):
    assert detect_segments(img) == []


def test_tiny_image_with_a_line():
    img = np.zeros((24, 32), np.uint8)
    img[11:13, 2:30] = 200
    cands = detect_segments(img)
    # a 28 px line across a 32 px wide image is found, and no wrong line with it
    assert cands, "the line was not detected"
    for c in cands:
        assert rms_to(np.array([0.0, 1.0, -11.5]), c.points) < 1.0


def test_input_validation():
    with pytest.raises(ValueError):
        detect_segments(np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(ValueError):
        detect_segments(np.zeros((100, 100), np.uint8), mask=np.ones((50, 50), bool))
    with pytest.raises(ValueError):
        detect_segments(np.full((100, 100), 300.0))
    with pytest.raises(ConfigError):
        detect_segments(np.zeros((100, 100), np.uint8), no_such_option=1)
    # other dtypes in range are accepted
    rng = np.random.default_rng(9)
    img, _, _ = make_frame(rng, line=DEFAULT_LINE)
    a = detect_segments(img.astype(np.float64))
    b = detect_segments(img)
    assert len(a) == len(b) and np.array_equal(a[0].segment, b[0].segment)


def test_options_override_params():
    rng = np.random.default_rng(10)
    dl = line_through_points([200.0, 100.0], [400.0, 200.0])
    img, _, _ = make_frame(rng, line=DEFAULT_LINE, distractor=(*dl, -1e9, 1e9))
    assert len(detect_segments(img, max_candidates=1)) == 1
    p = SegmentationOptions(max_candidates=1)
    assert len(detect_segments(img, params=p)) == 1


def test_deterministic():
    rng = np.random.default_rng(11)
    img, _, _ = make_frame(rng, line=DEFAULT_LINE, reverb_db=-10, bubbles=2)
    a, b = detect_segments(img), detect_segments(img.copy())
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.segment.tobytes() == y.segment.tobytes()
        assert x.points.tobytes() == y.points.tobytes()
        assert x.score == y.score


def random_case(rng, H=480, W=640):
    ang = np.radians(rng.uniform(-25, 25))
    cen = np.array([W / 2 + rng.uniform(-0.15, 0.15) * W, rng.uniform(0.35, 0.85) * H])
    d = np.array([np.cos(ang), np.sin(ang)])
    line = line_through_points(cen - 100 * d, cen + 100 * d)
    kw = dict(thickness=rng.uniform(1.2, 6.5), echo_db=rng.uniform(14, 30),
              reverb_db=[None, -8.0, -14.0][rng.integers(3)], atten_db=rng.uniform(0, 15),
              bubbles=int(rng.integers(0, 4)), fan=bool(rng.random() < 0.8), shadow=rng.uniform(0.05, 0.6))
    if rng.random() < 0.5:
        a2 = np.radians(rng.uniform(-50, 50))
        p = np.array([rng.uniform(0.2, 0.8) * W, rng.uniform(0.15, 0.9) * H])
        dd = np.array([np.cos(a2), np.sin(a2)])
        l2 = line_through_points(p - 50 * dd, p + 50 * dd)
        t = p @ np.array([-l2[1], l2[0]])
        kw["distractor"] = (*l2, t - rng.uniform(30, 200), t + rng.uniform(30, 200))
        kw["distractor_db"] = rng.uniform(10, 26)
    return line, kw


def test_recall_on_random_synthetic_frames():
    """>= 95 % of frames have a candidate within 2 px RMS of the true line."""
    rng = np.random.default_rng(2024)
    n, hits, wrong = 40, 0, []
    for _ in range(n):
        line, kw = random_case(rng)
        img, mask, ext = make_frame(rng, line=line, **kw)
        cands = detect_segments(img)
        ok = matching(cands, line, 2.0)
        hits += bool(ok)
        wrong.append(len(cands) - len(ok))
    assert hits / n >= 0.95, (hits, n)
    assert np.mean(wrong) < 2.0


# ----------------------------------------------------------------------------- PEARL


def _two_lines_with_outliers(rng):
    l1 = np.array([0.0, 1.0, -50.0])  # v = 50
    l2 = line_through_points([0.0, 0.0], [100.0, 100.0])
    t = rng.uniform(0, 100, 150)
    p1 = np.stack([t, 50 + rng.normal(0, 0.5, t.size)], 1)
    s = rng.uniform(5, 95, 120)
    p2 = np.stack([s, s], 1) + rng.normal(0, 0.5, (s.size, 1)) * np.array([l2[0], l2[1]])
    out = rng.uniform(0, 100, (80, 2))
    pts = np.concatenate([p1, p2, out])
    truth = np.r_[np.zeros(len(p1), int), np.ones(len(p2), int), -np.ones(len(out), int)]
    return pts, truth, (l1, l2)


@pytest.mark.parametrize("smoothness", [0.0, 0.5])
def test_pearl_energy_decreases_and_recovers_lines(smoothness):
    rng = np.random.default_rng(12)
    pts, truth, (l1, l2) = _two_lines_with_outliers(rng)
    # perturbed truths, duplicates and random junk as proposals
    props = [l1 + [0.02, 0, 1.5], l2 + [0.03, -0.03, 2.0], l1 + [0, 0, 4.0]]
    for _ in range(6):
        a = rng.uniform(0, np.pi)
        props.append(np.array([np.cos(a), np.sin(a), -rng.uniform(0, 100)]))
    props = np.array([p / np.hypot(p[0], p[1]) for p in props])
    res = pearl(pts, np.ones(len(pts)), props, sigma=1.0, outlier_cost=9.0, label_cost=9.0 * 20,
                smoothness=smoothness)
    e = np.array(res.energy)
    assert np.all(np.diff(e) <= 1e-9 * np.abs(e[:-1]).max())
    assert e[-1] < e[0]
    assert len(res.lines) == 2
    for true in (l1, l2):
        k = int(np.argmin([rms_to(l, pts[truth == (0 if true is l1 else 1)]) for l in res.lines]))
        assert rms_to(res.lines[k], pts[truth == (0 if true is l1 else 1)]) < 0.7
    # most outliers labelled as such, most line points kept
    assert np.mean(res.labels[truth == -1] == -1) > 0.7
    assert np.mean(res.labels[truth >= 0] >= 0) > 0.95


def test_pearl_energy_monotone_inside_the_detector():
    rng = np.random.default_rng(13)
    img, _, _ = make_frame(rng, line=DEFAULT_LINE, reverb_db=-10, bubbles=3,
                           distractor=(*line_through_points([200, 100], [400, 200]), -1e9, 1e9))
    cands, dbg = detect_segments_debug(img)
    e = np.array(dbg["pearl"].energy)
    assert len(e) >= 3 and np.all(np.diff(e) <= 1e-9 * abs(e[0]))


def test_pearl_degenerate_inputs():
    res = pearl(np.zeros((0, 2)), np.zeros(0), np.array([[0.0, 1.0, 0.0]]), sigma=1, outlier_cost=9, label_cost=10)
    assert res.lines.shape == (0, 3) and res.labels.shape == (0,)
    pts = np.random.default_rng(0).uniform(0, 10, (5, 2))
    res = pearl(pts, np.ones(5), np.zeros((0, 3)), sigma=1, outlier_cost=9, label_cost=10)
    assert np.all(res.labels == -1)


# ----------------------------------------------------------------------------- compiled loops


def _same_candidates(a, b, tol=1e-9):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.points.shape == y.points.shape
        np.testing.assert_allclose(x.segment, y.segment, rtol=0, atol=tol)
        np.testing.assert_allclose(x.points, y.points, rtol=0, atol=tol)
        assert x.score == pytest.approx(y.score, rel=tol)


@pytest.mark.skipif(not __import__("planecal.segmentation.kernels", fromlist=["x"]).AVAILABLE,
                    reason="numba not installed")
def test_compiled_loops_equal_the_array_code(monkeypatch):
    """The detector with its compiled loops (:mod:`planecal.segmentation.kernels`) against the
    array code (the reference, ``kernels.COMPILED`` off) on random synthetic frames (distractors,
    reverberations, bubbles, no fan) and thick steep echoes: the same ridge points (the same
    float32 arithmetic: bit for bit), the same Hough proposals, the same PEARL labels, lines and
    energies to rounding, the same candidates to 1e-9 px; the sub-pixel points of a steep line
    (scanned along rows) and PEARL with and without its smoothness term alike."""
    from planecal.segmentation import kernels
    from planecal.segmentation.subpixel import echo_points

    rng = np.random.default_rng(77)
    frames = []
    for _ in range(6):
        line, kw = random_case(rng)
        frames.append(make_frame(rng, line=line, **kw)[0])
    for angle in (-55.0, 50.0):  # steeper than 45 deg: scanned along rows
        t = np.radians(angle)
        d = np.array([np.cos(t), np.sin(t)])
        frames.append(make_frame(rng, line=line_through_points([320, 260] - 100 * d, [320, 260] + 100 * d),
                                 thickness=5.0, echo_db=24, fan=False)[0])
    steep = 0
    for img in frames:
        got, dg = detect_segments_debug(img, max_tilt_deg=89.0)
        monkeypatch.setattr(kernels, "COMPILED", False)
        ref, dr = detect_segments_debug(img, max_tilt_deg=89.0)
        monkeypatch.setattr(kernels, "COMPILED", True)
        for f in ("uv", "normal", "contrast", "sigma"):
            assert getattr(dg["ridges"], f).tobytes() == getattr(dr["ridges"], f).tobytes()
        assert dg["proposals"].tobytes() == dr["proposals"].tobytes()
        np.testing.assert_array_equal(dg["pearl"].labels, dr["pearl"].labels)
        np.testing.assert_allclose(dg["pearl"].lines, dr["pearl"].lines, rtol=0, atol=1e-12)
        np.testing.assert_allclose(dg["pearl"].energy, dr["pearl"].energy, rtol=1e-12)
        _same_candidates(got, ref)
        steep += sum(abs(c.line[0]) > abs(c.line[1]) for c in ref)
    assert steep >= 2  # the row-scanned path is exercised
    # the sub-pixel points of a steep line directly, and a window reaching outside the frame
    norm = detect_segments_debug(frames[-1])[1]["mask"]
    smooth = frames[-1].astype(np.float32)
    for line, rng_t in ((np.array([np.cos(-0.6), np.sin(-0.6), -100.0]), (-300.0, 300.0)),
                        (np.array([0.2, 0.98, -470.0]) / np.hypot(0.2, 0.98), (-800.0, 800.0))):
        a = echo_points(smooth, 3.0, norm, line, rng_t, halfwidth=12.0, min_contrast=2.5, compiled=True)
        b = echo_points(smooth, 3.0, norm, line, rng_t, halfwidth=12.0, min_contrast=2.5, compiled=False)
        assert len(b.uv) > 20
        np.testing.assert_allclose(a.uv, b.uv, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.contrast, b.contrast, rtol=1e-12)
    pts, _, _ = _two_lines_with_outliers(np.random.default_rng(5))
    props = np.array([[0.0, 1.0, -48.0], [0.7, -0.7, 1.0], [1.0, 0.0, -30.0]])
    props /= np.hypot(props[:, 0], props[:, 1])[:, None]
    for smoothness in (0.0, 0.5):
        kw = dict(sigma=1.0, outlier_cost=9.0, label_cost=180.0, smoothness=smoothness)
        a, b = pearl(pts, np.ones(len(pts)), props, compiled=True, **kw), pearl(pts, np.ones(len(pts)), props,
                                                                                  compiled=False, **kw)
        np.testing.assert_array_equal(a.labels, b.labels)
        np.testing.assert_allclose(a.lines, b.lines, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.energy, b.energy, rtol=1e-12)
        assert a.iterations == b.iterations
