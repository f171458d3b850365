"""The wire phantom in the verdict: the PRA a calibration gives against the PRA its uncertainty predicts.

The plane data cannot see an error that every frame shares and the calibration absorbs: a plane's
offset, every board printed at one wrong scale, a board the motion cannot check. The validation
frames can: their wire crossings are reconstructed with this calibration (the medium correction
of :func:`medium_correction`) and compared with where the tracked wires cross the calibrated scan
plane (the paper's PRA, :func:`planecal.evaluation.pra`): the difference ``v_i`` (mm, in the scan
plane) of each wire point.

**The prediction.** With the calibration and every declared number right up to the stated
uncertainty, ``v_i = G_i d + f_frame(i) + p + n_i``:

- ``d ~ N(0, C)``: the calibration's error, ``C`` its misfit-aware covariance (the jackknife's
  ``cov_local``), ``G_i`` the derivative of ``v_i`` (shared by every point);
- ``f``: the probe pose's tracking error at the image, per validation frame, ``tracking_noise_mm``
  (0.15 mm) on each in-plane axis;
- ``p``: the wire phantom's tracked pose, ``tracking_noise_mm`` per axis, shared by every frame;
- ``n_i``: per point, :data:`POINT_NOISE_MM` (0.1 mm) per in-plane axis: the wire's detected
  centre (0.1 px on the simulator, 0.03 mm), the 8-DOF model's misfit at the wire after the
  medium correction (0.105-0.109 mm RMS on simulated sessions) and the phantom's wire positions.

Its mean PRA is the predicted PRA (:data:`DRAWS` seeded draws). The test statistic is the mean PRA
after the best validation-medium speed within +-:data:`SPEED_TOLERANCE` (a phantom's datasheet
gives its gel's speed to ~+-10 m/s, and the gel's and the water's temperatures move it further;
that error scales every wire point's range along its scan line, and is fitted out rather than
counted as noise, which would hide a 1 % board error behind it); its null distribution is the
same statistic of the draws. A statistic beyond their 1 - :data:`ALPHA` quantile is an
inconsistency (``planecal calibrate`` exits 3).

**What it verifies.** For each declared number of the accuracy basis
(:mod:`planecal.trust.basis`), an error of its tolerance shifts every ``v_i`` (through the
calibration's response to it, and for the probe's and every board's scale also through the
validation frames' own tracked poses); ``power`` is the probability that the test catches it.
With the validation consistent, a number it catches with probability >= 0.95 counts as verified.
An inconsistency names the numbers whose error best explains the residuals (``explained_by``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from planecal.calibration import Calibration
from planecal.estimation.refine import apply_step
from planecal.evaluation import pra
from planecal.trust.axial import estimate_speed_m_s
from planecal.trust.options import TRACKING_NOISE_MM

#: Per-point noise (mm per in-plane axis) of a wire point besides the tracking (module docstring).
POINT_NOISE_MM = 0.1
#: How far the validation medium's speed may be off, relative (module docstring).
SPEED_TOLERANCE = 0.01
#: Level of the test (as the goodness of fit's).
ALPHA = 0.001
#: Seeded draws of the null model.
DRAWS = 4000
SEED = 20260
#: The name of the validation correction's speed ratio among the explanations (per 1 %).
SPEED_RATIO = "speed_of_sound_m_s.validation_medium / calibration_medium"
#: At least this many wire points in two frames for a test.
MIN_POINTS = 10


def medium_correction(ds, options=None, estimate_speed: float | None = None):
    """The correction from the medium the calibration is for to the validation medium: the
    one place the validation asks (:func:`planecal.trust.axial.estimate_speed_m_s` says which
    speed the estimate is for, ``estimate_speed`` when the calibration records it: its imaging
    model's; the ratio is ``c_validation`` over it)."""
    from planecal.study.evaluate import sound_speed_correction

    sos = ds.speed_of_sound
    speeds = {"scanner": sos.scanner, "calibration_medium": sos.calibration_medium, "validation_medium": sos.validation_medium,
              "estimate": estimate_speed}
    return sound_speed_correction(ds, options, estimate_speed_m_s(speeds))


def residuals(cal: Calibration, pts, correction, *, poses=None, wire_point=None) -> np.ndarray:
    """``v_i`` (V, 3), station frame: reconstructed wire point minus where the wire meets the
    calibrated scan plane (``poses``, ``wire_point`` replace the tracked ones)."""
    r = pra(cal, pts.station_from_marker if poses is None else poses, pts.uv,
            pts.wire_point if wire_point is None else wire_point, pts.wire_direction, correction)
    return r.reconstructed - r.intersection


def residual_jacobian(cal: Calibration, pts, correction) -> np.ndarray:
    """``d v_i / d (delta, t, ax, ay)`` (V, 3, 8), central differences."""
    G = np.empty((len(pts), 3, 8))
    for j in range(8):
        h = 1e-5 if j < 3 else (1e-3 if j < 6 else 1e-6)
        s = np.zeros(8)
        s[j] = h
        plus = Calibration(*apply_step(cal.rotation, cal.translation, cal.scale, s))
        minus = Calibration(*apply_step(cal.rotation, cal.translation, cal.scale, -s))
        G[:, :, j] = (residuals(plus, pts, correction) - residuals(minus, pts, correction)) / (2 * h)
    return G


def speed_pattern(cal: Calibration, pts, correction, eps: float = 1e-3) -> np.ndarray:
    """``d v_i / d k`` (V, 3) of a relative change ``k`` of the validation medium's speed."""
    if correction.method == "none":
        return np.zeros((len(pts), 3))
    hi = residuals(cal, pts, replace(correction, ratio=correction.ratio * (1 + eps)))
    lo = residuals(cal, pts, replace(correction, ratio=correction.ratio * (1 - eps)))
    return (hi - lo) / (2 * eps)


def statistic(v, dk, bound: float = SPEED_TOLERANCE):
    """Mean length of ``v - k dk`` (..., V, 3) with the least-squares ``k`` clipped to +-``bound``;
    returns (statistic (...), k (...))."""
    den = float(np.sum(dk * dk))
    k = np.zeros(v.shape[:-2]) if den == 0 else np.clip(np.einsum("...vi,vi->...", v, dk) / den, -bound, bound)
    return np.linalg.norm(v - k[..., None, None] * dk, axis=-1).mean(axis=-1), k


def null_draws(pts, cal: Calibration, G, cov, *, tracking_noise_mm: float, point_noise_mm: float = POINT_NOISE_MM,
               n: int = DRAWS, seed: int = SEED) -> np.ndarray:
    """Draws (n, V, 3) of ``v`` under the stated uncertainty (module docstring)."""
    rng = np.random.default_rng(seed)
    R = pts.station_from_marker[:, :3, :3] @ cal.rotation  # scan-plane axes per point, station frame
    B, nrm = R[:, :, :2], R[:, :, 2]
    frame = np.unique(pts.frame, return_inverse=True)[1]
    w, U = np.linalg.eigh(0.5 * (np.asarray(cov, float) + np.asarray(cov, float).T))
    L = U * np.sqrt(np.clip(w, 0, None))
    d = rng.normal(size=(n, 8)) @ L.T
    v = np.einsum("vij,nj->nvi", G, d)
    f = tracking_noise_mm * rng.normal(size=(n, frame.max() + 1, 2))
    v += np.einsum("vij,nvj->nvi", B, f[:, frame])
    p = tracking_noise_mm * rng.normal(size=(n, 3))
    v += p[:, None, :] - nrm[None] * np.einsum("vi,ni->nv", nrm, p)[..., None]
    v += np.einsum("vij,nvj->nvi", B, point_noise_mm * rng.normal(size=(n, len(pts), 2)))
    return v


def number_shifts(out, pts, correction, basis: dict | None, sens: dict | None, phantom_translation) -> dict:
    """Per number of the accuracy basis, the shift (V, 3) of ``v`` that an error of one unit of its
    perturbation (1 %, 1 mm, 1 deg) makes: the calibration's response, and for the probe's and
    every board's scale the validation frames' own poses (and the wire phantom's) scaled too."""
    cal = out.calibration
    G = residual_jacobian(cal, pts, correction)
    v0 = residuals(cal, pts, correction)
    entries = {e["number"]: e for e in list((sens or {}).get("numbers", [])) + [(sens or {}).get("every_board") or {}]
               if e}
    out_shifts = {}
    for rec in (basis or {}).get("numbers", []):
        e = entries.get(rec["number"])
        if e is None:
            continue
        shift = G @ np.asarray(e["response"], float)
        if rec["kind"] in ("probe_square", "every_board"):
            T = pts.station_from_marker.copy()
            T[:, :3, 3] *= 1.01
            wp = pts.wire_point + (0.01 * np.asarray(phantom_translation, float) if rec["kind"] == "every_board" else 0.0)
            shift = shift + residuals(cal, pts, correction, poses=T, wire_point=wp) - v0
        out_shifts[rec["number"]] = shift
    return out_shifts


def _explanations(v, shifts: dict, dk, null_stat: float) -> list:
    """Per number, the error (in its unit) whose shift best fits the residuals ``v`` (V, 3), with
    the test statistic left once it is removed: those that bring it to the null's level first."""
    out = []
    for number, s in shifts.items():
        den = float(np.sum(s * s))
        if den == 0:
            continue
        err = float(np.sum(s * v) / den)
        left = float(statistic(v - err * s, dk)[0])
        out.append({"number": number, "error": err, "statistic_left_mm": left, "explains": bool(left <= null_stat)})
    return sorted(out, key=lambda e: e["statistic_left_mm"])


def check_validation(out, pts, correction, *, basis: dict | None = None, sens: dict | None = None,
                     phantom_translation=None, tracking_noise_mm: float = TRACKING_NOISE_MM,
                     alpha: float = ALPHA) -> dict:
    """The validation frames' PRA under this calibration against what its uncertainty predicts.

    Parameters
    ----------
    out : CalibrationOutcome
        With its misfit-aware ``uncertainty`` (``cov_local``; else the noise-only covariance).
    pts : planecal.study.evaluate.ValidationPoints
        The matched wire points of the tracked validation frames.
    correction : SoundSpeedCorrection
        :func:`medium_correction`.
    basis, sens : dict, optional
        The accuracy basis and the sensitivity: the power of the test for each number.
    phantom_translation : (3,), optional
        The wire phantom's tracked translation (station frame): every board's scale moves it.

    Returns
    -------
    dict
        ``made`` (False with ``why`` when there are too few points), ``n_points``, ``n_frames``,
        ``pra_mm`` (mean), ``pra_rms_mm``, ``predicted_pra_mm`` (mean PRA of the null draws) and
        ``predicted_pra_p95_mm``, ``statistic_mm`` (the mean PRA after the best validation-medium
        speed within +-``speed_tolerance``), ``critical_mm`` (its null quantile 1 - ``alpha``),
        ``p_value``, ``speed_fit`` (the relative speed change fitted, clipped), ``consistent``,
        ``power`` ({number: probability the test catches an error of its tolerance}),
        ``explained_by`` (inconsistent only: :func:`_explanations`), ``noise`` (the model's
        budgets) and ``method``.
    """
    rec = {"method": "mean PRA of the wire points under this calibration (medium-corrected) against seeded draws of "
                     "the calibration's misfit-aware uncertainty, the tracking and the point noise; tested after the "
                     f"best validation-medium speed within +-{100 * SPEED_TOLERANCE:g} %",
           "alpha": alpha, "noise": {"tracking_mm": tracking_noise_mm, "point_mm": POINT_NOISE_MM,
                                     "speed_tolerance": SPEED_TOLERANCE, "draws": DRAWS, "seed": SEED},
           "correction": {"method": correction.method, "ratio": float(correction.ratio)}}
    n_frames = len(set(np.asarray(pts.frame).tolist()))
    if len(pts) < MIN_POINTS or n_frames < 2:
        return {**rec, "made": False, "n_points": len(pts), "n_frames": n_frames,
                "why": f"{len(pts)} matched wire points in {n_frames} validation frames (at least {MIN_POINTS} in 2 needed)"}
    cal = out.calibration
    u = out.uncertainty or {}
    cov = np.asarray(u["cov_local"], float) if u.get("cov_local") is not None else np.asarray(out.covariance, float)
    v = residuals(cal, pts, correction)
    G = residual_jacobian(cal, pts, correction)
    dk = speed_pattern(cal, pts, correction)
    null = null_draws(pts, cal, G, cov, tracking_noise_mm=tracking_noise_mm)
    plain = np.linalg.norm(null, axis=-1).mean(axis=-1)
    stat_null, _ = statistic(null, dk)
    crit = float(np.quantile(stat_null, 1 - alpha))
    stat, k = statistic(v, dk)
    lengths = np.linalg.norm(v, axis=1)
    consistent = bool(stat <= crit)
    rec.update(made=True, n_points=len(pts), n_frames=n_frames, pra_mm=float(lengths.mean()),
               pra_rms_mm=float(np.sqrt(np.mean(lengths ** 2))), predicted_pra_mm=float(plain.mean()),
               predicted_pra_p95_mm=float(np.quantile(plain, 0.95)), statistic_mm=float(stat), critical_mm=crit,
               p_value=float((np.sum(stat_null >= stat) + 1) / (len(stat_null) + 1)), speed_fit=float(-k),
               consistent=consistent)
    shifts = number_shifts(out, pts, correction, basis, sens, np.zeros(3) if phantom_translation is None else phantom_translation)
    power = {}
    for r in (basis or {}).get("numbers", []):
        s = shifts.get(r["number"])
        if s is None:
            continue
        p = [float(np.mean(statistic(null + sign * r["tolerance"] * s, dk)[0] > crit)) for sign in (1, -1)]
        power[r["number"]] = min(p)
    rec["power"] = power
    if not consistent:  # the declared numbers, and the ratio of the declared speeds beyond its tolerance
        cand = {**shifts, SPEED_RATIO: -0.01 * dk}
        rec["explained_by"] = _explanations(v, cand, dk, float(np.quantile(stat_null, 0.5)))
    return rec


def validation_line(rec: dict | None) -> str | None:
    """One line for a person: the PRA, the prediction, the verdict."""
    if not rec:
        return None
    if not rec.get("made"):
        return f"validation (wire phantom): not tested ({rec.get('why')})"
    return (f"validation (wire phantom): PRA {rec['pra_mm']:.2f} mm (mean over {rec['n_points']} wire points in "
            f"{rec['n_frames']} frames; RMS {rec['pra_rms_mm']:.2f}); the stated uncertainty with the tracking and "
            f"detection noise predicts {rec['predicted_pra_mm']:.2f} mm (95 % of sessions below "
            f"{rec['predicted_pra_p95_mm']:.2f}); tested with the validation medium's speed fitted within "
            f"+-{100 * rec['noise']['speed_tolerance']:g} % ({100 * rec['speed_fit']:+.2f} %): {rec['statistic_mm']:.2f} mm "
            f"against {rec['critical_mm']:.2f} (p = {rec['p_value']:.2g}): "
            + ("consistent" if rec["consistent"] else "INCONSISTENT"))


def inconsistency_text(rec: dict, units: dict, own: str = "the wire phantom's marker square and its wires") -> str:
    """The inconsistency a failed validation names: the evidence and the numbers it implicates
    (``own``: the wire phantom's own numbers, which only the validation uses)."""
    expl = [e for e in rec.get("explained_by", []) if e["explains"]] or rec.get("explained_by", [])[:2]
    units = {**units, SPEED_RATIO: "%"}
    names = "; ".join(f"{e['number']} off by {e['error']:+.2g} {units.get(e['number'], '')}".rstrip() for e in expl)
    return (f"validation: the wire phantom's PRA is {rec['pra_mm']:.2f} mm where this calibration's stated uncertainty "
            f"predicts {rec['predicted_pra_mm']:.2f} mm ({rec['statistic_mm']:.2f} against {rec['critical_mm']:.2f} mm "
            f"with the validation medium's speed fitted, p = {rec['p_value']:.2g}): an error every frame shares, which the "
            "plane data could not see" + (f"; it fits {names}" if names else "")
            + f"; or the wire phantom's own numbers ({own}, speed_of_sound_m_s.validation_medium)")
