"""The unknown-plane report: recovered pixel spacing against the nominal, and a Markdown summary."""

from __future__ import annotations

import numpy as np


def spacing_comparison(doc: dict, repeatability: dict | None, nominal_mm, *, c_scanner=None, c_medium=None,
                       image_size=None) -> dict:
    """Recovered ``(ax, ay)`` beside the nominal spacing, with the numbers a reading needs.

    Parameters
    ----------
    doc : dict
        The calibration document (``scale``, ``std``, ``uncertainty``).
    repeatability : dict, optional
        :func:`planecal.unknown_plane.repeatability.split_half` output.
    nominal_mm : (2,)
        The nominal spacing (e.g. PLUS's ``MmPerPixelInX/Y``).
    c_scanner, c_medium : float, optional
        Speeds of sound (m/s) assumed by the scanner and of the medium the recovered scales are
        for (the calibration's ``imaging_model.estimated_for_speed_m_s``): the axial scale of a
        correctly set scanner is expected at ``nominal * c_medium / c_scanner``.
    image_size : (w, h), optional
        For the image extent in mm.
    """
    scale = np.asarray(doc["scale"], float)
    nominal = np.asarray(nominal_mm, float)
    jk = (doc.get("uncertainty") or {}).get("std", {})
    out = {"nominal_mm_per_px": nominal.tolist(), "recovered_mm_per_px": scale.tolist(), "axes": {}}
    for k, name in enumerate(("ax", "ay")):
        e = {
            "nominal": float(nominal[k]),
            "recovered": float(scale[k]),
            "ratio": float(scale[k] / nominal[k]),
            "difference_percent": float(100 * (scale[k] / nominal[k] - 1)),
            "formal_std": float(doc["std"][name]),
        }
        if name in jk:
            e["jackknife_std"] = float(jk[name])
            e["difference_in_jackknife_std"] = float((scale[k] - nominal[k]) / jk[name]) if jk[name] > 0 else None
        if repeatability is not None:
            e["split_half_std"] = float(repeatability["parameters"][f"{name}_mm_per_px"]["std"])
        if image_size is not None:
            e["extent_mm"] = float(scale[k] * (image_size[k] - 1))
            e["nominal_extent_mm"] = float(nominal[k] * (image_size[k] - 1))
        out["axes"][name] = e
    if c_scanner and c_medium:
        out["speed_of_sound"] = {"scanner_m_s": float(c_scanner), "medium_m_s": float(c_medium),
                                 "expected_axial_ratio": float(c_medium / c_scanner)}
    return out


def _fmt(x, nd=4):
    return f"{x:.{nd}f}"


def summary_markdown(doc: dict, rep: dict, spacing: dict, reading: str) -> str:
    """Markdown summary of an unknown-plane calibration and its repeatability."""
    cal_std = doc["std"]
    jk = (doc.get("uncertainty") or {}).get("std", {})
    pl = doc["plane"]
    lines = [
        f"# Unknown-plane calibration of {doc['dataset']} ({doc['sequence']})",
        "",
        f"{len(doc['inlier_frames'])} of {len(doc['frames_used'])} tracked frames used; "
        f"{len(doc['dropped_frames'])} dropped. Residual RMS {doc['residuals']['rms_px']:.3f} px in the image, "
        f"{doc['residuals']['rms_mm']:.3f} mm from the plane (echo points mapped to the reference frame).",
        "",
        "## Calibration (marker_from_image) with 1-sigma uncertainties",
        "",
        "| parameter | value | formal std | jackknife std (frames) | split-half spread (random halves) |",
        "|---|---|---|---|---|",
    ]
    rv = np.degrees(np.asarray(doc["rotation_vector"] if "rotation_vector" in doc else _rotvec(doc["rotation"])))
    vals = list(rv) + list(doc["translation"]) + list(doc["scale"])
    names = ["rx (deg)", "ry (deg)", "rz (deg)", "tx (mm)", "ty (mm)", "tz (mm)", "ax (mm/px)", "ay (mm/px)"]
    keys = ["rx", "ry", "rz", "tx", "ty", "tz", "ax", "ay"]
    rp = rep["parameters"]
    rep_keys = ["rx_deg", "ry_deg", "rz_deg", "tx_mm", "ty_mm", "tz_mm", "ax_mm_per_px", "ay_mm_per_px"]
    for k, (nm, key) in enumerate(zip(names, keys)):
        f = np.degrees if k < 3 else (lambda x: x)
        nd = 6 if k >= 6 else 3
        lines.append(f"| {nm} | {_fmt(vals[k], nd)} | {_fmt(f(cal_std[key]), nd)} | "
                     f"{_fmt(f(jk[key]), nd) if key in jk else '-'} | {_fmt(rp[rep_keys[k]]['std'], nd)} |")
    lines += [
        "",
        "## Plane in the tracker's reference frame",
        "",
        f"n = {np.round(pl['normal'], 6).tolist()}, d = {pl['d_mm']:.3f} mm; normal std {pl['std_normal_deg']:.4f} deg "
        f"(formal), {pl.get('jackknife_std_normal_deg', float('nan')):.4f} deg (jackknife), "
        f"{rp['plane_normal_angle_to_mean_deg']['rms']:.4f} deg RMS (split-half); d std {pl['std_d_mm']:.3f} mm (formal), "
        f"{pl.get('jackknife_std_d_mm', float('nan')):.3f} mm (jackknife), {rp['plane_d_mm']['std']:.3f} mm (split-half).",
        "",
        "## Split-half repeatability",
        "",
        f"{rep['n_calibrated']} of {rep['n_halves']} random halves ({rep['frames_per_half']} frames each) calibrated "
        f"from scratch. Reconstructed points (5 x 5 grid over the image, marker frame): 3-D spread "
        f"{rep['points']['rms_mm']:.3f} mm RMS, {rep['points']['max_mm']:.3f} mm at worst; calibration rotation "
        f"{rp['rotation_angle_to_mean_deg']['rms']:.3f} deg RMS from the mean.",
        "",
        "## Diagnostics",
        "",
    ]
    obs = doc["diagnostics"]["observability"]
    lines.append(f"Information eigenvalue ratio (smallest/largest, unit-diagonal) {obs['min_eigen_ratio']:.2e} "
                 f"(refused below {obs['threshold']:.0e}, weak below {obs['weak_threshold']:.0e}); weakest "
                 f"combination {obs['weakest_direction']}; rotation spread of the poses "
                 f"{np.round(doc['diagnostics']['rotation_spread_deg'], 2).tolist()} deg RMS.")
    mo, unc = doc["diagnostics"].get("motion"), doc.get("uncertainty") or {}
    if mo and mo.get("predicted_std_mm") is not None:
        lines.append(f"Motion check (before RANSAC): the poses bound the mapped-point error below by "
                     f"{mo['predicted_std_mm']:.2f} mm at {mo['tracking_noise_mm']:g} mm tracking error per frame, for the "
                     f"most favourable plane orientation (refused above {mo['limit_mm']:g} mm).")
    if unc.get("motion_floor"):
        fl = unc["motion_floor"]
        lines.append(f"Stated uncertainty: jackknife {unc['jackknife_mapped_point_std_mm']['rms_mm']:.3f} mm RMS, "
                     f"floored by the motion at the estimated plane ({fl['mapped_point_std_mm']:.3f} mm at "
                     f"{fl['sigma_mm']:.3f} mm per frame; the frames' own offset scatter {fl['frame_offset_rms_mm']:.3f} mm): "
                     f"{unc['mapped_point_std_mm']['rms_mm']:.3f} mm; trustworthy: {'yes' if unc.get('trustworthy') else 'no'}.")
    for w in doc.get("warnings", []):
        lines.append(f"\n- warning: {w}")
    lines += ["", "## Pixel spacing: recovered against nominal", "",
              "| axis | nominal (mm/px) | recovered (mm/px) | difference | jackknife std | split-half std |",
              "|---|---|---|---|---|---|"]
    for name, e in spacing["axes"].items():
        lines.append(f"| {name} | {e['nominal']:.6f} | {e['recovered']:.6f} | {e['difference_percent']:+.2f} % | "
                     f"{e.get('jackknife_std', float('nan')):.6f} | {e.get('split_half_std', float('nan')):.6f} |")
    lines += ["", reading, ""]
    return "\n".join(lines)


def _rotvec(R):
    from planecal.geometry import matrix_to_rotvec

    return matrix_to_rotvec(np.asarray(R, float))


#: A recovered spacing further than this many of its spreads from the nominal is read as a real difference.
SPACING_NOISE_FACTOR = 3.0


def spacing_reading(spacing: dict, noise_factor: float = SPACING_NOISE_FACTOR) -> str:
    """One paragraph reading the recovered spacing against the nominal one, from the numbers of
    ``spacing`` (:func:`spacing_comparison`): each axis's difference in units of its spread
    (split-half, else jackknife), whether that is beyond ``noise_factor`` spreads, the image's
    extent, and, when the scanner's and the medium's speeds of sound differ, whether the axial
    difference is the one they predict.

    Examples
    --------
    >>> axis = lambda nominal, recovered: {"nominal": nominal, "recovered": recovered, "split_half_std": 0.0002,
    ...     "difference_percent": 100 * (recovered / nominal - 1)}
    >>> print(spacing_reading({"axes": {"ax": axis(0.12, 0.1201), "ay": axis(0.118, 0.1179)}}))
    The recovered spacings differ from the nominal by +0.1 % (ax) and -0.1 % (ay), 0.5 and 0.5 times their split-half spread, both within 3 times it: the recovery agrees with the nominal spacing to this recording's precision. The spread does not contain errors shared by all frames (a tracker scale error, a bias of the floor echo's detected position with incidence angle).
    """
    axes = spacing["axes"]
    sos = spacing.get("speed_of_sound")
    rows = []
    for name in ("ax", "ay"):
        e = axes[name]
        sig = e.get("split_half_std", e.get("jackknife_std"))
        kind = "split-half" if "split_half_std" in e else "jackknife"
        off = abs(e["recovered"] - e["nominal"])
        rows.append((name, e, kind, off / sig if sig else float("inf"), sig))
    (_, ex, kind, nx, _), (_, ey, _, ny, sig_y) = rows
    parts = [f"The recovered spacings differ from the nominal by {ex['difference_percent']:+.1f} % (ax) and "
             f"{ey['difference_percent']:+.1f} % (ay), {nx:.1f} and {ny:.1f} times their {kind} spread"]
    beyond = [name for name, _, _, n, _ in rows if n > noise_factor]
    if not beyond:
        parts[-1] += (f", both within {noise_factor:g} times it: the recovery agrees with the nominal spacing to this "
                      "recording's precision.")
    else:
        which = "both" if len(beyond) == 2 else beyond[0]
        parts[-1] += f": {which} beyond {noise_factor:g} times it, a difference the estimate's noise does not explain."
    if "extent_mm" in ex:
        parts.append(f"The image spans {ex['extent_mm']:.1f} x {ey['extent_mm']:.1f} mm, against "
                     f"{ex['nominal_extent_mm']:.1f} x {ey['nominal_extent_mm']:.1f} mm nominal.")
    if sos and abs(sos["expected_axial_ratio"] - 1.0) > 1e-9:
        expected = 100 * (sos["expected_axial_ratio"] - 1)
        agrees = abs(ey["difference_percent"] - expected) <= noise_factor * 100 * sig_y / ey["nominal"]
        parts.append(
            f"If the nominal spacing is the scanner's, for its assumed {sos['scanner_m_s']:.0f} m/s, the axial "
            f"spacing of a calibration for {sos['medium_m_s']:.0f} m/s would be {expected:+.1f} % from it; the recovered "
            f"{ey['difference_percent']:+.1f} % " + ("agrees with that." if agrees else "does not agree with that."))
        if agrees and "ay" in beyond:
            beyond.remove("ay")  # the speeds of sound explain it
    if beyond:
        parts.append(
            "A nominal spacing that is no measurement (a round field of view, a value typed in) is bettered by the "
            "recovered one; one that is the scanner's own for the recording's depth setting points, when it differs, "
            "at the tracking (a scale error of the tracker) or at a depth setting other than the one the dataset "
            "declares.")
    parts.append("The spread does not contain errors shared by all frames (a tracker scale error, a bias of the floor "
                 "echo's detected position with incidence angle).")
    return " ".join(parts)


def repeatability_figure(path, rep: dict, doc: dict, nominal_mm) -> None:
    """Two panels: the per-point 3-D spread over the image; the scales of every half."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from planecal.io.atomic import atomic_path

    grid = np.asarray(rep["points"]["grid_px"], float)
    sd = np.asarray(rep["points"]["per_point_mm"], float)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    sc = a.scatter(grid[:, 0], grid[:, 1], c=sd, s=200, cmap="viridis")
    a.invert_yaxis()
    a.set_xlabel("u (px)")
    a.set_ylabel("v (px)")
    a.set_title("split-half spread of reconstructed points")
    fig.colorbar(sc, ax=a, label="3-D std (mm)")
    p = rep["parameters"]
    s = np.asarray(doc["scale"], float)
    nom = np.asarray(nominal_mm, float)
    for k, (name, col) in enumerate((("ax", "C0"), ("ay", "C1"))):
        e = p[f"{name}_mm_per_px"]
        b.errorbar([k], [e["mean"]], yerr=[e["std"]], fmt="o", color=col, capsize=6, label=f"{name}: halves (mean ± std)")
        b.plot([k - 0.2, k + 0.2], [s[k]] * 2, color=col, lw=2)
        b.plot([k - 0.2, k + 0.2], [nom[k]] * 2, color=col, ls="--")
    b.set_xticks([0, 1], ["ax", "ay"])
    b.set_ylabel("mm / px")
    b.set_title("pixel scales: halves, all frames (solid), nominal (dashed)")
    b.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def dataset_spacing(ds, doc: dict, rep: dict) -> dict:
    """:func:`spacing_comparison` of a dataset's unknown-plane calibration against its nominal
    spacing (the speeds of sound from the dataset), with its reading (:func:`spacing_reading`)
    under ``"reading"`` (the pipeline's ``spacing.json``)."""
    from planecal.imaging.model import document_estimate_speed

    sos = ds.speed_of_sound
    # the recovered scales are the calibration's: for the speed it was estimated for (the scanner's
    # own with the scan-geometry model, the calibration medium's with the 8-DOF one)
    spacing = spacing_comparison(doc, rep, ds.ultrasound.nominal_spacing_mm, c_scanner=sos.scanner,
                                 c_medium=document_estimate_speed(doc, sos.calibration_medium),
                                 image_size=ds.ultrasound.image_size)
    spacing["reading"] = spacing_reading(spacing)
    return spacing
