"""Ultrasound image-formation physics, measured on simulated images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from planecal.geometry import invert_rigid, transform_planes
from planecal.simulate import Session
from planecal.simulate.motion import _base, pose_from
from planecal.simulate.scene import rot
from planecal.simulate.truth import plane_truth
from planecal.simulate.ultrasound import UltrasoundSimulator

# one worker runs this module, so that its module-scoped fixtures are built once
pytestmark = pytest.mark.xdist_group("simulate_physics")

RAYLEIGH_MEAN_OVER_STD = np.sqrt(np.pi / 2) / np.sqrt(2 - np.pi / 2)  # 1.913
SMALL = {"session": {"n_intrinsics_images": 3, "n_single_plane": 2, "n_multi_plane": 1, "n_validation": 1}}


@pytest.fixture(scope="module")
def sim():
    S = Session(0, SMALL)
    return S, UltrasoundSimulator(S.model, S.cfg)


def _display_row_to_range(S, v, u=None):
    """Display range (mm from the apex) of pixel rows on the central column."""
    m = S.model
    u = m.apex_px[0] if u is None else u
    return m.pixel_to_display_polar(np.stack([np.full_like(v, u, dtype=float), v], -1))[0]


def test_speckle_envelope_is_rayleigh(sim):
    S, us = sim
    T = S.poses["validation"][0].tank_from_probe
    r = us.rho_d - S.model.radius
    ratios, moments = [], []
    for seed in range(4):  # independent speckle realisations of the homogeneous gel
        fr = us.simulate(S.setup.scenes["validation"], T, np.random.default_rng(seed), homogeneous=True)
        env = fr.envelope.astype(float)[40:216, (r > 20) & (r < 110)]  # before log compression
        ratios.append(env.mean() / env.std())
        I = env**2
        moments.append((I**2).mean() / I.mean() ** 2)  # exponential intensity: 2
    ratios = np.array(ratios)
    assert abs(ratios.mean() - RAYLEIGH_MEAN_OVER_STD) < 0.03, ratios
    assert np.all(np.abs(ratios - RAYLEIGH_MEAN_OVER_STD) < 0.06), ratios
    assert abs(np.mean(moments) - 2.0) < 0.1, moments


def _central_profile(img, S):
    u = int(round(S.model.apex_px[0]))
    return img[:, u - 1 : u + 2].astype(float).mean(1)


def test_echo_thickens_with_obliquity(sim):
    """The elevation beam spreads an oblique plane's echo over sigma_e * tan(theta) in range.

    Measured: the intensity-weighted RMS width of the envelope around the echo on the central
    lines. Predicted: a Gaussian pulse (axial sigma) convolved with the elevation profile's
    range spread; intensity widths are the amplitude widths / sqrt(2).
    """
    S, us = sim
    scene = S.setup.scenes["single_plane"]
    bm = S.cfg["beam"]
    h = 60.0
    fwhm = 2 * np.sqrt(2 * np.log(2))
    sig_ax = np.interp(h / S.model.depth, [0, 1], [bm["axial_fwhm_near_mm"], bm["axial_fwhm_far_mm"]]) / fwhm
    sig_e = np.hypot(bm["elevation_fwhm_focus_mm"], bm["elevation_divergence"] * (h - bm["elevation_focus_mm"])) / fwhm
    measured, predicted = [], []
    for tilt in (0.0, 8.0, 16.0, 24.0):
        widths = []
        for seed in range(3):
            T = pose_from([0.0, 0.0, 8.0], h, _base(0.0) @ rot("x", np.radians(tilt)), S.model.radius)
            fr = us.simulate(scene, T, np.random.default_rng(seed))
            for k in range(us.nb // 2 - 10, us.nb // 2 + 11):
                # window around the echo found on the envelope itself
                near = np.abs(us.rho_d - (S.model.radius + h * 1540 / 1482)) < 6
                c = us.rho_d[near][np.argmax(fr.envelope[k, near])]
                sel = np.abs(us.rho_d - c) < 3.0
                I = fr.envelope[k, sel].astype(float) ** 2
                r = us.rho_d[sel]
                mu = (I * r).sum() / I.sum()
                widths.append(np.sqrt((I * (r - mu) ** 2).sum() / I.sum()))
        measured.append(np.mean(widths))
        spread = sig_e * np.tan(np.radians(tilt)) * 1540 / 1482
        predicted.append(np.hypot(sig_ax, spread) / np.sqrt(2))
    measured, predicted = np.array(measured), np.array(predicted)
    assert np.all(np.diff(measured) > 0), measured
    assert measured[-1] > 1.6 * measured[0], measured
    np.testing.assert_allclose(measured, predicted, rtol=0.15)


def test_reverberation_at_twice_the_probe_to_plane_distance(sim):
    S, us = sim
    scene = S.setup.scenes["single_plane"]
    R0 = S.model.radius
    for h in (35.0, 45.0):
        T = pose_from([0.0, 0.0, 8.0], h, _base(0.3), R0)
        img = us.simulate(scene, T, np.random.default_rng(5)).bmode
        prof = _central_profile(img, S)
        v = np.arange(len(prof), dtype=float)
        rng_mm = _display_row_to_range(S, v)
        primary = int(np.argmax(np.where(rng_mm < R0 + h * 1540 / 1482 + 4, prof, 0)))
        d1 = rng_mm[primary] - R0  # displayed face-to-plane distance
        # the brightest echo beyond the plate's own (back-face) echoes
        far = np.where(rng_mm > R0 + 1.5 * d1, prof, 0)
        rev = int(np.argmax(far))
        d2 = rng_mm[rev] - R0
        assert prof[rev] > 100 and d2 / d1 == pytest.approx(2.0, abs=0.03), (h, d1, d2)


def _hough_lines(img, mask, thr, k=1, erase=14):
    """A simple Hough detector: binarise at ``thr``, take the top peak, erase it, repeat."""
    g = cv2.GaussianBlur(img, (0, 0), 1.5)
    bw = ((g >= thr) & (mask > 0)).astype(np.uint8) * 255
    V, U = np.mgrid[0 : bw.shape[0], 0 : bw.shape[1]]
    out = []
    for _ in range(k):
        L = cv2.HoughLines(bw, 1, np.pi / 360, 20)
        if L is None or len(L) == 0:
            break
        r, t = L[0][0]
        line = np.array([np.cos(t), np.sin(t), -r])
        out.append(line)
        bw[np.abs(U * line[0] + V * line[1] + line[2]) < erase] = 0
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_brightest_line_is_wrong_in_a_quarter_to_a_third_of_frames(seed):
    S = Session(seed, {"session": {"n_intrinsics_images": 3, "n_multi_plane": 1, "n_validation": 1}})
    assert len(S.poses["single_plane"]) == 30
    us = UltrasoundSimulator(S.model, S.cfg)
    s, mask = S.setup, S.model.fan_mask()
    wrong, found, crossing = 0, 0, 0
    for i, p in enumerate(S.poses["single_plane"]):
        img = S.ultrasound_frame(us, "single_plane", i).bmode  # exactly the frame a dataset of this seed holds
        m = s.marker_from_probe @ invert_rigid(p.tank_from_probe) @ s.tank_from_marker["floor"]
        planes = transform_planes(m, s.phantom_planes["floor"])
        _, echoes = plane_truth(S.model, s.scenes["single_plane"], p.tank_from_probe, planes, s.marker_from_probe,
                                S.fit_water.calibration)
        if echoes[0] is None:
            continue
        crossing += 1
        E = np.asarray(echoes[0])
        def on(l, E=E):
            return np.median(np.abs(E @ l[:2] + l[2])) < 6.0

        top = _hough_lines(img, mask, thr=160, k=1)
        wrong += not (top and on(top[0]))
        found += any(on(l) for l in _hough_lines(img, mask, thr=128, k=5))
    assert crossing >= 28
    assert 0.25 <= wrong / crossing <= 0.35, wrong / crossing
    # the plane is still there: a detector that offers several candidates finds it
    assert found / crossing >= 0.95, found / crossing


def test_speed_of_sound_mapping_is_along_scan_lines(sim):
    """A point at true range rho is displayed at R + (c0/c)(rho - R) on its own scan line."""
    S, _ = sim
    m = S.model
    uv = m.fan_pixels(step=16)
    X = m.pixel_to_probe(uv, 1482.0)
    rho_d, phi = m.pixel_to_display_polar(uv)
    rho = np.hypot(X[:, 0], X[:, 1])
    np.testing.assert_allclose(np.arctan2(X[:, 0], X[:, 1]), phi, atol=1e-12)
    np.testing.assert_allclose(rho - m.radius, (rho_d - m.radius) * 1482.0 / 1540.0, atol=1e-9)
    np.testing.assert_allclose(m.probe_to_pixel(X, 1482.0), uv, atol=1e-9)
