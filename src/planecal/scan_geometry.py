"""The scan geometry of a B-mode image, and the speed-of-sound remapping along scan lines.

A scanner converts echo time to range with its own speed of sound ``c0`` (1540 m/s), along
each scan line. For a curvilinear probe the scan lines fan out from a virtual apex and
range is counted from the transducer face, at radius ``R`` from the apex; in a medium of
speed ``c`` an echo from true range ``rho`` is displayed at

    rho' = R + (c0 / c) (rho - R)                       (same scan-line angle).

So an image taken in one medium and a calibration made in another differ by a radial
remapping about the apex, not by a scale about the image origin. Displayed in the
calibration medium (speed ``c_cal``) the point shown at range ``rho'`` of a validation
image (``c_val``) would be at ``R + (c_val / c_cal) (rho' - R)``. A linear probe is the limit
of an apex at infinity: depth below the face row scales by the same ratio.

The geometry (apex, face radius) is read off the fan mask: its straight sides meet at the
apex; its top edge is the face.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ScanGeometry:
    """Where the scan lines of an image come from.

    Attributes
    ----------
    kind : {"curvilinear", "linear"}
    spacing_mm : ndarray, shape (2,)
        The display's nominal pixel spacing (mm/px, columns and rows).
    apex_px : ndarray, shape (2,) or None
        Curvilinear: the virtual apex (u, v), px (usually above the image).
    radius_mm : float or None
        Curvilinear: range of the transducer face from the apex, mm.
    face_row : float or None
        Linear: the image row of the transducer face.
    """

    kind: str
    spacing_mm: np.ndarray
    apex_px: np.ndarray | None = None
    radius_mm: float | None = None
    face_row: float | None = None

    def scan_coordinates(self, uv):
        """(lateral, range) of pixels (..., 2): scan-line angle (rad) and range from the apex
        (mm) for a curvilinear probe; column (mm) and depth (mm) for a linear one."""
        uv = np.asarray(uv, dtype=float)
        s = np.asarray(self.spacing_mm, float)
        if self.kind == "linear":
            return uv[..., 0] * s[0], (uv[..., 1] - (self.face_row or 0.0)) * s[1]
        x = (uv - self.apex_px) * s
        return np.arctan2(x[..., 0], x[..., 1]), np.hypot(x[..., 0], x[..., 1])

    def range_on_line(self, segment, lateral) -> np.ndarray:
        """Range (mm) at which the scan lines ``lateral`` (..., K) (as :meth:`scan_coordinates`
        gives them) cross the infinite line through ``segment`` (..., 2, 2) px, one line per
        leading index; NaN where a scan line runs parallel to it."""
        s = np.asarray(self.spacing_mm, float)
        segment = np.asarray(segment, dtype=float)
        lateral = np.asarray(lateral, dtype=float)
        if self.kind == "linear":
            p = segment * s
            p[..., 1] -= (self.face_row or 0.0) * s[1]
            d = p[..., 1, :] - p[..., 0, :]
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (lateral - p[..., 0, 0, None]) / d[..., 0, None]
            out = p[..., 0, 1, None] + t * d[..., 1, None]
            return np.where(np.abs(d[..., 0, None]) > 1e-9, out, np.nan)
        p = (segment - self.apex_px) * s
        n = np.stack([-(p[..., 1, 1] - p[..., 0, 1]), p[..., 1, 0] - p[..., 0, 0]], axis=-1)
        c = n[..., 0] * p[..., 0, 0] + n[..., 1] * p[..., 0, 1]
        den = np.sin(lateral) * n[..., 0, None] + np.cos(lateral) * n[..., 1, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = c[..., None] / den
        return np.where((np.abs(den) > 1e-9 * np.linalg.norm(n, axis=-1)[..., None]) & (rho > 0), rho, np.nan)

    @property
    def face_range(self) -> float:
        """Range (mm) of the probe face in :meth:`scan_coordinates`' units."""
        return float(self.radius_mm) if self.kind == "curvilinear" else 0.0

    def remap(self, uv, ratio: float) -> np.ndarray:
        """Move pixels (..., 2) along their scan lines: range beyond the face times ``ratio``.

        ``remap(uv, c_val / c_cal)`` maps a validation-medium pixel to where the same
        physical point is displayed in the calibration medium; ``remap(., 1 / ratio)`` is its
        inverse.
        """
        uv = np.asarray(uv, dtype=float)
        s = np.asarray(self.spacing_mm, float)
        if self.kind == "linear":
            out = uv.copy()
            out[..., 1] = self.face_row + ratio * (uv[..., 1] - self.face_row)
            return out
        x = (uv - self.apex_px) * s  # mm, apex-centred display coordinates
        rho = np.linalg.norm(x, axis=-1, keepdims=True)
        R = float(self.radius_mm)
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(rho > 0, (R + ratio * (rho - R)) / rho, 1.0)
        return self.apex_px + x * scale / s

    def depth_mm(self, uv) -> np.ndarray:
        """Displayed depth (...) of pixels (..., 2): distance from the transducer face along
        each pixel's scan line, mm on the display's scale.

        Curvilinear: range from the virtual apex minus the face radius; linear: row distance
        from the face row times the row spacing. Negative above the face. This is the depth
        of the paper's Table 1 bands (wires "at 20-120 mm" are depths below the face).
        """
        uv = np.asarray(uv, dtype=float)
        s = np.asarray(self.spacing_mm, float)
        if self.kind == "linear":
            return (uv[..., 1] - float(self.face_row)) * s[1]
        return np.linalg.norm((uv - self.apex_px) * s, axis=-1) - float(self.radius_mm)

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "spacing_mm": np.asarray(self.spacing_mm).tolist(),
            "apex_px": None if self.apex_px is None else np.asarray(self.apex_px).tolist(),
            "radius_mm": self.radius_mm,
            "face_row": self.face_row,
        }

    @classmethod
    def from_dict(cls, d: dict) -> ScanGeometry:
        return cls(
            kind=d["kind"],
            spacing_mm=np.asarray(d["spacing_mm"], float),
            apex_px=None if d.get("apex_px") is None else np.asarray(d["apex_px"], float),
            radius_mm=d.get("radius_mm"),
            face_row=d.get("face_row"),
        )


def _consensus_line(points: np.ndarray, tol_px: float = 1.5):
    """Line (a, b, c) through the largest straight run of (n, 2) edge points.

    Deterministic RANSAC over pairs of 40 evenly spaced points, then total least squares on
    the consensus set: the fan's arcs are outliers to its straight sides.
    """
    idx = np.linspace(0, len(points) - 1, min(40, len(points))).astype(int)
    best, best_n = None, -1
    for i in idx:
        for j in idx:
            if j <= i:
                continue
            p, q = points[i], points[j]
            d = q - p
            L = np.hypot(*d)
            if L < 10:
                continue
            n = np.array([-d[1], d[0]]) / L
            inl = np.abs((points - p) @ n) <= tol_px
            if inl.sum() > best_n:
                best, best_n = inl, int(inl.sum())
    P = points[best] if best is not None else points
    c = P.mean(axis=0)
    _, _, Vt = np.linalg.svd(P - c, full_matrices=False)
    n = Vt[1]
    return np.array([n[0], n[1], -n @ c])


def estimate_scan_geometry(mask, spacing_mm) -> ScanGeometry:
    """Read the scan geometry off a fan mask.

    Parameters
    ----------
    mask : array_like, shape (H, W), bool
        Nonzero inside the imaged region.
    spacing_mm : (2,)
        Nominal display spacing, mm/px.

    Returns
    -------
    ScanGeometry
        Curvilinear when the mask's left and right edges converge (apex = their meeting
        point; face radius = median apex distance of the mask's top edge); linear when they
        are parallel (face row = median top row).
    """
    m = np.asarray(mask) != 0
    if m.ndim != 2 or not m.any():
        raise ValueError("estimate_scan_geometry: empty or non-2-D mask")
    s = np.asarray(spacing_mm, float)
    rows = np.flatnonzero(m.any(axis=1))
    left = np.array([[np.argmax(m[r]), r] for r in rows], float)
    right = np.array([[m.shape[1] - 1 - np.argmax(m[r, ::-1]), r] for r in rows], float)
    cols = np.flatnonzero(m.any(axis=0))
    top = np.array([[c, np.argmax(m[:, c])] for c in cols], float)
    # the straight sides, in px (their meeting point does not depend on the spacing)
    lm, rm = _consensus_line(left), _consensus_line(right)
    cross = np.cross(lm, rm)
    dir_l = np.array([-lm[1], lm[0]])
    dir_r = np.array([-rm[1], rm[0]])
    sin_angle = abs(dir_l[0] * dir_r[1] - dir_l[1] * dir_r[0])
    if abs(cross[2]) < 1e-12 or sin_angle < np.sin(np.radians(2.0)):
        face = float(np.median(top[:, 1]))
        return ScanGeometry("linear", s, face_row=face)
    apex = cross[:2] / cross[2]
    # the face: the top edge away from the sides (the central 60 % of the columns)
    lo, hi = np.quantile(top[:, 0], [0.2, 0.8])
    t = top[(top[:, 0] >= lo) & (top[:, 0] <= hi)]
    radius = float(np.median(np.linalg.norm((t - apex) * s, axis=1)))
    return ScanGeometry("curvilinear", s, apex_px=apex, radius_mm=radius)
