"""The calibration for the medium the user images in: one matrix per speed of sound.

A scanner converts echo time to range with its own speed of sound ``c0`` (1540 m/s, soft
tissue). In a medium of speed ``c`` a point at true range ``rho`` from the apex shows at
``R + (c0 / c) (rho - R)`` along its scan line (:mod:`planecal.scan_geometry`), so the map from
pixels to the probe's scan plane depends on the medium. A calibration estimated for one speed
``c_e`` (the scanner's own with the scan-geometry model, the calibration medium's with the 8-DOF
model, :mod:`planecal.imaging.model`) holds for images taken at that speed; a pixel ``uv`` of an
image taken at speed ``c`` shows the point that an image at ``c_e`` shows at
``remap(uv, c / c_e)``. That map is exactly affine for a linear probe (depth below the face
scales) and at ``c = c_e``; for a curvilinear probe at another speed it is not, and
:func:`calibration_for_medium` fits the 8-DOF calibration (rotation, translation, two scales)
that reproduces it best over the fan's pixels, with the residual of that fit.

Examples
--------
>>> import numpy as np
>>> from planecal import Calibration
>>> from planecal.scan_geometry import ScanGeometry
>>> cal = Calibration(np.eye(3), [0.0, 0.0, 0.0], (0.2, 0.2))
>>> linear = ScanGeometry("linear", np.array([0.2, 0.2]), face_row=10.0)
>>> water = calibration_for_medium(cal, linear, estimate_speed=1540.0, speed=1482.0, image_size=(320, 240))
>>> np.round(water.calibration.scale, 5).tolist(), round(water.fit_rms_mm, 9)
([0.2, 0.19247], 0.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration

__all__ = ["MediumCalibration", "calibration_for_medium"]


@dataclass(frozen=True)
class MediumCalibration:
    """The 8-DOF calibration for images taken in a medium of one speed of sound.

    Attributes
    ----------
    calibration : Calibration
        ``marker_from_image`` for those images.
    speed_m_s : float
        The medium's speed of sound.
    fit_rms_mm, fit_max_mm : float
        RMS and largest distance (mm) over the fan between what this affine calibration and
        the exact map put at each pixel (0 at the estimate's own speed and for linear probes).
    covariance : ndarray, shape (8, 8), or None
        Over ``(rotvec, t, ax, ay)``, the estimate's covariance carried through the conversion.
    """

    calibration: Calibration
    speed_m_s: float
    fit_rms_mm: float
    fit_max_mm: float
    covariance: np.ndarray | None = None


def _in_plane_fit(p: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, float, float]:
    """``(theta, tx, ty, ax, ay)``: ``p ~ Rz(theta) (ax u, ay v) + (tx, ty)``, least squares.

    ``p`` (K, 2) are probe-plane points (mm) of the pixels ``uv`` (K, 2). Gauss-Newton from the
    linear (unconstrained) fit's rotation: the problem is a few thousand rows and 5 unknowns.
    """
    from scipy.optimize import least_squares

    u, v = uv[:, 0], uv[:, 1]
    A = np.column_stack([uv, np.ones(len(uv))])
    coef, *_ = np.linalg.lstsq(A, p, rcond=None)  # p ~ [u v 1] coef: columns of the 2x2 map, offset
    M = coef[:2].T
    theta0 = float(np.arctan2(M[1, 0] - M[0, 1], M[0, 0] + M[1, 1]))
    x0 = [theta0, coef[2, 0], coef[2, 1], float(np.hypot(M[0, 0], M[1, 0])), float(np.hypot(M[0, 1], M[1, 1]))]

    def resid(q):
        th, tx, ty, ax, ay = q
        c, s = np.cos(th), np.sin(th)
        return np.concatenate([c * ax * u - s * ay * v + tx - p[:, 0], s * ax * u + c * ay * v + ty - p[:, 1]])

    sol = least_squares(resid, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14, method="lm")
    r = resid(sol.x).reshape(2, -1)
    err = np.hypot(r[0], r[1])
    return sol.x, float(np.sqrt(np.mean(err**2))), float(err.max())


def _convert(cal: Calibration, geometry, ratio: float, uv: np.ndarray) -> tuple[Calibration, float, float]:
    """The affine calibration for images whose pixels map to the estimate's display through
    ``geometry.remap(., ratio)``, fitted over the pixels ``uv``."""
    q = geometry.remap(uv, ratio)
    p = q * cal.scale  # the estimate's probe-plane coordinates (mm, its image axes)
    (th, tx, ty, ax, ay), rms, worst = _in_plane_fit(p, uv)
    c, s = np.cos(th), np.sin(th)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R = cal.rotation @ Rz
    t = cal.translation + cal.rotation @ np.array([tx, ty, 0.0])
    return Calibration(R, t, (ax, ay)), rms, worst


def calibration_for_medium(cal: Calibration, geometry, *, estimate_speed: float, speed: float, image_size,
                           covariance=None, step: float = 8.0) -> MediumCalibration:
    """The 8-DOF calibration for images taken at ``speed`` from one estimated at ``estimate_speed``.

    Parameters
    ----------
    cal : Calibration
        The estimate, ``marker_from_image`` of images taken at ``estimate_speed``.
    geometry : planecal.scan_geometry.ScanGeometry
        The images' scan geometry (apex and face radius, or face row), with the fan's extent
        where known (the fit runs over the fan's pixels).
    estimate_speed, speed : float
        m/s.
    image_size : (w, h)
        px.
    covariance : array_like, shape (8, 8), optional
        The estimate's covariance over ``(rotvec, t, ax, ay)``; carried through the
        conversion's Jacobian (central differences).
    step : float
        Grid step (px) of the fan pixels the fit runs over.

    Returns
    -------
    MediumCalibration
        ``cal`` itself when the speeds are equal (the display grid is the calibration).
    """
    ratio = float(speed) / float(estimate_speed)
    cov = None if covariance is None else np.asarray(covariance, float)
    if ratio == 1.0:
        return MediumCalibration(cal, float(speed), 0.0, 0.0, cov)
    uv = geometry.fan_pixels(image_size, step)
    if len(uv) < 3:
        raise ValueError(f"calibration_for_medium: the fan covers fewer than 3 pixels of the {image_size} image")
    out, rms, worst = _convert(cal, geometry, ratio, uv)
    if cov is not None:
        J = conversion_jacobian(lambda c: _convert(c, geometry, ratio, uv)[0], cal, out)
        cov = J @ cov @ J.T
    return MediumCalibration(out, float(speed), rms, worst, cov)


def conversion_jacobian(convert, cal: Calibration, converted: Calibration | None = None) -> np.ndarray:
    """The Jacobian of a map of calibrations at ``cal``, by central differences.

    Parameters
    ----------
    convert : callable
        ``Calibration -> Calibration`` (a medium's conversion, a transfer to another depth).
    cal : Calibration
        Where to take it.
    converted : Calibration, optional
        ``convert(cal)``, when the caller has it.

    Returns
    -------
    ndarray, shape (8, 8)
        ``d convert(cal).params() / d cal.params()`` over ``(rotvec, t, ax, ay)``; the converted
        rotation vectors are differenced near ``converted``'s (no 2 pi wrap between them).
    """
    p0 = cal.params()
    base = (convert(cal) if converted is None else converted).params()
    J = np.zeros((8, 8))
    for k in range(8):
        h = 1e-6 * max(1.0, abs(p0[k])) if k < 6 else 1e-6 * p0[k]
        pp, pm = p0.copy(), p0.copy()
        pp[k] += h
        pm[k] -= h
        a, b = convert(Calibration.from_params(pp)).params(), convert(Calibration.from_params(pm)).params()
        a[:3] = base[:3] + _rotvec_difference(base[:3], a[:3])
        b[:3] = base[:3] + _rotvec_difference(base[:3], b[:3])
        J[:, k] = (a - b) / (2 * h)
    return J


def _rotvec_difference(ref, other) -> np.ndarray:
    """``other - ref`` for rotation vectors, taken near ``ref`` (no 2 pi wrap between them)."""
    ref, other = np.asarray(ref, float), np.asarray(other, float)
    d = other - ref
    n = np.linalg.norm(other)
    if n > np.pi / 2 and np.linalg.norm(d) > np.pi:
        alt = other - 2 * np.pi * other / n
        d = alt - ref
    return d
