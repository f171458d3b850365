"""``planecal temporal VIDEO.mha TRACKER.mha [--transform ProbeToReference] --out lag.json``.

Estimates the constant clock offset between a tracker and an ultrasound video from a recording
of a plane (a water tank's floor) while the probe moves up and down (see
:mod:`planecal.temporal`). Writes ``lag.json`` (``tracker_lag_s`` in PLUS's convention:
positive when the tracker data lags the video; the correlation and residual at the optimum,
the searched range, the sample counts, the lags of the two halves and of the four quarters
of the recording and the standard errors they give, ``std / sqrt(parts)``) and
``lag.png`` beside it: the two signals aligned, and the correlation against the lag.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import numpy as np

from planecal.errors import DatasetError, PlanecalError

log = logging.getLogger("planecal")


def add_parser(sub) -> None:
    """Add the ``temporal`` subcommand to the ``planecal`` parser's subparsers."""
    t = sub.add_parser("temporal", help="estimate the tracker's time lag behind the video (plane moved up and down)")
    t.add_argument("video", help="PLUS file with the images (e.g. VideoBuffer.igs.mha)")
    t.add_argument("tracker", help="PLUS file with the poses (e.g. TrackerBuffer.igs.mha; may be the same file)")
    t.add_argument("--transform", default=None,
                   help="the probe's pose (default ProbeToReference, composed from ProbeToTracker and "
                        "ReferenceToTracker when the file has only those)")
    t.add_argument("--out", required=True, help="output JSON, e.g. lag.json (the plot is written beside it as .png)")
    t.add_argument("--max-lag", type=float, default=None, help="searched lag range ± seconds (default 0.5)")
    t.add_argument("--step", type=float, default=None, help="coarse lag grid step, s (default 0.002)")
    t.add_argument("--direction", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="project the probe's position on this direction of the reference frame (e.g. the "
                        "plane's normal, once known) instead of its principal direction of motion")


def plot_alignment(est, path, title: str = "") -> None:
    """Write a PNG: the video and tracker signals aligned (the tracker mapped to px by the fitted
    affine map), and the correlation against the lag (the score is its magnitude).

    Parameters
    ----------
    est : planecal.temporal.LagEstimate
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
    ax1.plot(v.times - t0, v.values, "o", ms=3, color="C0", label="video: plane line depth")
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


def run_temporal(video, tracker, out, *, transform=None, max_lag_s=None, step_s=None, direction=None,
                 progress=None):
    """Estimate the lag, write ``out`` (lag.json) and the plot beside it (same name, ``.png``).

    Parameters
    ----------
    video, tracker : str or Path
        PLUS files (may be the same file).
    out : str or Path
        The JSON written (atomically); must end in ``.json``.
    transform, max_lag_s, step_s, direction, progress
        As :func:`planecal.temporal.temporal_calibration` (None: the defaults).

    Returns
    -------
    doc : dict
        The content of ``lag.json``.
    est : planecal.temporal.LagEstimate
    """
    from planecal.io.atomic import write_json
    from planecal.io.plus import read_sequence
    from planecal.temporal import DEFAULT_MAX_LAG_S, DEFAULT_STEP_S, split_lags, temporal_calibration

    out = Path(out)
    if out.suffix.lower() != ".json":
        raise DatasetError(f"--out {out}: expected a .json file name (the plot goes beside it as .png)")
    vseq = read_sequence(video)
    tseq = vseq if Path(tracker).resolve() == Path(video).resolve() else read_sequence(tracker)
    max_lag = DEFAULT_MAX_LAG_S if max_lag_s is None else float(max_lag_s)
    step = DEFAULT_STEP_S if step_s is None else float(step_s)
    est, how = temporal_calibration(vseq, tseq, transform=transform, max_lag_s=max_lag, step_s=step,
                                    direction=direction, progress=progress)
    doc = {"format_version": 1, "video": Path(video).name, "tracker": Path(tracker).name, "transform": how}
    doc.update(est.to_dict())
    for key, parts in (("halves", 2), ("quarters", 4)):
        try:
            lags = split_lags(est.video, est.tracker, parts, max_lag_s=max_lag, step_s=step)
        except PlanecalError as exc:  # a segment too short or too still: say so, keep the main result
            lags = None
            doc["warnings"].append(f"no lag for the {parts} {key} of the recording: {exc}")
        doc[f"{key}_lag_s"] = None if lags is None else [float(x) for x in lags]
        doc[f"{key}_std_error_s"] = None if lags is None else float(np.std(lags, ddof=1) / np.sqrt(parts))
    write_json(out, doc)
    plot_alignment(est, out.with_suffix(".png"), title=f"{Path(video).name} vs {Path(tracker).name}")
    return doc, est


def summary(doc: dict) -> str:
    """One line for a person: the lag, its precision and the data used."""
    h, q, s = doc["halves_lag_s"], doc["quarters_std_error_s"], doc["samples"]
    halves = "halves n/a" if h is None else f"halves {h[0] * 1000:+.2f} / {h[1] * 1000:+.2f} ms"
    quarters = "n/a" if q is None else f"{q * 1000:.2f} ms"
    return (f"tracker lag {doc['tracker_lag_s'] * 1000:+.2f} ms (positive: the tracker lags the video), "
            f"|r| = {abs(doc['correlation']):.4f}, residual {doc['residual_rms_px']:.2f} px = "
            f"{doc['residual_rms_mm']:.2f} mm, standard error {doc['lag_std_s'] * 1000:.2f} ms (curvature) / "
            f"{quarters} (quarters), {halves}; "
            f"{s['video_used']}/{s['video_frames']} video frames, {s['tracker_samples']} tracker samples; "
            f"pose {doc['transform']}")


def main_temporal(args) -> int:
    from planecal.jobs import setup_logging

    setup_logging(None)
    logging.getLogger("planecal").handlers[-1].setLevel(logging.INFO)

    def progress(done, total):
        if done % max(1, total // 10) == 0 or done == total:
            log.info("line detection: %d/%d frames", done, total)

    doc, _ = run_temporal(args.video, args.tracker, args.out, transform=args.transform, max_lag_s=args.max_lag,
                          step_s=args.step, direction=args.direction, progress=progress)
    print(summary(doc))
    for w in doc["warnings"]:
        print(f"  WARNING: {w}")
    print(f"written {args.out} and {Path(args.out).with_suffix('.png')}", file=sys.stderr)
    return 0
