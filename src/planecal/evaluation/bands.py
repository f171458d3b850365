"""Depth bands of the PRA tables (paper Table 1): the default bands, their labels and columns.

The one place that spells a band: its label ``"0-40 mm"`` (Table 1's columns, the points'
``band`` field) and its column ``pra_0_40_mm`` (trials.csv). The pipeline's bands come from
``evaluation.depth_bands_mm`` of the configuration; :data:`DEFAULT_BANDS_MM` is its schema
default (:class:`planecal.evaluation.options.EvaluationOptions`).

Depth is the paper's: distance from the probe face along the point's scan line
(:meth:`planecal.scan_geometry.ScanGeometry.depth_mm`). A point deeper than the last band
gets the label :func:`beyond_label` (its own column of Table 1); a point above the first
band or in a gap between bands gets none. The total counts every point.
"""

from __future__ import annotations

import numpy as np

from planecal.evaluation.options import EvaluationOptions

DEFAULT_BANDS_MM = EvaluationOptions().bands
"""The schema's default bands (``evaluation.depth_bands_mm``), ``(lo, hi)`` mm."""

TOTAL = "total"
"""Label of the all-points column of Table 1 (every point, in a band or not)."""


def as_bands(bands) -> list[tuple[float, float]]:
    """Bands from a configuration value (a list of ``[lo, hi]`` pairs, mm) as (lo, hi) tuples."""
    return [tuple(b) for b in bands]


def band_label(lo: float, hi: float) -> str:
    """``"lo-hi mm"``, e.g. ``band_label(0, 40) == "0-40 mm"``."""
    return f"{lo:g}-{hi:g} mm"


def band_labels(bands=DEFAULT_BANDS_MM) -> list[str]:
    """The label of each band, in order."""
    return [band_label(lo, hi) for lo, hi in bands]


def beyond_label(bands=DEFAULT_BANDS_MM) -> str:
    """The label of depths beyond the last band, ``"> hi mm"``."""
    return f"> {bands[-1][1]:g} mm"


def band_column(lo: float, hi: float, prefix: str = "pra") -> str:
    """Column of a per-band mean in trials.csv: ``band_column(0, 40) == "pra_0_40_mm"``."""
    return f"{prefix}_{lo:g}_{hi:g}_mm"


def band_columns(bands=DEFAULT_BANDS_MM, prefix: str = "pra") -> list[str]:
    """The column of each band, in order."""
    return [band_column(lo, hi, prefix) for lo, hi in bands]


def depth_band_labels(depth_mm, bands=DEFAULT_BANDS_MM) -> list[str | None]:
    """The band label ``"lo-hi mm"`` of each depth; :func:`beyond_label` beyond the last
    band; None above the first band, in a gap between bands, or for NaN.

    Bands are half-open ``[lo, hi)``, the last one closed.
    """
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
