"""Goodness of fit: the refinement's residuals against the noise the measurements report.

Each candidate's scatter about its own fitted line (the segmentation's ``rms_px``) and a
tracking budget ``tracking_noise_mm`` (the tracker's error at the image along the plane
normal). A chi-square test per inlier line; far above means the geometry is inconsistent.
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration
from planecal.estimation.line_moments import LineMoments, line_terms
from planecal.trust.distributions import chi2_isf, chi2_sf  # noqa: F401 (the goodness of fit's test; re-exported)
from planecal.trust.options import TRACKING_NOISE_MM

#: Significance of the goodness-of-fit test: a consistent calibration is flagged once in 1000.
GOF_ALPHA = 1e-3


def own_line_rms(points) -> float:
    """RMS distance (px) of points (k, 2) to their own total-least-squares line: the
    candidate's ``rms_px`` as the segmentation reports it."""
    p = np.asarray(points, float).reshape(-1, 2)
    if len(p) < 3:
        return float("nan")
    s = np.linalg.svd(p - p.mean(0), compute_uv=False)
    return float(s[-1] / np.sqrt(len(p)))


def goodness_of_fit(cal: Calibration, planes, points, *, tracking_noise_mm: float = TRACKING_NOISE_MM,
                    alpha: float = GOF_ALPHA, moments: LineMoments | None = None) -> dict:
    """Chi-square test of the residuals against the noise the measurements report.

    Each inlier line ``i`` has ``k_i`` echo points with signed residuals ``r`` to the line the
    calibration predicts. A consistent model leaves, per line, an offset ``a_i`` and a tilt
    ``b_i`` of ``r`` along the line (its two constraints on the calibration), with variances

    - ``Var a_i = s_i^2 / k_i + sigma_t^2`` and
    - ``Var b_i = s_i^2 / sum_j s_ij^2 + (sigma_t / h_i)^2``,

    where ``s_i`` is the candidate's scatter about its own line (the segmentation's
    ``rms_px``), ``s_ij`` the points' positions along the line, ``h_i`` its half length (px)
    and ``sigma_t = tracking_noise_mm / a`` (``a`` the mean pixel spacing) the tracking budget:
    the pose error shifts the whole line by ``sigma_t`` RMS and tilts it so that its ends move by
    ``sigma_t`` RMS relative to its centre. ``X = sum_i a_i^2 / Var a_i + b_i^2 / Var b_i`` is
    chi-square on ``nu = 2 L - 8`` degrees of freedom (the 8 parameters were fitted to the same
    residuals); ``ratio = sqrt(X / nu)`` is about 1 when the model explains the data, and the
    test rejects at ``p < alpha``.

    ``moments``: :class:`~planecal.estimation.line_moments.LineMoments` of ``planes, points`` when the
    caller has them (the test needs nothing else from the points).

    Returns
    -------
    dict
        ``ratio``, ``critical_ratio``, ``chi2``, ``dof``, ``p_value``, ``rms_px``,
        ``expected_rms_px``, ``segmentation_rms_px`` (median), ``tracking_noise_px``,
        ``tracking_noise_mm``, ``consistent`` (bool, or None when the points carry no scatter:
        end points only).
    """
    lm = moments if moments is not None else LineMoments.from_points(planes, points)
    # the lines' own scatter, offset a = r_c and tilt b = sum(alpha r) / sum(alpha^2) per line
    # (``alpha`` the position along the line) from their moments: no pass over the points
    s_i = lm.own_line_rms()
    if not np.isfinite(s_i).any() or len(points) < 5:
        return {"consistent": None, "reason": "the measurements carry no point scatter (end points only)"}
    s_i = np.where(np.isfinite(s_i), s_i, np.nanmedian(s_i))
    track_px = float(tracking_noise_mm / np.mean(cal.scale))
    terms = line_terms(cal, lm)
    k, ss, h = lm.k.astype(float), lm.s_uu, lm.half_length
    a = terms.r_c
    with np.errstate(invalid="ignore", divide="ignore"):
        b = np.where(ss > 0, terms.a_u + lm.s_uv / ss * terms.a_v, 0.0)
    ms = (k * a * a + ss * terms.a_u ** 2 + 2 * lm.s_uv * terms.a_u * terms.a_v + lm.s_vv * terms.a_v ** 2) / k
    var = s_i ** 2 * k / np.maximum(k - 2, 1)  # the own-line fit took 2 degrees of freedom
    X_l = a * a / (var / k + track_px ** 2)
    tilt = (ss > 0) & (h > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        X_l = X_l + np.where(tilt, b * b / (var / np.where(tilt, ss, 1.0) + (track_px / np.where(tilt, h, 1.0)) ** 2), 0.0)
    X = float(np.sum(X_l))
    dof = max(2 * len(points) - 8, 1)
    p_value = chi2_sf(dof, X)
    return {
        "ratio": round(float(np.sqrt(X / dof)), 4),
        "chi2": round(float(X), 3),
        "dof": int(dof),
        "p_value": p_value,
        "critical_ratio": round(float(np.sqrt(chi2_isf(dof, alpha) / dof)), 4),
        "rms_px": round(float(np.sqrt(np.mean(ms))), 4),
        "expected_rms_px": round(float(np.sqrt(np.mean(s_i ** 2 + track_px ** 2))), 4),
        "segmentation_rms_px": round(float(np.median(s_i)), 4),
        "tracking_noise_px": round(track_px, 4),
        "tracking_noise_mm": float(tracking_noise_mm),
        "consistent": bool(p_value >= alpha),
    }


GOF_ADVICE = (
    "the residuals are {ratio:.2f} x what the segmentation and tracking noise explain (chi-square "
    "p = {p:.1e}): the geometry is inconsistent. Usual causes: a wrong marker square size "
    "(markers.*.square_mm), a wrong phantom pose or plane (phantoms.*), the wrong echo taken for the plane"
)
