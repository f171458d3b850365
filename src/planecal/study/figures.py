"""Figures of the study (the paper's Figs. 9, 11, 12)."""

from __future__ import annotations

import numpy as np

from planecal.study.tables import as_float


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 8, "axes.titlesize": 9, "figure.dpi": 110})
    return plt


def _by_n(trials, sequence, column):
    ns = sorted({int(t["n_frames"]) for t in trials if t["sequence"] == sequence})
    data = []
    for n in ns:
        v = np.array([as_float(t.get(column)) for t in trials if t["sequence"] == sequence and int(t["n_frames"]) == n and t["status"] == "ok"])
        data.append(v[np.isfinite(v)])
    return ns, data


def _box(ax, ns, data, color="C0", offset=0.0, width=0.6, label=None):
    pos = np.arange(len(ns)) + offset
    keep = [i for i, d in enumerate(data) if len(d)]
    if keep:
        bp = ax.boxplot([data[i] for i in keep], positions=pos[keep], widths=width, patch_artist=True,
                        flierprops=dict(marker="+", markeredgecolor="red", markersize=4),
                        medianprops=dict(color="navy"))
        for b in bp["boxes"]:
            b.set_facecolor(color)
            b.set_alpha(0.45)
        if label:
            bp["boxes"][0].set_label(label)
    ax.set_xticks(np.arange(len(ns)))
    ax.set_xticklabels([str(n) for n in ns])
    ax.grid(True, axis="y", alpha=0.3)


def figure9(trials, sequence, path, title=""):
    """Box plots of the 8 parameters per N (deviations from the all-frame calibration in
    its probe axes for rotation and translation; scales absolute)."""
    plt = _plt()
    panels = [
        ("d_rx_deg", "rotation x (deg)"), ("d_ry_deg", "rotation y (deg)"), ("d_rz_deg", "rotation z (deg)"),
        ("ax_mm", "scale ax (mm/px)"),
        ("d_tx_mm", "translation x (mm)"), ("d_ty_mm", "translation y (mm)"), ("d_tz_mm", "translation z (mm)"),
        ("ay_mm", "scale ay (mm/px)"),
    ]
    fig, axs = plt.subplots(2, 4, figsize=(12, 5.5), sharex=True)
    for ax, (col, lab) in zip(axs.ravel(), panels):
        src = {"ax_mm": "ax", "ay_mm": "ay"}.get(col, col)
        ns, data = _by_n(trials, sequence, src)
        _box(ax, ns, data)
        ax.set_title(lab)
    for ax in axs[1]:
        ax.set_xlabel("number of frames N")
    fig.suptitle(title or f"Fig. 9: parameter distribution of the trials ({sequence}); rotation and translation relative to the all-frame calibration, in its probe axes")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def figure11(trials, sequence, path, title=""):
    """(a) PRA and (b) reprojection error per N (per-trial means)."""
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, (col, lab) in zip(axs, [("pra_mm", "(a) PRA (mm)"), ("reprojection_px", "(b) reprojection error (px)")]):
        ns, data = _by_n(trials, sequence, col)
        _box(ax, ns, data)
        ax.set_title(lab)
        ax.set_xlabel("number of frames N")
    fig.suptitle(title or f"Fig. 11: validation on the wire phantom ({sequence}); one value per trial (mean over its points)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def figure12(trials, single: str | None, multi: str | None, path, has_truth: bool, title=""):
    """Single-plane vs multi-plane errors per N, against ground truth and against the
    single-plane all-frame calibration."""
    plt = _plt()
    rows = ([("gt", "vs ground truth")] if has_truth else []) + [("ref", "vs single-plane all-frame calibration")]
    cols = [("rotation_deg", "rotation error (deg)"), ("translation_mm", "translation error (mm)"), ("mapping_mm", "RMS point mapping error (mm)")]
    fig, axs = plt.subplots(len(rows), 3, figsize=(12, 3.4 * len(rows)), squeeze=False)
    for i, (pre, rlab) in enumerate(rows):
        for j, (col, clab) in enumerate(cols):
            ax = axs[i, j]
            any_data = False
            for seq, color, off, lab in [(single, "C0", -0.2, "single plane"), (multi, "C1", 0.2, "multi plane")]:
                if seq is None:
                    continue
                ns, data = _by_n(trials, seq, f"{pre}_{col}")
                if ns:
                    _box(ax, ns, data, color=color, offset=off, width=0.35, label=lab)
                    any_data = True
            if not any_data:
                ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
            else:
                # log scale: a few failed trials are orders of magnitude off; the N = all
                # frames box of the reference sequence itself is ~0 and sits at the floor
                ax.set_yscale("log")
                lo, hi = ax.get_ylim()
                ax.set_ylim(max(lo, 1e-3), hi)
            ax.set_title(f"{clab}\n{rlab}")  # two lines: side by side they would run into each other
            ax.set_xlabel("number of frames N")
            if i == 0 and j == 0:
                ax.legend(loc="upper right")
    note = "" if multi else " (this dataset has no multi-plane sequence)"
    fig.suptitle(title or f"Fig. 12: single plane (SP) vs multi plane (MP) calibrations{note}")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


METHOD_STYLE = {
    "minimal_ransac": ("C0", "-", "minimal + RANSAC (paper)"),
    "known_scale_ransac": ("C1", "-", "known scale + RANSAC"),
    "linear_all": ("C2", "--", "linear, all candidates"),
    "lm_all": ("C3", "--", "LM from linear, all candidates"),
    "linear_oracle": ("C4", ":", "linear, true candidates (oracle)"),
    "lm_oracle": ("C5", ":", "LM, true candidates (oracle)"),
}


def figure_methods(rows, path, title=""):
    """Error against ground truth (rotation, translation) and PRA per N for every method:
    median over the trials and the 25-75 % band, log axes. Panels without data say so."""
    plt = _plt()
    panels = [("rotation_error_deg", "rotation error vs truth (deg)"), ("translation_error_mm", "translation error vs truth (mm)"),
              ("pra_mm", "PRA on the wire phantom (mm)")]
    fig, axs = plt.subplots(1, 3, figsize=(13, 4.2))
    methods = [m for m in METHOD_STYLE if any(r["method"] == m for r in rows)]
    ns = sorted({int(r["N"]) for r in rows})
    for ax, (col, lab) in zip(axs, panels):
        drawn = False
        for m in methods:
            color, ls, name = METHOD_STYLE[m]
            q = []
            for n in ns:
                v = np.array([as_float(r[col]) for r in rows if r["method"] == m and int(r["N"]) == n])
                v = v[np.isfinite(v) & (v > 0)]
                q.append(np.percentile(v, [25, 50, 75]) if len(v) else [np.nan] * 3)
            q = np.array(q).reshape(-1, 3)
            if np.isfinite(q[:, 1]).any():
                n_failed = sum(r.get("failed") is True for r in rows if r["method"] == m)
                label = name + (f" ({n_failed} trials failed)" if n_failed else "")
                ax.plot(ns, q[:, 1], ls, color=color, marker="o", markersize=3, label=label)
                ax.fill_between(ns, q[:, 0], q[:, 2], color=color, alpha=0.15, linewidth=0)
                drawn = True
        if drawn:
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
        else:
            ax.text(0.5, 0.5, "no ground truth" if col != "pra_mm" else "no validation frames", ha="center", va="center",
                    transform=ax.transAxes)
        ax.set_title(lab)
        ax.set_xlabel("number of frames N")
        if ns:
            ax.set_xticks(ns)
    handles, labels = [], []
    for ax in axs:
        h, lab_ = ax.get_legend_handles_labels()
        if len(h) > len(handles):
            handles, labels = h, lab_
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=min(len(handles), 6), frameon=False)
    fig.suptitle(title or "Methods on the same trials")
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path)
    plt.close(fig)
