"""The live session's defaults (kept free of imports, so that the command line's help is quick)."""

#: Default target (mm): the stop rule asks the written calibration's stated least determined
#: direction (its misfit-aware jackknife std in mapped-point mm, the figure ``confident`` asks to be
#: at most the 1 mm ``diagnostics.tolerance_mm``) for at most this: three quarters of the
#: tolerance, so that the session does not stop at the first recalibration whose jackknife
#: happens to dip below it (docs/live.md). The stated figure has a floor set by the motion and
#: the tracker's noise (the guided in-process sessions of docs/live.md stop at 0.59-0.69 mm): a
#: target below it is never reached.
DEFAULT_TARGET_MM = 0.75

#: The guidance advises motions until every direction's frame-level std is at most this fraction
#: of the target (the frame-level information is more optimistic than the jackknife the
#: calibration states: 0.48-0.54 against 0.59-0.69 mm at the stops of docs/live.md's in-process study).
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

#: The speed of sound a scanner assumes (soft tissue), m/s: the default imaging medium.
SCANNER_M_S = 1540.0
