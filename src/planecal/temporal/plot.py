"""The plot of a temporal calibration: the two signals aligned, the correlation against the lag."""

from __future__ import annotations

import numpy as np


def plot_alignment(est, path, title: str = "") -> None:
    """Write a PNG: the video and tracker signals aligned (the tracker mapped to px by the fitted
    affine map), and the correlation against the lag (the score is its magnitude).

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
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
