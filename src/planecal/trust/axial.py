"""The axial scale as a check: the estimated ``ay`` against what the declared numbers predict.

A scanner converts echo time to range with its own speed of sound ``c_scanner``; a calibration
estimated for a medium of speed ``c`` therefore has the axial (row) scale
``ay = nominal_ay x c / c_scanner`` (:func:`predicted_axial_scale`). Only the row scale: a
frame grabber resamples the video lines horizontally, so ``ax`` is no evidence.

The estimate and the prediction disagree when

- the medium's speed is not the declared one (water between 15 and 25 degC: 1466-1497 m/s): no
  effect on the calibration, whose scales are estimated;
- the scanner's axial spacing is not the nominal one: no effect either;
- every board is printed at the same wrong scale (a printer's fit-to-page; the camera's
  intrinsics board included): the camera then sees the whole scene ``1 + e`` times too large,
  every tracked translation scales by ``1 + e``, the ratio of the boards is right, and the plane
  test (:mod:`planecal.trust.consistency`) cannot see it. The calibration comes out ``1 + e``
  times too large (translation and scales): ``ay`` is the one number that shows it.

:func:`axial_scale_check` flags a disagreement beyond the estimate's noise (3 std) and beyond
:data:`AXIAL_MARGIN`. The margin: on 7 simulated sessions with the right numbers (design seeds
8101-8103, 8601-8602 and 8101-8102 rendered at 1540 m/s) the ratio was 1.0015-1.0041 (std
0.05-0.13 %), also with the map affine (1540 m/s: 1.0034-1.0035): an echo-position bias of the
simulated scanner that grows with depth, not the speed-of-sound misfit of the 8-DOF model;
0.5 % of a common print scale moves a default-session calibration by ~1.15 mm, about the
1 mm tolerance. :func:`estimate_speed_m_s` is the one place that says which speed the estimated
calibration is for.
"""

from __future__ import annotations

import numpy as np

#: Relative disagreement of ``ay`` with its prediction below which it is not judged (module docstring).
AXIAL_MARGIN = 0.005
#: Standard deviations of the estimate the disagreement must exceed.
AXIAL_SIGMAS = 3.0


def estimate_speed_m_s(speeds: dict) -> float:
    """The speed of sound (m/s) the estimated calibration is for.

    ``speeds`` has ``scanner``, ``calibration_medium`` (and ``validation_medium``), and
    ``estimate`` when the calibration procedure knows its imaging model
    (:class:`planecal.imaging.model.ImagingModel.estimate_speed`: the scanner's own speed with the
    scan-geometry model); without it the calibration medium's (the 8-DOF model). The axial-scale
    prediction and the validation's medium correction both ask here.
    """
    return float(speeds.get("estimate") or speeds["calibration_medium"])


def predicted_axial_scale(nominal_ay: float, speed_m_s: float, scanner_m_s: float) -> float:
    """``ay`` (mm/px) of a calibration for a medium of ``speed_m_s`` on a scanner that displays
    ranges at ``scanner_m_s`` with the axial spacing ``nominal_ay`` (mm/px)."""
    return float(nominal_ay) * float(speed_m_s) / float(scanner_m_s)


def axial_scale_check(ay: float, ay_std: float, predicted: float, *, margin: float = AXIAL_MARGIN,
                      sigmas: float = AXIAL_SIGMAS) -> dict:
    """Do the estimated ``ay`` (with its std) and the ``predicted`` one disagree?

    Returns
    -------
    dict
        ``ay_mm_per_px``, ``ay_std_mm_per_px``, ``predicted_ay_mm_per_px``, ``ratio`` (estimate
        over prediction), ``relative`` (``ratio - 1``), ``relative_std``, ``margin``, ``sigmas``,
        ``disagrees`` (beyond ``sigmas`` std and beyond ``margin``).
    """
    ratio = float(ay) / float(predicted)
    rel_std = float(ay_std) / float(predicted)
    rel = ratio - 1.0
    return {"ay_mm_per_px": float(ay), "ay_std_mm_per_px": float(ay_std), "predicted_ay_mm_per_px": float(predicted),
            "ratio": ratio, "relative": rel, "relative_std": rel_std, "margin": margin, "sigmas": sigmas,
            "disagrees": bool(abs(rel) > margin and abs(rel) > sigmas * rel_std)}


def ay_std(uncertainty: dict | None, covariance) -> float:
    """The std of ``ay`` (mm/px): the jackknife's when computed, else the noise-only one."""
    if uncertainty and "std" in uncertainty and "ay" in uncertainty["std"]:
        return float(uncertainty["std"]["ay"])
    return float(np.sqrt(max(np.asarray(covariance, float)[7, 7], 0.0)))


def water_temperature_c(speed_m_s: float) -> float | None:
    """The temperature (degC, 0-60) of pure water with this speed of sound (Marczak 1997), None
    outside the 1402-1555 m/s water spans there."""
    c = np.polynomial.Polynomial([1402.385, 5.038813, -5.799136e-2, 3.287156e-4, -1.398845e-6, 2.787860e-9])
    if not c(0.0) <= speed_m_s <= c(60.0):
        return None
    lo, hi = 0.0, 60.0  # c(T) increases on [0, 74] degC
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if c(mid) < speed_m_s else (lo, mid)
    return 0.5 * (lo + hi)


def axial_reason(rec: dict, speeds: dict, move_per_percent_mm: float | None, *, camera: bool,
                 medium_move_per_percent_mm: float | None = None) -> str:
    """The one-line reason of a disagreement: the explanations, what each means for this
    calibration, and the measurement that decides."""
    rel = rec["relative"]
    c_d = float(speeds["calibration_medium"])
    implied = c_d * rec["ratio"]  # the declared medium's speed scales the axial scale, either model
    t_decl, t_impl = water_temperature_c(c_d), water_temperature_c(implied)
    water = (f" (in water: {t_impl:.0f} degC instead of {t_decl:.0f} degC)" if t_decl is not None and t_impl is not None
             else "")
    text = (f"axial scale off: the estimated ay {rec['ay_mm_per_px']:.5f} +- {rec['ay_std_mm_per_px']:.5f} mm/px is "
            f"{rec['ratio']:.4f} x the {rec['predicted_ay_mm_per_px']:.5f} that ultrasound.nominal_spacing_mm and "
            f"speed_of_sound_m_s predict (beyond {rec['sigmas']:g} std and the {100 * rec['margin']:.1f} % margin). "
            f"Explanations: the medium at {implied:.0f} m/s instead of the declared {c_d:g}{water}: "
            + (f"it moves the calibration exported for the imaging medium by {100 * abs(rel) * medium_move_per_percent_mm:.1f} mm"
               if medium_move_per_percent_mm is not None else "no effect on the calibration in that medium")
            + f"; the scanner's axial spacing {100 * abs(rel):.1f} % {'larger' if rel > 0 else 'smaller'} than nominal: "
            "no effect")
    if camera:
        move = "" if move_per_percent_mm is None else f": it moves this calibration by {100 * abs(rel) * move_per_percent_mm:.1f} mm"
        text += (f"; every board (the camera's intrinsics board included) printed {100 * abs(rel):.1f} % "
                 f"{'smaller' if rel > 0 else 'larger'} than its square_mm says{move}. Measure one square across a "
                 "board with calipers (and declare the boards measured: square_tolerance_mm), or the water's "
                 "temperature, to decide")
    else:
        text += ". Measure the water's temperature, or check the spacing, to decide"
    return text


def tracker_axial_line(cal, uncertainty: dict | None, covariance, ds, estimate_speed: float | None = None) -> str | None:
    """The axial scale against the prediction for a calibration without boards (a tracker, e.g.
    the plane-unknown path): information only, since only the speeds or the spacing, which the
    calibration does not use, can explain a disagreement there."""
    sos, nominal = ds.speed_of_sound, ds.ultrasound.nominal_spacing_mm
    if nominal is None:
        return None
    speeds = {"scanner": sos.scanner, "calibration_medium": sos.calibration_medium, "estimate": estimate_speed}
    rec = axial_scale_check(float(cal.scale[1]), ay_std(uncertainty, covariance),
                            predicted_axial_scale(float(nominal[1]), estimate_speed_m_s(speeds), sos.scanner))
    implied = float(sos.calibration_medium) * rec["ratio"]
    return (f"axial scale vs the declared speeds and nominal spacing (information): {rec['ratio']:.4f} x predicted "
            f"(the data put the medium at {implied:.0f} m/s, declared {sos.calibration_medium:g}): "
            + ("disagrees: the declared speed or ultrasound.nominal_spacing_mm is off (a tracker has no boards to scale "
               "the calibration); a wrong calibration-medium speed moves the calibration exported for another medium "
               "(measure the water's temperature), a wrong nominal spacing does not" if rec["disagrees"] else "agrees"))
