"""The plot of a temporal calibration: the two signals aligned, the correlation against the lag."""

from __future__ import annotations

import numpy as np


def plot_alignment(est, path, title: str = "") -> None:
    """Write a PNG: the video and tracker signals aligned (the tracker mapped to px by the fitted
    affine map), the correlation against the lag (the score is its magnitude) and, when the
    scan lines' timing was estimated, each scan line's own lag across the image (with the
    frame's time stamp, and with the scan line's own time).

    Parameters
    ----------
    est : planecal.temporal.lag.LagEstimate
    path : str or Path
        The PNG written (atomically).
    title : str
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from planecal.io.atomic import atomic_path

    v, tr = est.video, est.tracker
    t0 = v.times[0]
    # tracker in video pixels through the fitted affine map, on the corrected (video) clock
    sel = (tr.times >= v.times[0] + est.tracker_lag_s) & (tr.times <= v.times[-1] + est.tracker_lag_s)
    t_corr = tr.times[sel] - est.tracker_lag_s
    y_tr = est.offset + est.scale * tr.values[sel]
    y_raw = est.offset + est.scale * np.interp(v.times, tr.times, tr.values)
    sweep = getattr(est, "sweep", None)
    rows = [r for r in (sweep.scan_line_lags if sweep is not None else []) if r["raw_lag_s"] is not None]
    if rows:
        fig = plt.figure(figsize=(9, 8.5))
        grid = fig.add_gridspec(3, 2, height_ratios=[2, 1, 1])
        ax1, ax2, ax3 = fig.add_subplot(grid[0, :]), fig.add_subplot(grid[1, :]), fig.add_subplot(grid[2, :])
    else:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), gridspec_kw={"height_ratios": [2, 1]})
    ax1.plot(v.times - t0, y_raw, color="0.7", lw=1, label="tracker, uncorrected time stamps")
    ax1.plot(t_corr - t0, y_tr, color="C1", lw=1.5, label=f"tracker at video time t {'+' if est.tracker_lag_s >= 0 else '-'} "
             f"{abs(est.tracker_lag_s) * 1000:.1f} ms (aligned)")
    ax1.plot(v.times - t0, v.values, "o", ms=3, color="C0", label="video: depth along the central scan line")
    ax1.set_xlabel("video time (s)")
    ax1.set_ylabel("line depth (px)")
    ax1.invert_yaxis()
    ax1.legend(loc="upper right", fontsize=8)
    ax1.set_title(title or "temporal calibration", fontsize=9)
    ax2.plot(est.lags_s * 1000, est.correlations, color="C2")
    ax2.axhline(0, color="0.8", lw=0.8)
    ax2.axvline(est.tracker_lag_s * 1000, color="C1", ls="--",
                label=f"tracker lag {est.tracker_lag_s * 1000:+.1f} ms, r = {est.correlation:+.4f}")
    ax2.set_xlabel("tracker lag (ms)")
    ax2.set_ylabel("correlation r")
    ax2.legend(loc="best", fontsize=8)
    if rows:
        f = [100 * r["fraction"] for r in rows]
        ax3.plot(f, [1000 * r["raw_lag_s"] for r in rows], "o-", color="0.5", label="with the frame's time stamp")
        timed = [(100 * r["fraction"], 1000 * r["timed_lag_s"]) for r in rows if r["timed_lag_s"] is not None]
        if timed:
            ax3.plot(*zip(*timed), "s-", color="C1", label=f"with the scan line's own time (sweep {1000 * sweep.sweep_s:.1f} ms, "
                     f"first line {sweep.first_line or 'not detected'})")
        ax3.set_xlabel("scan line (% of the imaged width, left to right)")
        ax3.set_ylabel("that scan line's lag (ms)")
        ax3.legend(loc="best", fontsize=8)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
