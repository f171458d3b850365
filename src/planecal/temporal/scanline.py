"""The central scan line of a B-mode image, and where a plane's echo line crosses it.

The video signal of a temporal calibration is the depth of the plane's echo *along one scan
line*: what that scan line measured is the distance to the plane at the instant it was fired.
Any other measure of the line's position mixes scan lines fired at other instants (a
scanner fires its scan lines one after another across the frame), so it mixes in the
probe's velocity: the perpendicular distance from a fixed point, for instance, is the central
depth times cos(tilt), and a moving probe tilts the line (docs/real_recordings.md).

The central scan line is the middle of the imaged scan lines: for a linear probe the middle
column of the imaged region, for a curvilinear probe the ray from the virtual apex at the
middle angle of the fan (:mod:`planecal.scan_geometry` reads both off a fan mask). Without a
mask the imaged region is estimated from the recording itself: the pixels that are ever
non-black (the per-pixel maximum over the frames), as :func:`planecal.segmentation.estimate_fan_mask`
does for one frame.

Coordinates are pixels throughout (the scan geometry is built with a 1 px spacing): the
signal is a range in px, the lateral coordinate a column (linear) or an angle in rad
(curvilinear).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.scan_geometry import ScanGeometry, estimate_scan_geometry

__all__ = ["CentralScanLine", "central_scan_line", "top_centre_distance"]

UNIT_SPACING = (1.0, 1.0)
EXTENT_QUANTILE = 0.002  # robust ends of the imaged lateral extent (isolated specks ignored)


@dataclass(frozen=True)
class CentralScanLine:
    """The scan lines of an image, their lateral extent and the central one.

    Attributes
    ----------
    geometry : planecal.scan_geometry.ScanGeometry
        In px (spacing 1 x 1).
    lateral_range : (float, float)
        Lateral coordinate of the first and last imaged scan line, left to right (column for
        a linear probe, angle in rad for a curvilinear one, :meth:`ScanGeometry.scan_coordinates`).
    source : str
        ``"mask"`` (given) or ``"recording"`` (estimated from the frames' maximum).
    """

    geometry: ScanGeometry
    lateral_range: tuple
    source: str

    @property
    def lateral(self) -> float:
        """Lateral coordinate of the central scan line."""
        return 0.5 * (self.lateral_range[0] + self.lateral_range[1])

    @property
    def extent(self) -> float:
        """Lateral extent of the imaged scan lines (last minus first)."""
        return float(self.lateral_range[1] - self.lateral_range[0])

    def ranges(self, lines, laterals=None) -> np.ndarray:
        """Range (px) at which image lines cross scan lines.

        Parameters
        ----------
        lines : array_like, shape (N, 3)
            ``(a, b, c)`` with ``a u + b v + c = 0`` (normalised or not).
        laterals : array_like, shape (K,), optional
            Scan lines (lateral coordinates); default the central one.

        Returns
        -------
        ndarray, shape (N,) (central) or (N, K)
            From the apex (curvilinear) or the face row (linear); NaN where a scan line runs
            parallel to the line.
        """
        L = np.atleast_2d(np.asarray(lines, dtype=float))
        lat = np.atleast_1d(np.asarray(self.lateral if laterals is None else laterals, dtype=float))
        out = np.full((L.shape[0], lat.size), np.nan)
        for i, (a, b, c) in enumerate(L):
            nrm = np.hypot(a, b)
            if not nrm > 0 or not np.isfinite(c):
                continue
            p0 = -c * np.array([a, b]) / nrm**2
            seg = np.stack([p0, p0 + 100.0 * np.array([-b, a]) / nrm])
            out[i] = self.geometry.range_on_line(seg, lat)
        return out[:, 0] if laterals is None else out

    def to_dict(self) -> dict:
        g = self.geometry
        d = {"kind": g.kind, "source": self.source,
             "lateral_range": [float(x) for x in self.lateral_range], "lateral": float(self.lateral)}
        if g.kind == "linear":
            d["lateral_unit"] = "column (px)"
            d["central_column_px"] = float(self.lateral)
        else:
            d["lateral_unit"] = "angle from the apex (rad)"
            d["apex_px"] = [float(x) for x in g.apex_px]
        return d


def _lateral_range(geometry: ScanGeometry, mask: np.ndarray) -> tuple:
    v, u = np.nonzero(mask)
    lat, _ = geometry.scan_coordinates(np.stack([u, v], axis=-1).astype(float))
    lo, hi = np.quantile(lat, [EXTENT_QUANTILE, 1.0 - EXTENT_QUANTILE])
    return float(lo), float(hi)


def central_scan_line(mask=None, images=None) -> CentralScanLine:
    """The central scan line, from a fan mask or, without one, from the recording's frames.

    Parameters
    ----------
    mask : array_like, shape (H, W), optional
        Nonzero inside the imaged region.
    images : array_like, shape (F, H, W), optional
        The recording (used when ``mask`` is None): the imaged region is the convex hull of
        the pixels that are non-black in some frame; the whole image if that covers less
        than a fifth of it (an anechoic tank where only the echo shows).

    Returns
    -------
    CentralScanLine

    Raises
    ------
    ValueError
        If neither is given, or the mask is empty.
    """
    from planecal.segmentation import estimate_fan_mask

    if mask is not None:
        m, source = np.asarray(mask) != 0, "mask"
    elif images is not None:
        imgs = np.asarray(images)
        m, source = estimate_fan_mask(imgs.max(axis=0)), "recording"
    else:
        raise ValueError("central_scan_line needs a fan mask or the recording's images")
    if m.ndim != 2 or not m.any():
        raise ValueError(f"central_scan_line: the fan mask (shape {m.shape}) is empty")
    geometry = estimate_scan_geometry(m, UNIT_SPACING)
    return CentralScanLine(geometry, _lateral_range(geometry, m), source)


def top_centre_distance(lines, width: int) -> np.ndarray:
    """The former video signal, kept for comparison: the perpendicular distance (px) from the
    top centre of the image, ``((width - 1) / 2, 0)``, to each line ``(a, b, c)`` (N, 3),
    positive below it. It is the central depth times cos(tilt) and so carries a term
    proportional to the probe's velocity when the scan lines are fired in sequence."""
    L = np.atleast_2d(np.asarray(lines, dtype=float))
    nrm = np.hypot(L[:, 0], L[:, 1])
    return -(L[:, 0] * 0.5 * (width - 1) + L[:, 2]) / nrm
