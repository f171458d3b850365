"""The verdict: is a calibration ``confident``, is it ``consistent``, and why not.

:func:`plausibility_warnings` are the checks of a result RANSAC and LM did produce (inlier
share, scales against the nominal spacing, the iteration bound); :func:`verdict` turns the
warnings into ``confident`` and ``reasons``; :func:`consistency_verdict` says whether the
data contradict the model or the declared numbers (the goodness-of-fit test, the declared
planes and boards of :mod:`planecal.trust.consistency`): a known-inconsistent calibration,
which ``planecal calibrate`` writes for inspection but exits non-zero on. Whether a competing
surface is a reason is :mod:`planecal.trust.competing`'s judgement.
"""

from __future__ import annotations

import numpy as np

#: ``planecal calibrate``'s exit status for a calibration written but known to be inconsistent
#: with its data (``diagnostics.consistent`` false: the goodness-of-fit test failed or a declared
#: plane or board is contradicted); ``--accept-inconsistent`` makes it 0.
EXIT_INCONSISTENT = 3


def verdict(ransac_confident: bool, warnings, informational=()) -> dict:
    """``confident``: True when nothing is known to be wrong with the calibration.

    That is: RANSAC reached its confidence before its iteration bound, every direction of the
    calibration is determined to the tolerance by the misfit-aware uncertainty, the residuals
    pass the goodness-of-fit test, the redundancy suffices for the uncertainty to be
    trustworthy, no plausibility check (inlier share, scales) failed, no competing surface
    leaves the choice open and no declared plane or board is contradicted by the data.
    ``reasons`` lists what failed. ``informational`` warnings are reported but are not reasons
    (a declared speed of sound the calibration does not use).
    """
    reasons = [w for w in warnings if w not in set(informational)]
    if not ransac_confident and not any("iteration bound" in w for w in reasons):
        reasons.append("RANSAC stopped at its iteration bound")
    return {"confident": not reasons, "reasons": reasons}


def with_warning(out, warning: str):
    """``out`` (a CalibrationOutcome) with one more warning, a reason against ``confident``."""
    from dataclasses import replace

    d = dict(out.diagnostics or {})
    d["warnings"] = [*d.get("warnings", []), warning]
    d["reasons"] = [*d.get("reasons", []), warning]
    d["confident"] = False
    return replace(out, warnings=(*out.warnings, warning), diagnostics=d)


def consistency_verdict(goodness_of_fit: dict | None, consistency: dict | None) -> dict:
    """``consistent``: False when the data contradict the calibration's model or numbers.

    Parameters
    ----------
    goodness_of_fit : dict or None
        ``diagnostics.goodness_of_fit`` (its ``consistent`` is False when the test failed).
    consistency : dict or None
        ``diagnostics.consistency`` (its ``planes.planes[*].contradicted``).

    Returns
    -------
    dict
        ``consistent`` (bool) and ``inconsistencies`` (list of str: what contradicts what).
    """
    out = []
    g = goodness_of_fit or {}
    if g.get("consistent") is False:
        out.append(f"goodness of fit: residuals {g['ratio']:.2f} x the reported noise (critical {g['critical_ratio']:.2f})")
    for e in ((consistency or {}).get("planes") or {}).get("planes", []):
        if e.get("contradicted"):
            out.append(f"declared geometry: {e['plane']} is {e['offset_mm']:+.1f} +- {e['offset_std_mm']:.1f} mm, "
                       f"{e['tilt_deg']:.2f} +- {e['tilt_std_deg']:.2f} deg from where the data put it")
    return {"consistent": not out, "inconsistencies": out}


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
