"""The curvilinear probe and the scanner's display: pixels <-> the probe frame.

Probe frame (mm): origin at the virtual apex (centre of the curved array), x lateral
(increasing image column), y axial (away from the probe, increasing image row), z = x cross y
(elevation). A scan line at angle ``phi`` leaves the array at radius ``R`` and runs along
``(sin phi, cos phi, 0)``.

The scanner converts echo time to range with its assumed speed ``c0``: an echo from true
range ``rho`` (from the apex) at speed ``c`` is displayed at ``rho' = R + (c0/c)(rho - R)``,
along its own scan line. Pixels then sample the display on an isotropic grid of
``display_spacing_mm``, which the frame grabber stretches horizontally by ``grabber_aspect``.
This is why the exact pixel -> probe map is not affine when ``c != c0``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration

__all__ = ["ProbeModel", "display_spacing", "fit_calibration"]


@dataclass(frozen=True)
class ProbeModel:
    """Geometry of the probe and display.

    Attributes
    ----------
    radius : float
        ``R``, apex to array surface, mm.
    half_angle : float
        Half the fan angle, rad.
    depth : float
        Imaging depth from the face along each line (display), mm.
    c0 : float
        Speed of sound assumed by the scanner, m/s.
    spacing : (float, float)
        Display mm per image pixel along u and v (at ``c0``).
    apex_px : (float, float)
        The apex in pixel coordinates (above the image: negative v).
    image_size : (int, int)
        (width, height) px.
    """

    radius: float
    half_angle: float
    depth: float
    c0: float
    spacing: tuple[float, float]
    apex_px: tuple[float, float]
    image_size: tuple[int, int]

    @classmethod
    def from_config(cls, cfg: dict) -> ProbeModel:
        p, s = cfg["probe"], cfg["scanner"]
        R, half = float(p["radius_mm"]), np.radians(float(p["fan_angle_deg"])) / 2
        ps = display_spacing(cfg)
        sx, sy = ps * float(s["grabber_aspect"]), ps
        w, h = s["image_size"]
        # fan's top (face corners) sits top_margin_px below row 0
        v_apex = float(s["top_margin_px"]) - R * np.cos(half) / sy
        u_apex = (w - 1) / 2.0
        return cls(R, half, float(p["depth_mm"]), float(cfg["speed_of_sound"]["scanner"]),
                   (sx, sy), (u_apex, v_apex), (int(w), int(h)))

    # ---------------------------------------------------------------- display polar
    def pixel_to_display_polar(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (..., 2) -> display range ``rho'`` (mm from the apex) and angle ``phi`` (rad)."""
        uv = np.asarray(uv, dtype=float)
        x = (uv[..., 0] - self.apex_px[0]) * self.spacing[0]
        y = (uv[..., 1] - self.apex_px[1]) * self.spacing[1]
        return np.hypot(x, y), np.arctan2(x, y)

    def display_polar_to_pixel(self, rho_d, phi) -> np.ndarray:
        """Display range/angle -> pixels (..., 2)."""
        rho_d, phi = np.asarray(rho_d, float), np.asarray(phi, float)
        u = self.apex_px[0] + rho_d * np.sin(phi) / self.spacing[0]
        v = self.apex_px[1] + rho_d * np.cos(phi) / self.spacing[1]
        return np.stack([u, v], axis=-1)

    def in_fan_polar(self, rho_d, phi) -> np.ndarray:
        rho_d, phi = np.asarray(rho_d), np.asarray(phi)
        return (rho_d >= self.radius) & (rho_d <= self.radius + self.depth) & (np.abs(phi) <= self.half_angle)

    def fan_mask(self) -> np.ndarray:
        """(H, W) uint8, 255 inside the imaged fan."""
        w, h = self.image_size
        v, u = np.mgrid[0:h, 0:w].astype(float)
        rho, phi = self.pixel_to_display_polar(np.stack([u, v], -1))
        return np.where(self.in_fan_polar(rho, phi), 255, 0).astype(np.uint8)

    # ---------------------------------------------------------------- true geometry
    def true_range(self, rho_d, c: float):
        """Display range -> true range from the apex in a medium of speed ``c``."""
        return self.radius + (c / self.c0) * (np.asarray(rho_d, float) - self.radius)

    def display_range(self, rho, c: float):
        """True range from the apex -> displayed range."""
        return self.radius + (self.c0 / c) * (np.asarray(rho, float) - self.radius)

    def pixel_to_probe(self, uv, c: float) -> np.ndarray:
        """Exact map of pixels (..., 2) to probe-frame points (..., 3) in a medium of speed c."""
        rho_d, phi = self.pixel_to_display_polar(uv)
        rho = self.true_range(rho_d, c)
        return np.stack([rho * np.sin(phi), rho * np.cos(phi), np.zeros_like(rho)], axis=-1)

    def probe_to_pixel(self, X, c: float) -> np.ndarray:
        """Probe-frame points (..., 3) (their in-plane part) -> pixels (..., 2)."""
        X = np.asarray(X, float)
        rho, phi = np.hypot(X[..., 0], X[..., 1]), np.arctan2(X[..., 0], X[..., 1])
        return self.display_polar_to_pixel(self.display_range(rho, c), phi)

    def fan_pixels(self, step: int = 4) -> np.ndarray:
        """Pixel centres (K, 2) inside the fan on a grid of ``step`` px."""
        w, h = self.image_size
        v, u = np.mgrid[0:h:step, 0:w:step].astype(float)
        uv = np.stack([u.ravel(), v.ravel()], -1)
        rho, phi = self.pixel_to_display_polar(uv)
        return uv[self.in_fan_polar(rho, phi)]

    def to_dict(self) -> dict:
        return {
            "geometry": "curvilinear",
            "radius_mm": self.radius,
            "fan_angle_deg": float(np.degrees(2 * self.half_angle)),
            "depth_mm": self.depth,
            "scanner_speed_m_s": self.c0,
            "display_spacing_mm": list(self.spacing),
            "apex_px": list(self.apex_px),
            "image_size": list(self.image_size),
            "probe_frame": "origin at the virtual apex; x lateral (+u), y axial (+v), z = x cross y",
            "display_range": "rho' = R + (c0/c) (rho - R) along each scan line from the apex",
        }


def display_spacing(cfg: dict) -> float:
    """The scan converter's isotropic pixel (mm) at the scanner's speed: ``scanner.display_spacing_mm``,
    or with ``scanner.fit_depth`` the spacing that fits the fan's height (face corners to the
    deepest point, ``R + depth - R cos(half angle)``) into the image rows less twice the top margin."""
    s = cfg["scanner"]
    if not s.get("fit_depth"):
        return float(s["display_spacing_mm"])
    p = cfg["probe"]
    R, half = float(p["radius_mm"]), np.radians(float(p["fan_angle_deg"])) / 2
    height = R + float(p["depth_mm"]) - R * np.cos(half)
    return float(height / (int(s["image_size"][1]) - 2 * float(s["top_margin_px"])))


@dataclass(frozen=True)
class CalibrationFit:
    """The 8-DOF least-squares fit of the exact pixel -> marker map."""

    calibration: Calibration
    rms_mm: float
    max_mm: float


def fit_calibration(model: ProbeModel, marker_from_probe: np.ndarray, c: float, step: int = 4) -> CalibrationFit:
    """Best 8-DOF ``(R, t, ax, ay)`` over the fan for the medium speed ``c``.

    The exact map lies in the scan plane, so the optimum has the probe's plane: we fit an
    in-plane rotation ``theta``, translation and the two scales (linear least squares in
    ``(ax cos, ax sin, ay cos, ay sin, t)`` would not keep the rotation orthogonal, hence the
    small nonlinear solve).

    Returns
    -------
    CalibrationFit
        ``calibration`` maps pixels to the marker frame; ``rms_mm`` / ``max_mm`` are the
        residuals over the fan's pixels.
    """
    th, tx, ty, ax, ay, rms, worst = _in_plane_fit(model, float(c), int(step))
    R2 = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1.0]])
    M = np.asarray(marker_from_probe, float)
    cal = Calibration(M[:3, :3] @ R2, M[:3, :3] @ np.array([tx, ty, 0.0]) + M[:3, 3], (ax, ay))
    return CalibrationFit(cal, rms, worst)


@functools.lru_cache(maxsize=32)
def _in_plane_fit(model: ProbeModel, c: float, step: int) -> tuple[float, ...]:
    """``(theta, tx, ty, ax, ay, rms_mm, max_mm)`` of the in-plane fit (a pure function of the
    frozen model, so kept per process: every session and test builds the same few)."""
    from scipy.optimize import least_squares

    uv = model.fan_pixels(step)
    X = model.pixel_to_probe(uv, c)[:, :2]

    def resid(p):
        th, tx, ty, ax, ay = p
        c_, s_ = np.cos(th), np.sin(th)
        x = c_ * ax * uv[:, 0] - s_ * ay * uv[:, 1] + tx
        y = s_ * ax * uv[:, 0] + c_ * ay * uv[:, 1] + ty
        return np.concatenate([x - X[:, 0], y - X[:, 1]])

    sx, sy = model.spacing
    k = c / model.c0
    p0 = [0.0, -model.apex_px[0] * sx * k, -model.apex_px[1] * sy * k, sx * k, sy * k]
    sol = least_squares(resid, p0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    r = resid(sol.x).reshape(2, -1)
    err = np.hypot(r[0], r[1])
    return (*(float(v) for v in sol.x), float(np.sqrt(np.mean(err**2))), float(err.max()))
