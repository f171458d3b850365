"""Tables and figures of the study (the paper's Table 1 and Figs. 9, 11, 12)."""

from __future__ import annotations

from planecal.evaluation import mean_std
from planecal.evaluation.bands import DEFAULT_BANDS_MM, TOTAL, band_labels, beyond_label
from planecal.study.options import ReportOptions

# Table 1 of the seed paper: PRA (mm), mean +- std, real data (TITAN SONOSITE, 2-4 MHz).
PAPER_TABLE1 = {
    10: {"0-40 mm": (2.27, 2.02), "40-80 mm": (1.99, 2.02), "80-120 mm": (2.35, 1.87), "total": (2.20, 1.97)},
    20: {"0-40 mm": (1.17, 0.66), "40-80 mm": (1.20, 0.80), "80-120 mm": (1.42, 0.66), "total": (1.26, 0.72)},
    30: {"0-40 mm": (0.92, 0.47), "40-80 mm": (0.99, 0.65), "80-120 mm": (1.25, 0.37), "total": (1.06, 0.53)},
}

#: The paper's mean PRA over all depths per N (Table 1, "Total"), mm.
PAPER_TOTALS = {n: v["total"][0] for n, v in PAPER_TABLE1.items()}


def as_float(x):
    """``float(x)``, NaN where x is empty or not a number (CSV cells)."""
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


# What Table 1 reports: the paper's in-plane PRA, and (simulated datasets) the distance of
# the same reconstructed points to the true wire crossings.
TABLE1_METRICS = (("pra_mm", ""), ("true_crossing_mm", "true "))


def _labels(bands):
    return band_labels(bands) + [beyond_label(bands), TOTAL]


def _has_paper(table) -> bool:
    return any(f"paper {TOTAL}" in r for r in table)


def table1(points: list[dict], sequence: str, rows=ReportOptions.table_rows, bands=DEFAULT_BANDS_MM, trials=None,
           paper: bool = False):
    """PRA by depth band: pooled over all trials and validation points of each N.

    Bands are those of :mod:`planecal.evaluation.bands`; points deeper than the last band
    have a column of their own (:func:`~planecal.evaluation.bands.beyond_label`), and the
    total counts every point. ``trials`` (the trial rows) gives the number of successful
    trials per N (and of ``refused``, ``skipped``, ``failed`` ones: keys of those names); without it the trials are counted from the points.

    Returns
    -------
    list of dict
        One per N: ``n_frames``, ``trials``, ``points``, and per band, beyond and ``total``
        the ``(mean, std, n)`` of the paper's PRA (key: the label) and of the distance to
        the true wire crossing (key: ``"true " + label``; n = 0 without ground truth);
        with ``paper``, the paper's values (``"paper " + label``, None where it has none):
        only for a dataset that reproduces the paper's set-up (its ``study: paper``,
        docs/pipeline.md), whose CSV and Markdown then show them beside ours.
    """
    out = []
    labels = _labels(bands)
    for n in rows:
        sel = [p for p in points if p["sequence"] == sequence and int(p["n_frames"]) == int(n)]
        counts = {}
        if trials is not None:
            status = [t["status"] for t in trials if t["sequence"] == sequence and str(t["n_frames"]) == str(n)
                      and t.get("trial") != ""]  # trial "": an N beyond the sequence, no trial
            n_trials = status.count("ok")
            counts = {k: status.count(k) for k in ("refused", "skipped", "failed")}
        else:
            n_trials = len({p["trial"] for p in sel})
        row = {"n_frames": int(n), "trials": n_trials, "points": len(sel), **counts}
        for lab in labels:
            in_band = [p for p in sel if lab == TOTAL or p["band"] == lab]
            for column, prefix in TABLE1_METRICS:
                row[prefix + lab] = mean_std([as_float(p.get(column)) for p in in_band])
            if paper:
                row[f"paper {lab}"] = PAPER_TABLE1.get(int(n), {}).get(lab)
        out.append(row)
    return out


def table1_csv(table, bands=DEFAULT_BANDS_MM) -> str:
    labels = _labels(bands)
    head = ["n_frames", "trials", "points"]
    for _, prefix in TABLE1_METRICS:
        for lab in labels:
            head += [f"{prefix}{lab} mean", f"{prefix}{lab} std", f"{prefix}{lab} n"]
    paper = _has_paper(table)
    for lab in labels:
        if paper and lab != beyond_label(bands):
            head += [f"paper {lab} mean", f"paper {lab} std"]
    lines = [",".join(f'"{h}"' if (" " in h or ">" in h) else h for h in head)]
    for r in table:
        vals = [str(r["n_frames"]), str(r["trials"]), str(r["points"])]
        for _, prefix in TABLE1_METRICS:
            for lab in labels:
                m, s, k = r[prefix + lab]
                vals += ["", "", "0"] if k == 0 else [f"{m:.4f}", f"{s:.4f}", str(k)]
        for lab in labels:
            if paper and lab != beyond_label(bands):
                p = r[f"paper {lab}"]
                vals += [f"{p[0]:.2f}", f"{p[1]:.2f}"] if p else ["", ""]
        lines.append(",".join(vals))
    return "\n".join(lines) + "\n"


def _cell(v):
    m, s, k = v
    return "n/a" if k == 0 else f"{m:.2f} ± {s:.2f} ({k})"


def table1_markdown(table, title: str, bands=DEFAULT_BANDS_MM, note: str = "") -> str:
    labels = _labels(bands)
    beyond = beyond_label(bands)
    # the beyond column only when some point lies there
    shown = [lab for lab in labels if lab != beyond or any(r[beyond][2] for r in table)]
    paper = [lab for lab in labels if lab != beyond] if _has_paper(table) else []
    out = [f"# {title}", ""]
    if paper:
        out.append("| N | " + " | ".join(f"{l} (ours)" for l in shown) + " | " + " | ".join(f"{l} (paper)" for l in paper) + " |")
    else:
        out.append("| N | " + " | ".join(shown) + " |")
    out.append("|---" * (1 + len(shown) + len(paper)) + "|")
    for r in table:
        ours = [_cell(r[lab]) for lab in shown]
        pp = [f"{r[f'paper {lab}'][0]:.2f} ± {r[f'paper {lab}'][1]:.2f}" if r[f"paper {lab}"] else "" for lab in paper]
        out.append(f"| {r['n_frames']} | " + " | ".join(ours + pp) + " |")
    out.append("")
    out.append(
        "Ours: PRA (mm), the paper's in-plane metric (reconstructed wire point to the tracked wire's "
        "intersection with the calibrated scan plane), mean ± std (number of points) over all trials and "
        f"all validation points of each N ({', '.join(str(r['trials']) for r in table)} successful trials). "
        "Depth as in the paper: distance from the probe face along the point's scan line (range from the "
        "fan's virtual apex minus the face radius, on the scanner's display scale). Bands include their "
        f"lower end; the last one also its upper end. Points deeper than {bands[-1][1]:g} mm are in no band of "
        f"the paper's: they have their own column ({beyond}) when there are any, and the total counts every "
        "point." + (" Paper: Table 1 of Vasconcelos et al. (real data), reproduced for reference." if paper else "")
    )
    if any(r[f"true {TOTAL}"][2] for r in table):
        out += ["", "## Distance to the true wire crossing (ground truth)", ""]
        out.append("| N | " + " | ".join(f"{l}" for l in shown) + " |")
        out.append("|---" * (1 + len(shown)) + "|")
        for r in table:
            out.append(f"| {r['n_frames']} | " + " | ".join(_cell(r['true ' + lab]) for lab in shown) + " |")
        out += [
            "",
            "The same reconstructed points (detected pixel, tracked pose, the trial's calibration) against "
            "the simulation's true wire crossing, in 3-D: unlike the in-plane PRA above, this includes the "
            "error normal to the scan plane (and the phantom tracking error the PRA shares with its reference). "
            "Same bands and points.",
        ]
    if table and all("refused" in r for r in table):
        out += ["", "Trials left out of the averages, per N: " + "; ".join(
            f"N = {r['n_frames']}: {r['refused']} refused, {r['skipped']} skipped, {r['failed']} failed" for r in table)
            + ". Refused: the draw determines the calibration but a direction's noise-only mapped-point std "
            "exceeds the tolerance (diagnostics.tolerance_mm); skipped: the draw's motion does not determine it "
            "at all (degenerate); failed: no consistent model. The averages are over the successful trials only, "
            "so they describe the draws the method accepts."]
    if note:
        out += ["", note]
    return "\n".join(out) + "\n"
