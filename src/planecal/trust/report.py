"""The diagnostics of a dataset's calibrations as a Markdown report section, and as text lines.

:func:`verdict_lines` words the verdict of one calibration (inconsistent, not confident,
confident) for the top of the report and for ``planecal calibrate``'s summary;
:func:`sensitivity_lines` and :func:`consistency_lines` the checks of the declared numbers,
:func:`basis_lines` what the accuracy rests on, :func:`validation_lines` the wire phantom's PRA.
"""

from __future__ import annotations

from planecal.trust.verdict import EXIT_INCONSISTENT


def verdict_line(name: str, dg: dict) -> str:
    """One line: the sequence's verdict, what to do."""
    if dg.get("consistent") is False:
        why = "; ".join(dg.get("inconsistencies") or [])
        return (f"**{name}: INCONSISTENT** ({why}): the calibration was written for inspection only; "
                f"`planecal calibrate` exits with status {EXIT_INCONSISTENT} on it. Do not use it: read the warnings, "
                "correct dataset.yaml or the acquisition and calibrate again")
    if dg.get("confident") is False:
        return f"**{name}: not confident**: {len(dg.get('reasons') or [])} reason(s), see the warnings below"
    if dg.get("confident"):
        return f"**{name}: confident**: no check failed"
    return f"**{name}**: no verdict recorded"


def sensitivity_lines(sens: dict | None, bullet: str = "- ") -> list[str]:
    """The sensitivity to each declared number, largest first, with the advice."""
    if not sens or not sens.get("numbers"):
        return []
    parts = [f"{e['number']} {e['perturbation']}: {e['moves_mm']['rms']:.2g} mm" for e in sens["numbers"]]
    lines = [f"{bullet}sensitivity to the declared numbers (mapped points moved, RMS over the image, for the stated "
             f"error; not in the uncertainty above): " + "; ".join(parts)]
    if sens.get("not_used"):
        lines.append(f"{bullet}not used by the calibration: " + ", ".join(e["number"] for e in sens["not_used"]))
    if sens.get("advice"):
        lines.append(f"{bullet}largest: {sens['advice']}")
    return lines


def consistency_lines(cons: dict | None, bullet: str = "- ") -> list[str]:
    """What the data say about the declared planes (and speeds), one line each."""
    if not cons:
        return []
    lines = []
    pl = cons.get("planes") or {}
    if pl and not pl.get("determined"):
        lines.append(f"{bullet}declared planes vs the data: not tested ({pl.get('reason', 'not determined')})")
    for e in pl.get("planes", []):
        side = "towards" if e["towards_probe"] else "away from"
        verdict = "CONTRADICTED" if e["contradicted"] else "consistent"
        p = "n/a" if e.get("p_value") is None else f"{e['p_value']:.2g}"
        lines.append(f"{bullet}declared vs the data: {e['plane']}: offset {abs(e['offset_mm']):.2f} +- "
                     f"{e['offset_std_mm']:.2f} mm {side} the probe, tilt {e['tilt_deg']:.2f} +- {e['tilt_std_deg']:.2f} deg "
                     f"({e['n_frames']} frames; p = {p}): {verdict}")
    for pw in cons.get("power") or []:
        b = "; ".join(f"{x['number']} {100 * x['relative']:.1f} %"
                      + ("" if x["moves_mm"] is None else f" (moving the calibration {x['moves_mm']:.1f} mm)")
                      for x in pw["boards"])
        lines.append(f"{bullet}power of that test: it catches a plane offset of {pw['detectable_offset_mm']:.1f} mm with "
                     "95 % probability" + (f", i.e. board errors of {b}; smaller ones go unseen" if b else ""))
    sp = cons.get("speed_of_sound")
    if sp and not sp.get("made", True):
        lines.append(f"{bullet}axial scale vs the declared speeds and nominal spacing: the check could not be made ({sp['why']})")
    elif sp:
        verdict = ("not judged (the fit or a plane is inconsistent)" if sp.get("judged") is False else
                   "DISAGREES" if sp.get("disagrees") else "agrees")
        lines.append(f"{bullet}axial scale vs the declared speeds and nominal spacing: {sp['ratio']:.4f} x predicted "
                     f"(the data put the calibration medium at {sp['implied_calibration_medium_m_s']:.0f} +- "
                     f"{sp['implied_std_m_s']:.0f} m/s, declared {sp['declared_calibration_medium_m_s']:g}; margin "
                     f"{100 * sp.get('margin', 0.0):.1f} %): {verdict}")
    return lines


def basis_lines(basis: dict | None, bullet: str = "- ") -> list[str]:
    """What the calibration's accuracy rests on: each declared number, its tolerance, its cost."""
    if not basis:
        return []
    lines = [f"{bullet}what the accuracy rests on (each declared number: the tolerance it is known to, what an error of "
             f"that size would move the calibration, and what checks it; tolerance {basis['tolerance_mm']:g} mm):"]
    for r in basis["numbers"]:
        value = "" if r["value"] is None else (f" {r['value']:g}" if isinstance(r["value"], (int, float)) else
                                               " [" + ", ".join(f"{x:.4g}" for x in r["value"]) + "]")
        tol = f"+-{r['tolerance']:.2g} {r['unit']}" + (" declared measured" if r["declared_measured"] else " plausible, not measured")
        how = {"measured": "taken as declared", "within tolerance": "within the tolerance, not checked",
               "verified": f"verified: {r['checked_by']} catches it"
                           + (f" ({r['detectable']:.2g} {r['unit']} at 95 %)" if r["checked_by"] != "the validation" and
                              r["detectable"] is not None else f" (probability {r.get('validation_power', 0):.2f})"),
               "unverified": "NOT VERIFIED" + (f": {r['checked_by']} catches only {r['detectable']:.2g} {r['unit']}"
                                               if r["detectable"] is not None else ": no check could be made"),
               "not judged": "not judged (the fit or a plane is inconsistent)"}[r["status"]]
        lines.append(f"{bullet}  {r['number']}{value}: {tol}, costs {r['cost_mm']:.2f} mm; {how}")
    return lines


def validation_lines(rec: dict | None, bullet: str = "- ") -> list[str]:
    """The validation frames' PRA against the prediction (:mod:`planecal.trust.validation`)."""
    from planecal.trust.validation import validation_line

    line = validation_line(rec)
    return [] if line is None else [f"{bullet}{line}"]


def competing_line(rec: dict | None, bullet: str = "- ") -> list[str]:
    """The competing surface the physics resolved (information, not a warning)."""
    if rec and rec.get("found") and rec.get("resolved") and rec.get("note"):
        return [f"{bullet}competing surface (information): {rec['note']}"]
    return []


def medium_lines(doc: dict, bullet: str = "- ") -> list[str]:
    """Which medium and depth the exported matrix is for, from a document's ``media`` (none without)."""
    m = (doc.get("media") or {}).get("imaging_medium")
    if not m:
        return []
    im = doc.get("imaging_model") or {}
    cal = (doc.get("media") or {}).get("calibration_medium") or {}
    depth = f" at {m['depth_mm']:g} mm depth" if m.get("depth_mm") else ""
    return [f"{bullet}the matrix written for PLUS and 3D Slicer is the calibration for images taken at "
            f"{m['speed_m_s']:g} m/s (the imaging medium){depth}; the calibration was made at "
            f"{cal.get('speed_m_s', float('nan')):g} m/s (the calibration medium, whose own matrix is "
            f"media.calibration_medium) and estimated for {im.get('estimated_for_speed_m_s', float('nan')):g} m/s "
            f"({im.get('kind', '?')} model)"]


def unknown_plane_lines(d: dict, bullet: str = "- ") -> list[str]:
    """What an unknown-plane calibration document adds (``method: unknown_plane``): the plane
    estimated with it, the weakest combination of the 11 parameters, the motion check, the
    dropped frames."""
    if d.get("method") != "unknown_plane" and (d.get("diagnostics") or {}).get("method") != "unknown_plane":
        return []
    dg, u = d.get("diagnostics") or {}, d.get("uncertainty") or {}
    lines = []
    pl = d.get("plane")
    if pl:
        jk = (f"; jackknife {pl['jackknife_std_d_mm']:.3g} mm, {pl['jackknife_std_normal_deg']:.3g} deg"
              if "jackknife_std_d_mm" in pl else "")
        lines.append(f"{bullet}plane (estimated with the calibration, in the tracker's reference frame): n = "
                     f"{[round(x, 5) for x in pl['normal']]}, d = {pl['d_mm']:.3f} mm (formal std {pl['std_d_mm']:.3g} mm, "
                     f"{pl['std_normal_deg']:.3g} deg{jk})")
    obs = dg.get("observability") or {}
    if obs.get("weakest_direction"):
        combo = " ".join(f"{v:+.2f} {k}" for k, v in obs["weakest_direction"].items())
        lines.append(f"{bullet}weakest combination of the 11 parameters: {combo} (information eigenvalue ratio "
                     f"{obs['min_eigen_ratio']:.2g}; weak below {obs.get('weak_threshold', 1e-6):g})")
    if u.get("worst_direction_std_mm") is not None:
        lines.append(f"{bullet}least determined direction of the calibration (jackknife): "
                     f"{u['worst_direction_std_mm']:.3g} mm of mapped points (tolerance 1 mm)")
    m = dg.get("motion")
    if m:
        lines.append(f"{bullet}motion: rotation spreads {', '.join(f'{x:.1f}' for x in m['spread_deg'])} deg about the "
                     f"probe's principal axes ({m['frames']} frames); at {m['tracking_noise_mm']:g} mm of tracking error "
                     f"per frame it allows {m['predicted_std_mm']:.3g} mm at best (refused above {m['limit_mm']:g} mm)")
    if d.get("residuals"):
        lines.append(f"{bullet}residuals: {d['residuals']['rms_px']:.3f} px in the image, {d['residuals']['rms_mm']:.3f} mm "
                     "from the plane")
    if d.get("dropped_frames") is not None:
        dropped = d["dropped_frames"]
        shown = "; ".join(f"{f}: {r}" for f, r in dropped[:5]) + ("; ..." if len(dropped) > 5 else "")
        lines.append(f"{bullet}frames dropped: {len(dropped)} of {len(d.get('frames_used', []))}" + (f" ({shown})" if dropped else ""))
    return lines


def diagnostics_markdown(sequences: dict, dataset: str) -> str:
    """A report section on the diagnostics of each sequence's all-frame calibration.

    Parameters
    ----------
    sequences : dict
        ``{sequence: calibration dict}`` as ``calibration_all.json`` holds them
        (:meth:`CalibrationOutcome.to_dict` plus ``kind``), or an unknown-plane calibration
        document (``{sequence: document}``: its plane, motion and dropped frames too).
    """
    L = [f"# Calibration diagnostics: {dataset}", "", "## Verdict", ""]
    for name, d in sequences.items():
        L.append(f"- {verdict_line(name, d.get('diagnostics') or {})}")
    L += ["", "Checks of each sequence's all-frame calibration (`diagnostics`, `uncertainty` and `sensitivity` in "
          "calibration.json). Directions are the independent parameter combinations, with the RMS standard deviation "
          "(mm) of the mapped points over the image they leave: noise-only (from the refinement's information matrix) "
          "and misfit-aware (jackknife over frames). A direction above the tolerance is not determined (noise-only: "
          "the calibration is refused) or poorly determined (jackknife: a warning). Section 4.3 checks: 0 means the "
          "degenerate configuration. The uncertainty does not contain errors in the declared numbers (square sizes, "
          "planes), which every frame shares: the sensitivity says how much each would move the calibration, and the "
          "consistency test what the data say about them.", ""]
    for name, d in sequences.items():
        dg, u = d.get("diagnostics") or {}, d.get("uncertainty")
        L.append(f"## {name}")
        L.append("")
        if not dg:
            L += ["no diagnostics recorded", ""]
            continue
        obs, c, g = dg.get("observability", {}), dg.get("section_4_3", {}), dg.get("goodness_of_fit", {})
        L.append(f"- confident: **{'yes' if dg.get('confident') else 'no'}**; consistent with the data: "
                 f"**{'no' if dg.get('consistent') is False else 'yes'}**")
        L += medium_lines(d)
        if obs.get("directions"):
            w = obs["directions"][0]
            L.append(f"- worst direction (noise-only): {w.get('text', '')}: {w['std_mm']:.3g} mm "
                     f"(tolerance {obs['tolerance_mm']:g} mm; condition {obs.get('condition') or float('nan'):.3g})")
            md = obs.get("misfit_directions")
            if md:
                L.append(f"- worst direction (jackknife): {md[0].get('text', '')}: {md[0]['std_mm']:.3g} mm")
        if u and "point_error_mm" in u:
            pe = u["point_error_mm"]
            n = u.get("n_replicates", u.get("frames"))
            L.append(f"- misfit-aware mapped-point std: p50 {pe['p50']:.3f} mm, p95 {pe['p95']:.3f} mm "
                     f"({n} replicates; trustworthy: {'yes' if u.get('trustworthy') else 'no'}; "
                     "errors in the declared numbers are not in it)")
        if c.get("line_angle_spread_deg") is not None:
            cp = c.get("common_point_angle_deg")
            L.append(f"- section 4.3: image-line directions spread {c['line_angle_spread_deg']:.2f} deg; normals out of a "
                     f"common plane {c['normal_out_of_plane_deg']:.2f} deg; planes from a common point "
                     f"{'n/a' if cp is None else f'{cp:.2f} deg'}; normals spread {c['normal_spread_deg']:.2f} deg")
        if g.get("consistent") is not None:
            L.append(f"- goodness of fit: residuals {g['ratio']:.2f} x the reported noise (critical {g['critical_ratio']:.2f}, "
                     f"chi-square {g['chi2']:.1f} on {g['dof']} dof, p = {g['p_value']:.2g}): "
                     f"{'consistent' if g['consistent'] else 'INCONSISTENT'}")
        L += unknown_plane_lines(d)
        L += sensitivity_lines(d.get("sensitivity"))
        L += consistency_lines(dg.get("consistency"))
        L += basis_lines(dg.get("accuracy_basis"))
        L += validation_lines(dg.get("validation"))
        L += competing_line(dg.get("competing_models"))
        for w in dg.get("warnings", []):
            L.append(f"- WARNING: {w}")
        L.append("")
    return "\n".join(L) + "\n"
