"""The live session's defaults (kept free of imports, so that the command line's help is quick)."""

#: Default target (mm): the stop rule asks the written calibration's stated p95 of the mapped
#: points' misfit-aware std over the image (``uncertainty.point_error_mm.p95``) for at most this:
#: the 1 mm tolerance of ``diagnostics.tolerance_mm`` (the order of the point reconstruction
#: accuracy a freehand 3D system is used at) over 95 % of the image, not only in its middle.
DEFAULT_TARGET_MM = 1.0

#: The guidance advises motions until every direction's frame-level std is at most this fraction
#: of the target (the frame-level information is more optimistic than the jackknife the
#: calibration states: 0.40 against 0.52 mm on the guided session of docs/live.md).
GUIDANCE_FRACTION = 0.5

#: Default: the image moved less than this (mm) from a kept frame -> near-duplicate. Twice the
#: jitter of an optical tracker specified at 0.25 mm RMS: a static probe's frames stay below it,
#: a moving probe's (mm to tens of mm per frame; the PLUS single-wall sweep: 14-54 mm) exceed it.
MIN_MOTION_MM = 0.5

#: Lever arm (mm) for the near-duplicate bound without a calibration estimate.
LEVER_MM = 150.0

#: Kept frames at most per segment (memory and recalibration time; docs/live.md).
MAX_KEPT = 600

#: The speed of sound in water at 20 C, m/s (Bilaniuk and Wong 1993: 1482.3): the default medium.
WATER_20C_M_S = 1482.0
