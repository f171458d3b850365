"""The verdict: is a calibration ``confident``, and why not.

:func:`plausibility_warnings` are the checks of a result RANSAC and LM did produce (inlier
share, scales against the nominal spacing, the iteration bound); :func:`competitor_resolved`
decides whether a competing surface is a reason; :func:`verdict` turns the warnings into
``confident`` and ``reasons``.
"""

from __future__ import annotations

import numpy as np


def verdict(ransac_confident: bool, warnings, informational=()) -> dict:
    """``confident``: True when nothing is known to be wrong with the calibration.

    That is: RANSAC reached its confidence before its iteration bound, every direction of the
    calibration is determined to the tolerance by the misfit-aware uncertainty, the residuals
    pass the goodness-of-fit test, the redundancy suffices for the uncertainty to be
    trustworthy, and no plausibility check (inlier share, scales) failed. ``reasons`` lists
    what failed. ``informational`` warnings are reported but are not reasons (a second surface
    that the first-echo rule resolved: the choice is made by the physics, not guessed).
    """
    reasons = [w for w in warnings if w not in set(informational)]
    if not ransac_confident and not any("iteration bound" in w for w in reasons):
        reasons.append("RANSAC stopped at its iteration bound")
    return {"confident": not reasons, "reasons": reasons}


def competitor_resolved(record: dict | None) -> bool:
    """Whether a competing surface (``diagnostics["competing_models"]``) leaves the
    calibration confident: only when RANSAC's own best model was kept as the shallower one,
    the depth of the other is known, and the other explains fewer frames. When RANSAC's best
    model was replaced (the swap), or the competitor is at least as well supported, the data
    do not single out the surface and the competing surface is a reason not to be confident."""
    rec = record or {}
    models = rec.get("models") or []
    kept = [m for m in models if m.get("kept")]
    other = [m for m in models if not m.get("kept")]
    if rec.get("depth_offset") is None or len(kept) != 1 or len(other) != 1:
        return False
    return kept[0].get("role") == "ransac" and len(other[0]["inlier_frames"]) < len(kept[0]["inlier_frames"])


#: What can legitimately make a pixel scale differ from the scanner's nominal spacing:
#: the speed of sound of the calibration medium against the scanner's 1540 m/s (water from 0
#: to 40 degC: 1402-1529 m/s; gels and tissue-mimicking media up to 1600 m/s), which scales
#: ranges, and a frame grabber's resampling of analogue video lines (non-square pixels: PAL
#: and NTSC digitised at 720 samples give pixel aspects 59/54 and 10/11, i.e. up to 9 %).
SPEED_RATIO_RANGE = (1402.0 / 1540.0, 1600.0 / 1540.0)
GRABBER_ASPECT_RANGE = (10.0 / 11.0, 1.0 / (10.0 / 11.0))
SCALE_RATIO_BOUNDS = (SPEED_RATIO_RANGE[0] * GRABBER_ASPECT_RANGE[0], SPEED_RATIO_RANGE[1] * GRABBER_ASPECT_RANGE[1])


def plausibility_warnings(out, nominal_spacing_mm=None, *, min_inlier_fraction: float = 0.5,
                          scale_ratio_bounds=SCALE_RATIO_BOUNDS) -> tuple:
    """Reasons to distrust a calibration that RANSAC and LM did produce.

    ``out`` is a :class:`planecal.estimation.procedure.CalibrationOutcome` (its ``frames_used``,
    ``inlier_frames``, ``calibration`` and ``confident``).

    RANSAC returns the best-supported model even when the data support no model well (a
    wrong plane pose, a detector that found the wrong echo everywhere): flag few inlier
    frames, scales outside what the speed of sound and a frame grabber can explain
    (:data:`SCALE_RATIO_BOUNDS`, 0.83-1.14 x the nominal spacing), and a search stopped by
    the iteration bound.
    """
    w = []
    n_used, n_in = len(out.frames_used), len(out.inlier_frames)
    if n_used and n_in < min_inlier_fraction * n_used:
        w.append(f"only {n_in} of {n_used} frames are inliers: check the phantom plane pose and the line detections")
    if nominal_spacing_mm is not None:
        nom = np.asarray(nominal_spacing_mm, float)
        ratio = out.calibration.scale / nom
        lo, hi = scale_ratio_bounds
        if np.any((ratio < lo) | (ratio > hi)):
            w.append(
                f"scales {np.round(out.calibration.scale, 5).tolist()} mm/px are {np.round(ratio, 3).tolist()} x the nominal "
                f"spacing {nom.tolist()}, outside the {lo:.2f}-{hi:.2f} that the speed of sound (1402-1600 m/s vs 1540) "
                "and a frame grabber's resampling (up to 10/11) explain: check the nominal spacing, the plane(s), the "
                "motion and the detections"
            )
    if not out.confident:
        w.append("RANSAC stopped at its iteration bound before reaching its confidence (raise ransac.max_iterations)")
    return tuple(w)
