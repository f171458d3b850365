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
apex; its top edge is the face. The fan's extent (its half-angle and depth, or a linear
probe's columns and depth) is read off the same mask: it bounds the pixels over which a
calibration for another medium is fitted (:mod:`planecal.imaging.media`) and tells one probe
from another when a calibration is carried to another depth (:mod:`planecal.imaging.transfer`).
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
    half_angle_rad : float or None
        Curvilinear: half the fan's opening angle, rad (in mm, i.e. with the spacing's aspect).
    fan_depth_mm : float or None
        The imaged depth below the face, mm on the display's scale (``spacing_mm``).
    columns : ndarray, shape (2,), or None
        Linear: the first and last imaged column, px.
    source : str or None
        Where the geometry comes from ("fan mask", "the images' fan", or an assumption).
    """

    kind: str
    spacing_mm: np.ndarray
    apex_px: np.ndarray | None = None
    radius_mm: float | None = None
    face_row: float | None = None
    half_angle_rad: float | None = None
    fan_depth_mm: float | None = None
    columns: np.ndarray | None = None
    source: str | None = None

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

    def in_fan(self, uv) -> np.ndarray:
        """(...) bool: pixels (..., 2) inside the imaged fan (below the face, within the fan's
        angle or columns and its depth; a bound that was not read off a mask is not applied)."""
        uv = np.asarray(uv, dtype=float)
        lateral, rng = self.scan_coordinates(uv)
        ok = rng >= self.face_range
        if self.fan_depth_mm is not None:
            ok &= rng <= self.face_range + float(self.fan_depth_mm)
        if self.kind == "curvilinear" and self.half_angle_rad is not None:
            ok &= np.abs(lateral) <= float(self.half_angle_rad)
        if self.kind == "linear" and self.columns is not None:
            ok &= (uv[..., 0] >= self.columns[0]) & (uv[..., 0] <= self.columns[1])
        return ok

    def fan_mask(self, image_size) -> np.ndarray:
        """(H, W) bool: the pixels of a ``(w, h)`` image inside the fan (:meth:`in_fan`)."""
        w, h = (int(x) for x in image_size)
        v, u = np.mgrid[0:h, 0:w].astype(float)
        return self.in_fan(np.stack([u, v], -1))

    def fan_pixels(self, image_size, step: float = 8.0) -> np.ndarray:
        """Pixel centres (K, 2) inside the fan and the image ``(w, h)``, on a grid of ``step`` px."""
        w, h = (int(x) for x in image_size)
        u = np.arange(0.0, w, step)
        v = np.arange(0.0, h, step)
        uv = np.stack(np.meshgrid(u, v), -1).reshape(-1, 2)
        return uv[self.in_fan(uv)]

    def to_dict(self) -> dict:
        d = {
            "kind": self.kind,
            "spacing_mm": np.asarray(self.spacing_mm).tolist(),
            "apex_px": None if self.apex_px is None else np.asarray(self.apex_px).tolist(),
            "radius_mm": self.radius_mm,
            "face_row": self.face_row,
        }
        if self.half_angle_rad is not None:
            d["fan_angle_deg"] = float(np.degrees(2.0 * self.half_angle_rad))
        if self.fan_depth_mm is not None:
            d["fan_depth_mm"] = float(self.fan_depth_mm)
        if self.columns is not None:
            d["columns"] = [float(x) for x in self.columns]
        if self.source is not None:
            d["source"] = self.source
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ScanGeometry:
        return cls(
            kind=d["kind"],
            spacing_mm=np.asarray(d["spacing_mm"], float),
            apex_px=None if d.get("apex_px") is None else np.asarray(d["apex_px"], float),
            radius_mm=d.get("radius_mm"),
            face_row=d.get("face_row"),
            half_angle_rad=None if d.get("fan_angle_deg") is None else float(np.radians(d["fan_angle_deg"])) / 2.0,
            fan_depth_mm=d.get("fan_depth_mm"),
            columns=None if d.get("columns") is None else np.asarray(d["columns"], float),
            source=d.get("source"),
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


def estimate_scan_geometry(mask, spacing_mm, source: str = "fan mask") -> ScanGeometry:
    """Read the scan geometry off a fan mask.

    Parameters
    ----------
    mask : array_like, shape (H, W), bool
        Nonzero inside the imaged region.
    spacing_mm : (2,)
        Nominal display spacing, mm/px.
    source : str
        Recorded as the geometry's ``source``.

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
    # the edges lie half a pixel outside the outermost pixel centres inside the mask
    left = np.array([[np.argmax(m[r]) - 0.5, r] for r in rows], float)
    right = np.array([[m.shape[1] - 1 - np.argmax(m[r, ::-1]) + 0.5, r] for r in rows], float)
    cols = np.flatnonzero(m.any(axis=0))
    top = np.array([[c, np.argmax(m[:, c]) - 0.5] for c in cols], float)
    # the straight sides, in px (their meeting point does not depend on the spacing)
    lm, rm = _consensus_line(left), _consensus_line(right)
    cross = np.cross(lm, rm)
    dir_l = np.array([-lm[1], lm[0]])
    dir_r = np.array([-rm[1], rm[0]])
    sin_angle = abs(dir_l[0] * dir_r[1] - dir_l[1] * dir_r[0])
    bottom = np.array([[c, m.shape[0] - 1 - np.argmax(m[::-1, c]) + 0.5] for c in cols], float)
    if abs(cross[2]) < 1e-12 or sin_angle < np.sin(np.radians(2.0)):
        face = float(np.median(top[:, 1]))
        # the imaged columns: the median extent of the rows (the sides are straight)
        columns = np.array([np.median(left[:, 0]), np.median(right[:, 0])])
        depth = (float(np.median(bottom[:, 1])) - face) * s[1]
        return ScanGeometry("linear", s, face_row=face, fan_depth_mm=depth, columns=columns, source=source)
    apex = cross[:2] / cross[2]
    # the sides' directions in mm, pointing away from the apex: half the angle between them
    sides = []
    for d in (dir_l, dir_r):
        d = d * s
        d = d / np.linalg.norm(d)
        sides.append(d if d[1] > 0 else -d)
    half = 0.5 * float(np.arccos(np.clip(sides[0] @ sides[1], -1.0, 1.0)))
    axis = (sides[0] + sides[1]) / np.linalg.norm(sides[0] + sides[1])

    def arc(points):
        """Distances (mm) from the apex of the edge points on the arc, away from the sides."""
        x = (points - apex) * s
        r = np.linalg.norm(x, axis=1)
        off_axis = np.arccos(np.clip((x @ axis) / np.maximum(r, 1e-12), -1.0, 1.0))
        keep = off_axis <= 0.8 * half
        return r[keep] if keep.any() else r

    radius = float(np.median(arc(top)))
    depth = float(np.median(arc(bottom))) - radius
    return ScanGeometry("curvilinear", s, apex_px=apex, radius_mm=radius, half_angle_rad=half, fan_depth_mm=depth,
                        source=source)


def fan_from_images(images, spacing_mm, threshold: float = 0, min_overlap: float = 0.85) -> ScanGeometry:
    """The scan geometry of a stack of B-mode images without a fan mask.

    The fan is the pixels above ``threshold`` in any image, when they outline one: the fan that
    :func:`estimate_scan_geometry` reads off that union must cover it (intersection over union
    at least ``min_overlap``). Images whose nonzero pixels are only echoes (a water tank imaged
    with the noise clipped away: the union is where the plane was seen, not the fan) outline
    none; the geometry is then a linear probe with its face at the image's top edge, and its
    ``source`` says that this was assumed.

    Parameters
    ----------
    images : iterable of (H, W) arrays, or an (F, H, W) array
    spacing_mm : (2,)
    """
    union = None
    for img in images:
        m = np.asarray(img) > threshold
        union = m if union is None else (union | m)
    s = np.asarray(spacing_mm, float)
    assumed = ScanGeometry("linear", s, face_row=-0.5,
                           source="assumed: a linear probe with its face at the image's top edge (no fan mask, and the "
                                  "images do not outline a fan)")
    if union is None or not union.any():
        return assumed
    g = estimate_scan_geometry(union, s, source=f"the images' fan (the pixels above {threshold:g} in any frame)")
    fan = g.fan_mask((union.shape[1], union.shape[0]))
    iou = (fan & union).sum() / max((fan | union).sum(), 1)
    return g if iou >= min_overlap else assumed
