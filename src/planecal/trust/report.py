"""The diagnostics of a dataset's calibrations as a Markdown report section."""

from __future__ import annotations


def diagnostics_markdown(sequences: dict, dataset: str) -> str:
    """A report section on the diagnostics of each sequence's all-frame calibration.

    Parameters
    ----------
    sequences : dict
        ``{sequence: calibration dict}`` as ``calibration_all.json`` holds them
        (:meth:`CalibrationOutcome.to_dict` plus ``kind``).
    """
    L = [f"# Calibration diagnostics: {dataset}", "",
         "Checks of each sequence's all-frame calibration (`diagnostics` and `uncertainty` in calibration.json). "
         "Directions are the independent parameter combinations, with the RMS standard deviation (mm) of the "
         "mapped points over the image they leave: noise-only (from the refinement's information matrix) and "
         "misfit-aware (jackknife over frames). A direction above the tolerance is not determined (noise-only: "
         "the calibration is refused) or poorly determined (jackknife: a warning). Section 4.3 checks: 0 means "
         "the degenerate configuration.", ""]
    for name, d in sequences.items():
        dg, u = d.get("diagnostics") or {}, d.get("uncertainty")
        L.append(f"## {name}")
        L.append("")
        if not dg:
            L += ["no diagnostics recorded", ""]
            continue
        obs, c, g = dg.get("observability", {}), dg.get("section_4_3", {}), dg.get("goodness_of_fit", {})
        L.append(f"- confident: **{'yes' if dg.get('confident') else 'no'}**")
        if obs.get("directions"):
            w = obs["directions"][0]
            L.append(f"- worst direction (noise-only): {w.get('text', '')}: {w['std_mm']:.3g} mm "
                     f"(tolerance {obs['tolerance_mm']:g} mm; condition {obs.get('condition') or float('nan'):.3g})")
            md = obs.get("misfit_directions")
            if md:
                L.append(f"- worst direction (jackknife): {md[0].get('text', '')}: {md[0]['std_mm']:.3g} mm")
        if u and "point_error_mm" in u:
            pe = u["point_error_mm"]
            L.append(f"- misfit-aware mapped-point std: p50 {pe['p50']:.3f} mm, p95 {pe['p95']:.3f} mm "
                     f"({u['n_replicates']} replicates; trustworthy: {'yes' if u.get('trustworthy') else 'no'})")
        if c.get("line_angle_spread_deg") is not None:
            cp = c.get("common_point_angle_deg")
            L.append(f"- section 4.3: image-line directions spread {c['line_angle_spread_deg']:.2f} deg; normals out of a "
                     f"common plane {c['normal_out_of_plane_deg']:.2f} deg; planes from a common point "
                     f"{'n/a' if cp is None else f'{cp:.2f} deg'}; normals spread {c['normal_spread_deg']:.2f} deg")
        if g.get("consistent") is not None:
            L.append(f"- goodness of fit: residuals {g['ratio']:.2f} x the reported noise (critical {g['critical_ratio']:.2f}, "
                     f"chi-square {g['chi2']:.1f} on {g['dof']} dof, p = {g['p_value']:.2g}): "
                     f"{'consistent' if g['consistent'] else 'INCONSISTENT'}")
        for w in dg.get("warnings", []):
            L.append(f"- WARNING: {w}")
        L.append("")
    return "\n".join(L) + "\n"
