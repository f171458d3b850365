"""The live session's defaults (kept free of imports, so that the command line's help is quick)."""

#: Default target (mm): every direction's frame-level std at most this. Half the 1 mm tolerance of
#: ``diagnostics.tolerance_mm`` (the order of the point reconstruction accuracy a freehand 3D
#: system is used at), so that the worst direction is within the tolerance at two standard
#: deviations (about 95 %), not at one.
DEFAULT_TARGET_MM = 0.5

#: Default: the image moved less than this (mm) from a kept frame -> near-duplicate. Twice the
#: jitter of an optical tracker specified at 0.25 mm RMS: a static probe's frames stay below it,
#: a moving probe's (mm to tens of mm per frame; the PLUS single-wall sweep: 14-54 mm) exceed it.
MIN_MOTION_MM = 0.5

#: Lever arm (mm) for the near-duplicate bound without a calibration estimate.
LEVER_MM = 150.0
