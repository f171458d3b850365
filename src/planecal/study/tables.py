"""Tables and figures of the study (the paper's Table 1 and Figs. 9, 11, 12)."""

from __future__ import annotations

from planecal.evaluation import mean_std
from planecal.evaluation.bands import DEFAULT_BANDS_MM, TOTAL, band_labels

# Table 1 of the seed paper: PRA (mm), mean +- std, real data (TITAN SONOSITE, 2-4 MHz).
PAPER_TABLE1 = {
    10: {"0-40 mm": (2.27, 2.02), "40-80 mm": (1.99, 2.02), "80-120 mm": (2.35, 1.87), "total": (2.20, 1.97)},
    20: {"0-40 mm": (1.17, 0.66), "40-80 mm": (1.20, 0.80), "80-120 mm": (1.42, 0.66), "total": (1.26, 0.72)},
    30: {"0-40 mm": (0.92, 0.47), "40-80 mm": (0.99, 0.65), "80-120 mm": (1.25, 0.37), "total": (1.06, 0.53)},
}


def _f(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def table1(points: list[dict], sequence: str, rows=(10, 20, 30), bands=DEFAULT_BANDS_MM, column="pra_mm", trials=None):
    """PRA by depth band: pooled over all trials and validation points of each N.

    ``trials`` (the trial rows) gives the number of successful trials per N; without it
    the trials are counted from the points.

    Returns
    -------
    list of dict
        One per N: ``n_frames``, ``trials``, ``points``, and per band and ``total`` the
        ``mean``, ``std`` and ``n``; with the paper's values where it has them.
    """
    out = []
    labels = band_labels(bands)
    for n in rows:
        sel = [p for p in points if p["sequence"] == sequence and int(p["n_frames"]) == int(n)]
        if trials is not None:
            n_trials = sum(1 for t in trials if t["sequence"] == sequence and str(t["n_frames"]) == str(n) and t["status"] == "ok")
        else:
            n_trials = len({p["trial"] for p in sel})
        row = {"n_frames": int(n), "trials": n_trials, "points": len(sel)}
        for lab in labels + [TOTAL]:
            in_band = (lambda p: bool(p["band"])) if lab == TOTAL else (lambda p, lab=lab: p["band"] == lab)
            vals = [_f(p[column]) for p in sel if in_band(p)]
            m, s, k = mean_std(vals)
            row[lab] = (m, s, k)
            paper = PAPER_TABLE1.get(int(n), {}).get(lab)
            row[f"paper {lab}"] = paper
        out.append(row)
    return out


def table1_csv(table, bands=DEFAULT_BANDS_MM) -> str:
    labels = band_labels(bands) + [TOTAL]
    head = ["n_frames", "trials", "points"]
    for lab in labels:
        head += [f"{lab} mean", f"{lab} std", f"{lab} n"]
    for lab in labels:
        head += [f"paper {lab} mean", f"paper {lab} std"]
    lines = [",".join(f'"{h}"' if " " in h else h for h in head)]
    for r in table:
        vals = [str(r["n_frames"]), str(r["trials"]), str(r["points"])]
        for lab in labels:
            m, s, k = r[lab]
            vals += [f"{m:.4f}", f"{s:.4f}", str(k)]
        for lab in labels:
            p = r[f"paper {lab}"]
            vals += [f"{p[0]:.2f}", f"{p[1]:.2f}"] if p else ["", ""]
        lines.append(",".join(vals))
    return "\n".join(lines) + "\n"


def table1_markdown(table, title: str, bands=DEFAULT_BANDS_MM, note: str = "") -> str:
    labels = band_labels(bands) + [TOTAL]
    out = [f"# {title}", ""]
    out.append("| N | " + " | ".join(f"{l} (ours)" for l in labels) + " | " + " | ".join(f"{l} (paper)" for l in labels) + " |")
    out.append("|---" * (1 + 2 * len(labels)) + "|")
    for r in table:
        ours = []
        for lab in labels:
            m, s, k = r[lab]
            ours.append("n/a" if k == 0 else f"{m:.2f} ± {s:.2f}")
        paper = []
        for lab in labels:
            p = r[f"paper {lab}"]
            paper.append(f"{p[0]:.2f} ± {p[1]:.2f}" if p else "")
        out.append(f"| {r['n_frames']} | " + " | ".join(ours) + " | " + " | ".join(paper) + " |")
    out.append("")
    out.append(
        "Ours: PRA (mm), mean ± std over all trials and all validation points of each N "
        f"({', '.join(str(r['trials']) for r in table)} successful trials). Depth = image row x the "
        "scanner's nominal row spacing, from the top row of the image. Paper: Table 1 of "
        "Vasconcelos et al. (real data), reproduced for reference."
    )
    if note:
        out += ["", note]
    return "\n".join(out) + "\n"
