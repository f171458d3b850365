"""A calibration's verdict with its validation frames: the check of :mod:`planecal.trust.validation`
run on a dataset and folded into ``diagnostics``.

:func:`validate` is what ``planecal calibrate`` (and ``tools/verdict_sweep.py``) run after the
calibration when the dataset has a ``validation`` sequence: it reconstructs the wire crossings,
tests them (``diagnostics.validation``), and then

- inconsistent: the validation is a reason and an inconsistency (exit status 3), naming the
  numbers it implicates;
- consistent: a declared number the plane data could not check but the validation would have
  caught (probability >= 0.95) counts as verified (:mod:`planecal.trust.basis`), and its reason
  goes.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from planecal.trust.basis import accuracy_basis, basis_reasons
from planecal.trust.options import TRACKING_NOISE_MM
from planecal.trust.validation import check_validation, inconsistency_text, medium_correction


def apply_validation(out, rec: dict, decl=None, own: str | None = None):
    """``out`` (a CalibrationOutcome) with the validation record ``rec`` in its diagnostics and
    verdict (module docstring); ``decl`` (the DeclaredGeometry) re-judges the accuracy basis;
    ``own`` names the wire phantom's numbers in an inconsistency."""
    d = dict(out.diagnostics or {})
    d["validation"] = rec
    warnings, reasons = list(out.warnings), list(d.get("reasons", []))
    old = d.get("accuracy_basis")
    if old and decl is not None and rec.get("made") and rec["consistent"]:
        new = accuracy_basis(out.sensitivity, d.get("consistency"), decl, tolerance_mm=old["tolerance_mm"],
                             motion=d.get("motion"), validation=rec)
        gone, now = set(basis_reasons(old, d.get("consistency"))), basis_reasons(new, d.get("consistency"))
        warnings = [w for w in warnings if w not in gone] + now
        reasons = [r for r in reasons if r not in gone] + now
        d["accuracy_basis"] = new
    if rec.get("made") and not rec["consistent"]:
        units = {r["number"]: r["unit"] for r in (old or {}).get("numbers", [])}
        text = inconsistency_text(rec, units, *([own] if own else []))
        warnings.append(text)
        reasons.append(text)
        d["inconsistencies"] = [*d.get("inconsistencies", []), text]
        d["consistent"] = False
    d["warnings"], d["reasons"], d["confident"] = warnings, reasons, not reasons
    return replace(out, warnings=tuple(warnings), diagnostics=d)


def validate(out, ds, tracking, wires: dict, decl=None, *, options=None, tracking_noise_mm: float = TRACKING_NOISE_MM):
    """Run the validation of ``out`` on the dataset's validation frames and fold it in.

    Parameters
    ----------
    out : CalibrationOutcome
        The calibration (of a known-plane sequence, with its diagnostics).
    ds, tracking
        The dataset and its tracking (``tracking.validation``).
    wires : dict
        The wire detections (:func:`planecal.wires.driver.detect_wires_dataset`).
    decl : DeclaredGeometry, optional
        The sequence's declared numbers: the numbers the validation verifies.
    options : EvaluationOptions, optional
        The medium correction's method (default the schema's).

    Returns
    -------
    CalibrationOutcome
        ``out`` unchanged without validation frames, else with ``diagnostics.validation``.
    """
    from planecal.study.evaluate import validation_points

    if ds.validation is None or tracking.validation is None:
        return out
    correction = medium_correction(ds, options, None if getattr(out, "imaging", None) is None else out.imaging.estimate_speed)
    pts = validation_points(ds, tracking, wires, None, geometry=correction.geometry)
    T = np.asarray(tracking.phantoms[ds.validation.phantom].camera_from_phantom, float)
    rec = check_validation(out, pts, correction, basis=(out.diagnostics or {}).get("accuracy_basis"), sens=out.sensitivity,
                           phantom_translation=T[:3, 3], tracking_noise_mm=tracking_noise_mm)
    ph = ds.phantoms[ds.validation.phantom]
    own = ", ".join(([f"markers.{ph.marker}.square_mm"] if ph.marker else []) + [f"phantoms.{ph.name}.wires"])
    return apply_validation(out, rec, decl, own)
