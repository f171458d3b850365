"""Depth bands of the PRA tables (paper Table 1): the default bands and their labels.

Depth is the paper's: distance from the probe face along the point's scan line
(:meth:`planecal.scan_geometry.ScanGeometry.depth_mm`). Bands are half-open ``[lo, hi)``
except the last, which includes its upper end. A point deeper than the last band gets the
label :func:`beyond_label` (its own column of the table; it counts in the total); a point
above the first band or in a gap between bands gets no label (it counts in the total only).
"""

from __future__ import annotations

import numpy as np

DEFAULT_BANDS_MM = ((0.0, 40.0), (40.0, 80.0), (80.0, 120.0))


def band_label(lo: float, hi: float) -> str:
    """``"lo-hi mm"``."""
    return f"{lo:g}-{hi:g} mm"


def beyond_label(bands=DEFAULT_BANDS_MM) -> str:
    """The label of depths beyond the last band, ``"> hi mm"``."""
    return f"> {bands[-1][1]:g} mm"


def depth_band_labels(depth_mm, bands=DEFAULT_BANDS_MM) -> list[str | None]:
    """The band label ``"lo-hi mm"`` of each depth; :func:`beyond_label` beyond the last
    band; None above the first band, in a gap between bands, or for NaN."""
    out = []
    top = bands[-1][1]
    for z in np.asarray(depth_mm, float):
        lab = None
        for lo, hi in bands:
            if lo <= z < hi or (hi == top and z == hi):
                lab = band_label(lo, hi)
                break
        if lab is None and z > top:
            lab = beyond_label(bands)
        out.append(lab)
    return out
