"""Depth bands of the PRA tables (paper Table 1): the default bands and their labels."""

from __future__ import annotations

import numpy as np

DEFAULT_BANDS_MM = ((0.0, 40.0), (40.0, 80.0), (80.0, 120.0))




def depth_band_labels(depth_mm, bands=DEFAULT_BANDS_MM) -> list[str | None]:
    """The band label ``"lo-hi mm"`` of each depth, or None outside every band."""
    out = []
    for z in np.asarray(depth_mm, float):
        lab = None
        for lo, hi in bands:
            if lo <= z < hi or (hi == bands[-1][1] and z == hi):
                lab = f"{lo:g}-{hi:g} mm"
                break
        out.append(lab)
    return out
