"""Depth bands of the PRA tables (paper Table 1): the default bands, their labels and columns.

The one place that spells a band: its label ``"0-40 mm"`` (Table 1's columns, the points'
``band`` field) and its column ``pra_0_40_mm`` (trials.csv). The pipeline's bands come from
``evaluation.depth_bands_mm`` of the configuration, whose schema default is
:data:`DEFAULT_BANDS_MM`.
"""

from __future__ import annotations

import numpy as np

DEFAULT_BANDS_MM = ((0.0, 40.0), (40.0, 80.0), (80.0, 120.0))

TOTAL = "total"
"""Label of the all-points column of Table 1 (every point in some band)."""


def as_bands(bands) -> list[tuple[float, float]]:
    """Bands from a configuration value (a list of ``[lo, hi]`` pairs, mm) as (lo, hi) tuples."""
    return [tuple(b) for b in bands]


def band_label(lo: float, hi: float) -> str:
    """``"lo-hi mm"``, e.g. ``band_label(0, 40) == "0-40 mm"``."""
    return f"{lo:g}-{hi:g} mm"


def band_labels(bands=DEFAULT_BANDS_MM) -> list[str]:
    """The label of each band, in order."""
    return [band_label(lo, hi) for lo, hi in bands]


def band_column(lo: float, hi: float, prefix: str = "pra") -> str:
    """Column of a per-band mean in trials.csv: ``band_column(0, 40) == "pra_0_40_mm"``."""
    return f"{prefix}_{lo:g}_{hi:g}_mm"


def band_columns(bands=DEFAULT_BANDS_MM, prefix: str = "pra") -> list[str]:
    """The column of each band, in order."""
    return [band_column(lo, hi, prefix) for lo, hi in bands]


def depth_band_labels(depth_mm, bands=DEFAULT_BANDS_MM) -> list[str | None]:
    """The band label ``"lo-hi mm"`` of each depth, or None outside every band.

    Bands are half-open ``[lo, hi)``, the last one closed.
    """
    out = []
    for z in np.asarray(depth_mm, float):
        lab = None
        for lo, hi in bands:
            if lo <= z < hi or (hi == bands[-1][1] and z == hi):
                lab = band_label(lo, hi)
                break
        out.append(lab)
    return out
