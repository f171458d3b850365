"""What a calibration's accuracy rests on: each declared number, how well it is known, what that costs.

``confident`` means verified, not merely not contradicted. Every declared number the calibration
depends on (:mod:`planecal.trust.sensitivity`: each board's square, each plane's offset ``d`` and
normal, and every board's common print scale) has a tolerance: the one declared with it
(``square_tolerance_mm``, ``plane_tolerance``: docs/dataset_format.md), else its plausible error
(:data:`PLAUSIBLE`). An error of that size moves the calibration by sensitivity x tolerance, its
**cost**. The number is sound when

- its cost is within the calibration's tolerance (``diagnostics.tolerance_mm``, 1 mm), or
- a check of the data would have caught an error of that size with probability >= 95 %: the
  plane test (:mod:`planecal.trust.consistency`) for a board's square (through the plane offset it
  makes) and a plane's normal (its tilt test), the axial scale (:mod:`planecal.trust.axial`) for
  every board's common scale, the wire-phantom validation (:mod:`planecal.trust.validation`) for
  any of them.

Otherwise the calibration is not confident, and the reason says which number this motion cannot
check, how far its plausible error would move the calibration unseen, and the remedy (measure it
and declare it with its tolerance, or tilt the probe further).

Plausible errors (:data:`PLAUSIBLE`), where nothing better is declared:

- a printed board's square: 1 % (printers scale by 1-3 % when fitting to the page; A4 against
  Letter is 3 %). The same 1 % for every board together (one printer, one setting);
- a plane's offset ``d``: 0.5 mm. A board glued onto the plate it marks lies ~0.1-0.3 mm above
  the plate's surface (paper and glue; ~0.5 mm laminated); a mount off the plane is measured
  with a ruler to ~0.5 mm. The user measures ``d`` as the step from the board's face to the
  plane along its normal (calipers' depth rod, or a ruler on a straight edge);
- a plane's normal: 0.5 deg. A board glued flat on a flat plate shares its normal to ~0.1 deg
  (paper cockle); a board on a bracket is set square to the plane with an engineer's square or
  a spirit level to ~0.5 deg. The user measures it as the height difference of the plane under
  two points of the board's edge (calipers on a surface plate) over their distance;
- the calibration medium's speed of sound: 0.6 % (water taken at 20 degC, 1482 m/s, when it is
  17-23 degC: 1473-1491 m/s). It moves the calibration exported for the imaging medium
  (:mod:`planecal.estimation.medium_sensitivity`); the axial scale checks it. The user measures
  the water's temperature and declares its speed (Marczak 1997: 1482 m/s at 20 degC, about
  +3 m/s per degC).
"""

from __future__ import annotations

import math

from planecal.trust.consistency import OFFSET_ALLOWANCE_MM, detectable_tilt_deg

#: Plausible errors of a number that is not declared as measured (module docstring): relative for
#: a square, mm for an offset, deg for a normal.
PLAUSIBLE = {"square": 0.01, "offset_mm": 0.5, "normal_deg": 0.5, "medium_speed": 0.006}
#: The probability with which a check must catch an error of the tolerance for it to count.
REQUIRED_POWER = 0.95

def _tolerance(entry: dict, decl) -> tuple[float, bool]:
    """(tolerance in the unit of the entry's ``perturbation``, declared as measured?)."""
    kind = entry["kind"]
    if kind == "medium_speed":
        return 100 * PLAUSIBLE["medium_speed"], False
    if kind in ("probe_square", "phantom_square"):
        tol = decl.probe_square_tolerance_mm if kind == "probe_square" else decl.phantom_square_tolerance_mm
        value = decl.probe_square_mm if kind == "probe_square" else decl.phantom_square_mm
        return (100 * tol / value, True) if tol is not None else (100 * PLAUSIBLE["square"], False)
    if kind == "every_board":  # measured only when every board of this calibration is
        boards = [(t, v) for t, v in ((decl.probe_square_tolerance_mm, decl.probe_square_mm),
                                      (decl.phantom_square_tolerance_mm, decl.phantom_square_mm)) if v is not None]
        if boards and all(t is not None for t, _ in boards):
            return 100 * max(t / v for t, v in boards), True
        return 100 * PLAUSIBLE["square"], False
    i = int(entry["number"].split("[")[1].split("]")[0])
    tol = None if decl.plane_tolerances is None else decl.plane_tolerances[i][0 if kind == "plane_offset" else 1]
    if tol is not None:
        return float(tol), True
    return (PLAUSIBLE["offset_mm"] if kind == "plane_offset" else PLAUSIBLE["normal_deg"]), False


def _unit(kind: str) -> str:
    return {"plane_offset": "mm", "plane_tilt": "deg"}.get(kind, "%")


def _plane_of(number: str) -> str:
    return number.rsplit(" ", 1)[0]


def _data_check(entry: dict, cons: dict | None, axial: dict | None) -> tuple[float | None, str | None, dict]:
    """(the smallest error of this number a check of the data catches at 95 %, in the entry's unit,
    the check's name, details for the remedy)."""
    kind, pl = entry["kind"], (cons or {}).get("planes") or {}
    if kind in ("probe_square", "phantom_square"):
        best, extra = None, {}
        for p in (pl.get("planes") or []):
            lever = (p.get("board_levers_mm") or {}).get(entry["number"])
            if lever is None or p.get("detectable_offset_mm") is None or p.get("p_value") is None or lever == 0:
                continue
            pct = p["detectable_offset_mm"] / abs(0.01 * lever)
            if best is None or pct < best:
                best, extra = pct, {"detectable_offset_mm": p["detectable_offset_mm"], "lever_mm_per_percent": abs(0.01 * lever),
                                    "allowance_mm": (pl.get("allowance") or {}).get("offset_mm", OFFSET_ALLOWANCE_MM)}
        return best, (None if best is None else "the plane test"), extra
    if kind == "plane_tilt":
        best = None
        for p in (pl.get("planes") or []):
            if p["plane"] == _plane_of(entry["number"]) and p.get("p_value") is not None:
                best = detectable_tilt_deg(p, entry["worst_tilt_direction"], pl.get("alpha", 0.01), REQUIRED_POWER)
        return best, (None if best is None else "the plane test"), {}
    if kind == "plane_offset":
        for p in (pl.get("planes") or []):
            if p["plane"] == _plane_of(entry["number"]) and p.get("p_value") is not None:
                return p["detectable_offset_mm"], "the plane test", {}
        return None, None, {}
    if kind in ("every_board", "medium_speed") and axial and axial.get("made") and not axial.get("judged", True):
        return None, "not judged", {}
    if kind in ("every_board", "medium_speed") and axial and axial.get("made"):
        z = 1.6448536269514722  # the one-sided 95 % normal quantile
        s = axial["relative_std"]
        return 100 * (max(axial["margin"], axial["sigmas"] * s) + z * s), "the axial scale", {}
    return None, None, {}


def _tilt_factor(detail: dict, tol_pct: float) -> float | None:
    """How much further the probe must tilt for the plane test to catch a board error of
    ``tol_pct`` (the offset's std falls as 1/tilt^2: docs/trust.md), None if tilting cannot."""
    d, lever = detail.get("detectable_offset_mm"), detail.get("lever_mm_per_percent")
    if d is None or lever is None:
        return None
    allowance = detail.get("allowance_mm", OFFSET_ALLOWANCE_MM)
    need = lever * tol_pct
    if need <= allowance:
        return None
    return math.sqrt((d - allowance) / (need - allowance))


def _what(entry: dict, decl) -> str:
    kind, number = entry["kind"], entry["number"]
    if kind == "probe_square":
        return f"the probe board's printed scale ({number})"
    if kind == "phantom_square":
        return f"the {decl.phantom} board's printed scale ({number})"
    if kind == "every_board":
        return "every board's common print scale (markers.*.square_mm together)"
    if kind == "medium_speed":
        return "the calibration medium's speed of sound (speed_of_sound_m_s.calibration_medium)"
    if kind == "plane_offset":
        return f"the offset of {_plane_of(number)} (its d)"
    return f"the normal of {_plane_of(number)}"


def _remedy(entry: dict, decl, tol: float, measured: bool, detail: dict, motion: dict | None, tolerance_mm: float) -> str:
    kind = entry["kind"]
    per = entry["moves_mm"]["rms"]
    good = tolerance_mm / per  # the tolerance (entry's unit) whose cost is the calibration's tolerance
    if kind in ("probe_square", "phantom_square", "every_board"):
        value = decl.probe_square_mm if kind == "probe_square" else decl.phantom_square_mm
        across = decl.probe_squares_across if kind == "probe_square" else decl.phantom_squares_across
        if kind == "every_board":
            what = "measure one square across a board with calipers and declare every board measured (square_tolerance_mm)"
        else:
            need = "" if value is None else f" to +-{value * good / 100:.3f} mm"
            what = (f"measure the squares across the board ({across or 'all its'} squares) with calipers and declare the "
                    f"measured value with its tolerance (square_tolerance_mm{need})")
        f = _tilt_factor(detail, tol)
        spreads = (motion or {}).get("spread_deg")
        if f is not None and spreads:
            now = [math.sqrt(3) * s for s in spreads[:2]]
            what += (f", or tilt the probe about {f:.1f} x as far (about +-{now[0] * f:.0f} and +-{now[1] * f:.0f} deg instead "
                     f"of +-{now[0]:.0f} and +-{now[1]:.0f} about the two axes parallel to the plane)")
        elif kind != "every_board":
            what += ", or tilt the probe further"
        return what
    if kind == "medium_speed":
        return ("measure the water's temperature and declare its speed (1482 m/s at 20 degC, about +3 m/s per degC), "
                "or calibrate with the nominal spacing declared so that the axial scale checks it")
    key = "offset_mm" if kind == "plane_offset" else "normal_deg"
    how = ("the step from the board's face to the plane along its normal" if kind == "plane_offset"
           else "the plane's tilt relative to its marker")
    return (f"measure {how} and declare it (plane_tolerance: {{{key}: {good:.2g}}} or better)"
            + (", or tilt the probe further" if kind == "plane_tilt" else ""))


def accuracy_basis(sens: dict | None, cons: dict | None, decl, *, tolerance_mm: float, motion: dict | None = None,
                   validation: dict | None = None) -> dict | None:
    """Each declared number with its tolerance, what that costs, and whether it is sound.

    Parameters
    ----------
    sens : dict
        The calibration's ``sensitivity`` (:func:`planecal.trust.sensitivity.sensitivity`).
    cons : dict
        ``diagnostics.consistency`` (``planes``, ``speed_of_sound``: the axial-scale record).
    decl : planecal.trust.declared.DeclaredGeometry
    tolerance_mm : float
        The calibration's tolerance (``diagnostics.tolerance_mm``).
    motion : dict, optional
        ``diagnostics.motion`` (the tilt spreads, for the remedy).
    validation : dict, optional
        ``diagnostics.validation`` (:func:`planecal.trust.validation.check_validation`): its
        ``power`` per number.

    Returns
    -------
    dict or None
        ``tolerance_mm``, ``numbers`` (per number: ``number``, ``kind``, ``value``, ``tolerance``
        and ``unit`` (``%`` of a square, mm, deg), ``declared_measured``, ``cost_mm`` (the
        calibration's move for an error of the tolerance, RMS over the image), ``detectable``
        (the smallest error of it a check catches at 95 %, same unit, or None) and
        ``checked_by``, ``status`` (``measured``: declared and cheap; ``within tolerance``: its
        plausible error is cheap; ``verified``: a check would catch it; ``unverified``; ``not judged``: the
        check that would have applies to a consistent calibration only),
        ``reason`` (unverified only)), ``reasons`` (the unverified numbers' one-line reasons).
        None without a sensitivity.
    """
    if not sens or not sens.get("numbers"):
        return None
    axial = (cons or {}).get("speed_of_sound")
    power = (validation or {}).get("power") or {}
    entries = list(sens["numbers"]) + ([sens["every_board"]] if sens.get("every_board") and decl.camera else [])
    out = []
    for e in entries:
        tol, measured = _tolerance(e, decl)
        per = e["moves_mm"]["rms"]  # per unit of the entry's perturbation (1 %, 1 mm, 1 deg)
        cost = per * tol
        det, check, detail = _data_check(e, cons, axial)
        rec = {"number": e["number"], "kind": e["kind"], "value": e["value"], "tolerance": tol, "unit": _unit(e["kind"]),
               "declared_measured": measured, "cost_mm": cost, "detectable": det, "checked_by": check, "reason": None}
        vp = power.get(e["number"])
        if cost <= tolerance_mm:
            rec["status"] = "measured" if measured else "within tolerance"
        elif det is not None and det <= tol:
            rec["status"] = "verified"
        elif vp is not None and vp >= REQUIRED_POWER:
            rec.update(status="verified", checked_by="the validation", validation_power=vp)
        elif check == "not judged":  # the fit or a plane is inconsistent: the scales are no evidence
            rec.update(status="not judged", checked_by=None)
        else:
            rec["status"] = "unverified"
            size = f"{tol:.2g} {rec['unit']}"
            said = f"declared to +-{size}" if measured else f"a {size} error"
            caught = (f" ({check} catches {det:.2g} {rec['unit']} at 95 %)" if det is not None else
                      " (no check of the data could be made)")
            lead = (f"this motion cannot check {_what(e, decl)}: {said} would move the calibration {cost:.1f} mm unseen"
                    f"{caught}")
            if vp is not None:
                lead += f"; nor can the validation (it catches that with probability {vp:.2f})"
            rec["reason"] = f"{lead}; {_remedy(e, decl, tol, measured, detail, motion, tolerance_mm)}"
        out.append(rec)
    return {"tolerance_mm": tolerance_mm, "numbers": out,
            "reasons": [r["reason"] for r in out if r["status"] == "unverified"],
            "method": "per declared number: cost = sensitivity x tolerance (declared, else plausible: "
                      f"{PLAUSIBLE}); sound when the cost is within tolerance_mm or a check of the data "
                      f"catches an error of the tolerance with probability >= {REQUIRED_POWER}"}


def basis_reasons(basis: dict | None, consistency: dict | None) -> list:
    """The reasons against ``confident`` of the accuracy basis: its unverified numbers', except
    every board's common scale when the axial scale already names it (a disagreement it explains)."""
    ax = (consistency or {}).get("speed_of_sound") or {}
    said = bool(ax.get("boards_explain") and ax.get("disagrees") and ax.get("judged"))
    return [r["reason"] for r in (basis or {}).get("numbers", []) if r["reason"] and not (said and r["kind"] == "every_board")]
