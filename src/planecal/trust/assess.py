"""All checks of a refined calibration together: :func:`assess`.

The question is not "did LM converge" but "do the measurements determine this calibration,
and does the model explain them": observability (:mod:`planecal.trust.observability`), the
section 4.3 conditions (:mod:`planecal.trust.conditions`), the misfit-aware uncertainty
(:mod:`planecal.trust.uncertainty`) and the goodness of fit (:mod:`planecal.trust.fit`).
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration
from planecal.estimation.line_moments import LineMoments
from planecal.trust.conditions import section_43
from planecal.trust.fit import GOF_ADVICE, goodness_of_fit
from planecal.trust.metric import image_grid
from planecal.trust.observability import information, misfit_directions, observability, raise_if_degenerate
from planecal.trust.options import TOLERANCE_MM, TRACKING_NOISE_MM
from planecal.trust.uncertainty import jackknife

#: Redundancy (independent line constraints minus the 8 parameters) below which a variance
#: estimated from the data is not trustworthy: with nu degrees of freedom the relative standard
#: error of an estimated standard deviation is about 1 / sqrt(2 nu), 25 % at nu = 8.
MIN_REDUNDANCY = 8


def assess(cal: Calibration, planes, points, frames, *, where: str, image_size=None, rms_px: float | None = None,
           tolerance_mm: float = TOLERANCE_MM, tracking_noise_mm: float = TRACKING_NOISE_MM,
           uncertainty: bool = True) -> tuple[dict, dict | None, list]:
    """Diagnose a refined calibration; refuse it when the motion does not determine it.

    Parameters
    ----------
    cal : Calibration
        The refined calibration (or, when the refinement itself found the normal equations
        singular, the RANSAC one: the analysis then names the cause of the refusal).
    planes : (K, 4), points : list of K (k_i, 2), frames : (K,)
        The inlier measurements the refinement fitted.
    where : str
        Names the sequence and frames in the refusal.
    image_size : (w, h), optional
        The image the mapped-point std is judged over (default: the extent of the points).
    rms_px : float, optional
        Noise level of the noise-only information matrix (default: the RMS residual at ``cal``).
    uncertainty : bool
        Compute the jackknife (the misfit-aware uncertainty and the "poorly determined" warnings).

    Returns
    -------
    (diagnostics, uncertainty, warnings)
        ``diagnostics``: ``observability``, ``section_4_3``, ``goodness_of_fit``,
        ``uncertainty_trust`` and ``warnings``; ``uncertainty``: :func:`planecal.trust.uncertainty.jackknife`
        without its per-pixel and covariance arrays (or None); ``warnings``: the texts.

    Raises
    ------
    DegenerateConfigurationError
        When a direction is not determined (:func:`raise_if_degenerate`).
    """

    planes = np.asarray(planes, float).reshape(-1, 4)
    if image_size is None:
        allp = np.concatenate([np.asarray(p, float).reshape(-1, 2) for p in points])
        image_size = (float(np.ceil(allp[:, 0].max())) + 1, float(np.ceil(allp[:, 1].max())) + 1)
    grid = image_grid(image_size)
    lines = LineMoments.from_points(planes, points)  # the points are read once, here
    JtJ, m, cost = information(cal, planes, points, moments=lines)
    sigma2 = (rms_px ** 2) if rms_px is not None else cost / max(m - 8, 1)
    checks = section_43(cal, planes, frames, image_size, points, moments=lines)
    obs = observability(cal, JtJ / max(sigma2, 1e-300), grid, checks, planes, tolerance_mm=tolerance_mm)
    public_checks = {k: v for k, v in checks.items() if not k.startswith("_")}
    diag = {"section_4_3": public_checks, "observability": obs}
    raise_if_degenerate(obs, where)

    warnings = []
    n_lines = len(planes)
    redundancy = 2 * n_lines - 8
    trust = {"n_inlier_frames": checks["n_frames"], "n_measurements": n_lines, "redundancy": int(redundancy),
             "min_redundancy": MIN_REDUNDANCY, "trustworthy": bool(redundancy >= MIN_REDUNDANCY)}
    unc = jackknife(cal, planes, points, frames, grid) if uncertainty else None
    if unc is not None:
        obs["misfit_directions"] = misfit_directions(cal, np.asarray(unc["cov_local"]), grid, checks, planes,
                                                     tolerance_mm=tolerance_mm)
        for d in obs["misfit_directions"] or []:
            if d["status"] == "poorly determined":
                warnings.append(
                    f"poorly determined: {d['text']} has a misfit-aware (jackknife) mapped-point std of "
                    f"{d['std_mm']:.2f} mm > {tolerance_mm:g} mm ({d['problem']}); {d['advice']}"
                )
                break
    if unc is not None and unc.get("n_failed"):
        warnings.append(
            f"poorly determined: frames {unc['failed_frames']} are essential (removing one leaves the calibration "
            "undetermined), so the jackknife could not assess them; add frames with more varied probe motion"
        )
    if not trust["trustworthy"]:
        warnings.append(
            f"only {n_lines} inlier line measurements ({checks['n_frames']} frames) for 8 parameters: "
            f"{redundancy} redundant constraints < {MIN_REDUNDANCY}, so the stated uncertainty and the "
            f"goodness of fit are not trustworthy; add frames (at least {(8 + MIN_REDUNDANCY + 1) // 2} single-plane "
            "frames, better 15 or more)"
        )
    gof = goodness_of_fit(cal, planes, points, tracking_noise_mm=tracking_noise_mm, moments=lines)
    diag["goodness_of_fit"] = gof
    if gof.get("consistent") is False:
        warnings.append(GOF_ADVICE.format(ratio=gof["ratio"], p=gof["p_value"]))
    diag["uncertainty_trust"] = trust
    diag["warnings"] = list(warnings)
    if unc is not None:
        unc = {k: v for k, v in unc.items() if k not in ("point_std_mm",)}
        unc["trustworthy"] = trust["trustworthy"]
    return diag, unc, warnings
