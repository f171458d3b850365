"""The declared numbers checked against the data: sensitivity, consistency, their warnings.

:func:`check_declared` runs, on a refined known-plane calibration, the sensitivity to every
declared number (:mod:`planecal.trust.sensitivity`), the free-plane consistency test
(:mod:`planecal.trust.consistency`) and the speed-of-sound check below, and words what they
find. It is run for the all-frame calibration (``planecal calibrate`` and the pipeline's
``calibrate_all``), not for the trials: the trial study's draws share the dataset's numbers.

Speed of sound: the calibration does not use the declared speeds (its scales are estimated),
but the estimated axial scale tests them with the nominal spacing: on a scanner that converts
time to range at ``c_scanner``, ``ay = nominal_ay * c_medium / c_scanner``. A mismatch of more
than :data:`SPEED_TOLERANCE` (2 %, 30 m/s in water; water from 15 to 25 degC spans 1466-1497
m/s) beyond 3 standard deviations is a warning about ``dataset.yaml`` (it matters for the
validation's speed-of-sound correction), not a reason to distrust the calibration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planecal.trust.consistency import board_equivalents, plane_consistency
from planecal.trust.declared import DeclaredGeometry
from planecal.trust.sensitivity import sensitivity

SPEED_TOLERANCE = 0.02


@dataclass(frozen=True)
class DeclaredCheck:
    """Outcome of :func:`check_declared`.

    Attributes
    ----------
    sensitivity : dict
        ``sensitivity`` of the calibration document.
    consistency : dict
        ``diagnostics.consistency``: ``planes`` (:func:`plane_consistency`) and ``speed_of_sound``.
    warnings : list of str
        Reasons not to be confident (a contradicted plane or board).
    notes : list of str
        Warnings that are not reasons (a declared speed the calibration does not use).
    """

    sensitivity: dict
    consistency: dict
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def contradicted(self) -> bool:
        return bool(self.consistency.get("planes", {}).get("contradicted"))


def _pm(x, s, unit, nd=1):
    return f"{x:.{nd}f} +- {s:.{nd}f} {unit}"


def plane_warning(entry: dict, move_mm: float | None) -> str:
    """The warning of a contradicted plane: the number, the data's estimate, the explanations."""
    off, so = entry["offset_mm"], entry["offset_std_mm"]
    side = "nearer to the probe" if entry["towards_probe"] else "further from the probe"
    parts = []
    if abs(off) > 2.576 * so:
        parts.append(f"{_pm(abs(off), so, 'mm')} {side} than dataset.yaml and the tracked phantom pose say "
                     "(at the scanned region)")
    if entry["tilt_deg"] > 2.576 * max(entry["tilt_std_deg"], 1e-9):
        parts.append(f"tilted {_pm(entry['tilt_deg'], entry['tilt_std_deg'], 'deg', 2)} from its declared normal")
    if not parts:
        parts.append(f"off by {off:.1f} +- {so:.1f} mm and tilted {entry['tilt_deg']:.2f} +- {entry['tilt_std_deg']:.2f} deg "
                     "(jointly significant)")
    text = f"declared geometry contradicted: the data put {entry['plane']} " + " and ".join(parts)
    text += f" (p = {entry['p_value']:.1g})"
    expl = []
    for e in entry.get("explained_by", []):
        rel = 100 * e["relative"]
        word = "smaller" if rel > 0 else "larger"
        board = e["number"].split(".")[1]
        expl.append(f"a {board} board printed {abs(rel):.1f} % {word} than declared (squares of {e['would_be']:.2f} mm, "
                    f"{e['number']}: {e['value']:g})")
    if expl and abs(off) > 2.576 * so:
        text += "; " + ", or ".join(expl) + ", or a wrong plane offset would do this"
    if move_mm is not None:
        text += f"; with the plane where the data put it, the calibration moves by {move_mm:.1f} mm"
    text += (". Measure the printed boards across their full width and the plane's pose relative to its marker, "
             "correct dataset.yaml and calibrate again: more frames will not help")
    return text


def power(cons: dict, sens: dict, decl: DeclaredGeometry) -> list:
    """Where the plane test's power ends, per tested plane: the smallest offset it catches at
    95 %, the board errors that give it, and how far such an unseen error moves the calibration."""
    moves = {e["number"]: e["moves_mm"]["rms"] for e in sens.get("numbers", [])}
    out = []
    for j, e in enumerate(cons.get("planes", [])):
        if e.get("detectable_offset_mm") is None:
            continue
        boards = []
        for b in board_equivalents(decl, e.get("board_levers_mm") or {}, e["detectable_offset_mm"]):
            rel = abs(b["relative"])
            boards.append({"number": b["number"], "relative": rel,
                           "moves_mm": rel / 0.01 * moves[b["number"]] if b["number"] in moves else None})
        out.append({"plane": e["plane"], "detectable_offset_mm": e["detectable_offset_mm"], "boards": boards})
    return out


def predicted_axial_scale(nominal_ay: float, scanner_speed: float, estimate_speed: float) -> float:
    """The axial scale (mm/px) the declared numbers predict for a calibration estimated for
    images at ``estimate_speed`` m/s: the nominal spacing is the scanner's at its own speed."""
    return float(nominal_ay) * float(estimate_speed) / float(scanner_speed)


def speed_consistency(cal, uncertainty: dict | None, covariance, decl: DeclaredGeometry,
                      estimate_speed: float | None = None) -> dict | None:
    """The declared speeds and nominal spacing against the estimated axial scale (module docstring).

    ``estimate_speed``: the speed of sound the calibration is for (the scanner's with the
    scan-geometry model; default the calibration medium's, the 8-DOF model)."""
    sp = decl.speeds_m_s or {}
    if decl.nominal_spacing_mm is None or not sp.get("scanner") or not sp.get("calibration_medium"):
        return None
    c_e = float(sp["calibration_medium"] if estimate_speed is None else estimate_speed)
    ay = float(cal.scale[1])
    std = None
    if uncertainty and "std" in uncertainty and "ay" in uncertainty["std"]:
        std = float(uncertainty["std"]["ay"])
    if std is None:
        std = float(np.sqrt(max(np.asarray(covariance)[7, 7], 0.0)))
    predicted = predicted_axial_scale(decl.nominal_spacing_mm[1], sp["scanner"], c_e)
    ratio = ay / predicted
    # the medium's speed that makes the axial scale the nominal one (the echoes were moved, or
    # displayed, with the declared calibration medium's speed)
    per_ay = sp["calibration_medium"] * sp["scanner"] / (c_e * decl.nominal_spacing_mm[1])
    implied = per_ay * ay
    off = abs(ratio - 1.0)
    contradicted = bool(off > SPEED_TOLERANCE and off > 3 * std / predicted)
    return {"ay_mm_per_px": ay, "ay_std_mm_per_px": std, "predicted_ay_mm_per_px": predicted, "ratio": ratio,
            "implied_calibration_medium_m_s": implied, "implied_std_m_s": per_ay * std,
            "declared_calibration_medium_m_s": sp["calibration_medium"], "tolerance": SPEED_TOLERANCE,
            "contradicted": contradicted}


def check_declared(cal, decl: DeclaredGeometry, frames, plane_ids, planes, points, image_size, *,
                   uncertainty: dict | None = None, covariance=None, goodness_of_fit: dict | None = None,
                   alpha: float = 0.01, estimate_speed: float | None = None) -> DeclaredCheck:
    """Sensitivity and consistency of a calibration's declared numbers.

    Parameters
    ----------
    cal : Calibration
        The refined calibration.
    decl : DeclaredGeometry
    frames, plane_ids : (K,) int; planes : (K, 4); points : list of K (k_i, 2)
        The inlier measurements (frame id, plane index, marker-frame plane, echo points).
    image_size : (w, h)
    uncertainty, covariance : optional
        The calibration's jackknife record and LM covariance (the speed check's std of ay).
    goodness_of_fit : dict, optional
        ``diagnostics.goodness_of_fit``: when it failed, or a plane is contradicted, the scales
        are no evidence about the speeds and the speed check is not judged.
    alpha : float
        Level of the plane test.
    estimate_speed : float, optional
        The speed of sound the calibration is for (:func:`speed_consistency`).
    """
    sens = sensitivity(cal, decl, frames, plane_ids, planes, points, image_size)
    cons = plane_consistency(cal, decl, frames, plane_ids, points, image_size, alpha=alpha)
    warnings, notes = [], []
    hit = sorted((e for e in cons["planes"] if e["contradicted"]), key=lambda e: e["p_value"])
    if hit:  # one warning: the most significant plane, and the others of the phantom with it
        text = plane_warning(hit[0], cons.get("calibration_move_mm"))
        if len(hit) > 1:
            also = ", ".join(f"{e['plane']} ({e['offset_mm']:+.1f} mm, {e['tilt_deg']:.2f} deg)" for e in hit[1:])
            text = text.replace("; a ", f"; so do {also}; a ", 1) if "; a " in text else text + f"; so do {also}"
        warnings.append(text)
    speed = speed_consistency(cal, uncertainty, covariance if covariance is not None else np.zeros((8, 8)), decl,
                              estimate_speed=estimate_speed)
    judged = (goodness_of_fit or {}).get("consistent") is not False and not cons["contradicted"]
    if speed is not None:
        speed["judged"] = judged
    if speed is not None and speed["contradicted"] and judged:
        notes.append(
            f"declared speed of sound contradicted: the axial scale {speed['ay_mm_per_px']:.5f} mm/px is "
            f"{speed['ratio']:.3f} x what ultrasound.nominal_spacing_mm and speed_of_sound_m_s predict "
            f"({speed['predicted_ay_mm_per_px']:.5f}): the data put the calibration medium at "
            f"{speed['implied_calibration_medium_m_s']:.0f} +- {speed['implied_std_m_s']:.0f} m/s, declared "
            f"{speed['declared_calibration_medium_m_s']:g} (or the nominal spacing or the scanner's speed is off). "
            "The calibration does not use the speeds (its scales are estimated); the validation's speed-of-sound "
            "correction does: check speed_of_sound_m_s")
    return DeclaredCheck(sens, {"planes": cons, "speed_of_sound": speed, "power": power(cons, sens, decl)}, warnings,
                         notes)
