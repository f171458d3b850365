"""The declared numbers checked against the data: sensitivity, consistency, their warnings.

:func:`check_declared` runs, on a refined known-plane calibration, the sensitivity to every
declared number (:mod:`planecal.trust.sensitivity`), the free-plane consistency test
(:mod:`planecal.trust.consistency`) and the speed-of-sound check below, and words what they
find. It is run for the all-frame calibration (``planecal calibrate`` and the pipeline's
``calibrate_all``), not for the trials: the trial study's draws share the dataset's numbers.

The axial scale (:mod:`planecal.trust.axial`): the calibration does not use the declared speeds
(its scales are estimated), but the estimated ``ay`` tests them with the nominal spacing and,
with camera tracking, every board's common print scale, which nothing else sees. A disagreement
is a reason (not confident) while the boards' common scale is an open explanation; once every
board is declared measured tightly enough (or with a tracker, which has no boards) it is
information: the speeds or the spacing, which do not move the calibration.

What the accuracy rests on (:mod:`planecal.trust.basis`): each number's tolerance and cost, and
the reasons for the numbers no check could verify.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planecal.trust.axial import axial_reason, axial_scale_check, ay_std, estimate_speed_m_s, predicted_axial_scale
from planecal.trust.basis import accuracy_basis, basis_reasons
from planecal.trust.consistency import OFFSET_ALLOWANCE_MM, board_equivalents, plane_consistency
from planecal.trust.declared import DeclaredGeometry
from planecal.trust.options import TOLERANCE_MM
from planecal.trust.sensitivity import sensitivity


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
        Reasons not to be confident (a contradicted plane or board, the axial scale off while the
        boards' common scale may explain it, a number no check could verify).
    notes : list of str
        Warnings that are not reasons (the axial scale off where only the speeds or the spacing,
        which the calibration does not use, can explain it).
    basis : dict or None
        ``diagnostics.accuracy_basis`` (:func:`planecal.trust.basis.accuracy_basis`).
    """

    sensitivity: dict
    consistency: dict
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    basis: dict | None = None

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


def speed_consistency(cal, uncertainty: dict | None, covariance, decl: DeclaredGeometry) -> dict:
    """The estimated axial scale against the declared speeds and nominal spacing
    (:func:`planecal.trust.axial.axial_scale_check`), with the medium's speed the data imply;
    ``made: false`` and ``why`` without a nominal spacing or the speeds."""
    sp = decl.speeds_m_s or {}
    if decl.nominal_spacing_mm is None or not sp.get("scanner") or not sp.get("calibration_medium"):
        return {"made": False, "disagrees": False, "contradicted": False,
                "why": "no ultrasound.nominal_spacing_mm or speed_of_sound_m_s declared: the axial scale cannot be "
                       "compared with a prediction, so every board's common print scale is not checked"}
    nominal = float(decl.nominal_spacing_mm[1])
    rec = axial_scale_check(float(cal.scale[1]), ay_std(uncertainty, covariance),
                            predicted_axial_scale(nominal, estimate_speed_m_s(sp), sp["scanner"]))
    # the declared medium's speed scales the axial scale either way (the 8-DOF model's estimate is
    # displayed with it; the scan-geometry model moves the echoes with it): the data's speed is the
    # declared one times the ratio
    c_d = float(sp["calibration_medium"])
    rec.update(nominal_ay_mm_per_px=nominal, implied_calibration_medium_m_s=c_d * rec["ratio"],
               implied_std_m_s=c_d * rec["relative_std"], declared_calibration_medium_m_s=c_d,
               estimated_for_speed_m_s=estimate_speed_m_s(sp), tolerance=rec["margin"],
               contradicted=rec["disagrees"], made=True)
    return rec


def _boards_closed(decl: DeclaredGeometry, sens: dict, tolerance_mm: float) -> bool:
    """Whether every board's common print scale is excluded as an explanation: no boards
    (a tracker), or every board declared measured to a tolerance that costs at most ``tolerance_mm``."""
    every = sens.get("every_board")
    if not decl.camera or every is None:
        return True
    rel = [(t, v) for t, v in ((decl.probe_square_tolerance_mm, decl.probe_square_mm),
                               (decl.phantom_square_tolerance_mm, decl.phantom_square_mm)) if v is not None]
    if not all(t is not None for t, _ in rel):
        return False
    return 100 * max(t / v for t, v in rel) * every["moves_mm"]["rms"] <= tolerance_mm


def check_declared(cal, decl: DeclaredGeometry, frames, plane_ids, planes, points, image_size, *,
                   uncertainty: dict | None = None, covariance=None, goodness_of_fit: dict | None = None,
                   alpha: float = 0.01, tolerance_mm: float = TOLERANCE_MM, motion: dict | None = None,
                   medium: dict | None = None, offset_allowance_mm: float = OFFSET_ALLOWANCE_MM) -> DeclaredCheck:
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
    tolerance_mm : float
        The calibration's tolerance (``diagnostics.tolerance_mm``): what a number's error may cost.
    motion : dict, optional
        ``diagnostics.motion`` (the tilt spreads the remedies scale).
    offset_allowance_mm : float
        The plane test's offset allowance (:func:`planecal.trust.consistency.plane_consistency`).
    medium : dict, optional
        The sensitivity entry of the calibration medium's speed
        (:func:`planecal.estimation.medium_sensitivity.medium_sensitivity`): a number the exported
        calibration depends on, in the sensitivity and the accuracy basis.
    """
    sens = sensitivity(cal, decl, frames, plane_ids, planes, points, image_size)
    if medium is not None:  # the calibration medium's speed, which the exported calibration depends on
        sens["not_used"] = [e for e in sens.get("not_used", []) if e["number"] != medium["number"]]
        for e in sens["not_used"]:
            if e["number"] == "speed_of_sound_m_s.scanner":
                e["why"] = "the scanner's own setting, which formed the images: taken as exact"
        sens["numbers"] = sorted(sens.get("numbers", []) + [medium], key=lambda e: -e["moves_mm"]["rms"])
        sens["largest"] = sens["numbers"][0]["number"]
    cons = plane_consistency(cal, decl, frames, plane_ids, points, image_size, alpha=alpha,
                             offset_allowance_mm=offset_allowance_mm)
    warnings, notes = [], []
    hit = sorted((e for e in cons["planes"] if e["contradicted"]), key=lambda e: e["p_value"])
    if hit:  # one warning: the most significant plane, and the others of the phantom with it
        text = plane_warning(hit[0], cons.get("calibration_move_mm"))
        if len(hit) > 1:
            also = ", ".join(f"{e['plane']} ({e['offset_mm']:+.1f} mm, {e['tilt_deg']:.2f} deg)" for e in hit[1:])
            text = text.replace("; a ", f"; so do {also}; a ", 1) if "; a " in text else text + f"; so do {also}"
        warnings.append(text)
    speed = speed_consistency(cal, uncertainty, covariance if covariance is not None else np.zeros((8, 8)), decl)
    judged = (goodness_of_fit or {}).get("consistent") is not False and not cons["contradicted"]
    speed["judged"] = judged
    sp = decl.speeds_m_s or {}
    open_boards = not _boards_closed(decl, sens, tolerance_mm)
    if speed["disagrees"] and judged:
        every = sens.get("every_board")
        med = next((e for e in sens["numbers"] if e["kind"] == "medium_speed"), None)
        text = axial_reason(speed, sp, every["moves_mm"]["rms"] if every else None, camera=open_boards,
                            medium_move_per_percent_mm=med["moves_mm"]["rms"] if med else None)
        speed["boards_explain"] = open_boards
        (warnings if open_boards else notes).append(
            text if open_boards else text + " (information: the boards are excluded, so it is the speeds or the spacing)")
    consistency = {"planes": cons, "speed_of_sound": speed, "power": power(cons, sens, decl)}
    basis = accuracy_basis(sens, consistency, decl, tolerance_mm=tolerance_mm, motion=motion)
    warnings += basis_reasons(basis, consistency)
    return DeclaredCheck(sens, consistency, warnings, notes, basis)
