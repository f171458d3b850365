"""Temporal calibration of two PLUS recordings: the estimate, ``lag.json`` and its plot."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planecal.errors import DatasetError, PlanecalError
from planecal.temporal.lag import DEFAULT_MAX_LAG_S, DEFAULT_STEP_S, MIN_SAMPLES, estimate_lag, split_lags
from planecal.temporal.plot import plot_alignment
from planecal.temporal.signals import tracker_position_signal, video_position_signal


def temporal_calibration(video_seq, tracker_seq, *, transform: str | None = None, max_lag_s: float = DEFAULT_MAX_LAG_S,
                         step_s: float = DEFAULT_STEP_S, direction=None, mask=None, progress=None):
    """Estimate the tracker lag from two PLUS recordings of a plane (or one file holding both).

    Parameters
    ----------
    video_seq : planecal.io.plus.PlusSequence
        The video stream (images and their time stamps).
    tracker_seq : planecal.io.plus.PlusSequence
        The tracker stream (poses and their time stamps; may have no images).
    transform : str, optional
        The probe's pose, default ``ProbeToReference`` (composed from ``ProbeToTracker`` and
        ``ReferenceToTracker`` if the file holds only those).
    max_lag_s, step_s : float
        See :func:`estimate_lag`.
    direction : array_like (3,), optional
        Direction of the reference frame to project the probe's position on; default its
        principal direction of motion.
    mask : array_like (H, W), optional
        Fan mask for the line detector.
    progress : callable(done, total), optional
        Called per video frame.

    Returns
    -------
    estimate : LagEstimate
    transform_used : str
        The stored or composed transform (e.g. ``"inv(ReferenceToTracker) @ ProbeToTracker"``).
    """
    from planecal.io.plus_transforms import resolve_transform

    if video_seq.images.size == 0:
        raise DatasetError(f"{video_seq.path}: the video file has no images (DimSize "
                           f"{video_seq.images.shape[2]} x {video_seq.images.shape[1]} x {video_seq.n_frames}): "
                           "is it the tracker buffer? give the video file first, then the tracker file")
    T, ok, how, reasons = resolve_transform(tracker_seq, transform)
    if not np.any(ok):
        raise DatasetError(f"{tracker_seq.path}: every sample of {how} is invalid (first: "
                           f"{reasons.get(0, 'invalid')})")
    tv = video_seq.timestamps[np.isfinite(video_seq.timestamps)]
    tt = tracker_seq.timestamps[ok & np.isfinite(tracker_seq.timestamps)]
    n_common = int(np.sum((tv - max_lag_s >= tt.min()) & (tv + max_lag_s <= tt.max()))) if tv.size and tt.size else 0
    if n_common < MIN_SAMPLES:  # before the (slow) line detection
        raise DatasetError(
            f"{video_seq.path} ({tv.min() if tv.size else float('nan'):.3f}..{tv.max() if tv.size else float('nan'):.3f} s) and "
            f"{tracker_seq.path} ({tt.min():.3f}..{tt.max():.3f} s, valid {how}) overlap in time by too little: "
            f"{n_common} video frames stay inside the tracker's range for every lag within ±{max_lag_s:g} s, "
            f"{MIN_SAMPLES} needed; are the two files one acquisition (same clock epoch)?")
    video = video_position_signal(video_seq.images, video_seq.timestamps, video_seq.image_valid, mask, progress)
    window = (np.nanmin(video_seq.timestamps) - max_lag_s, np.nanmax(video_seq.timestamps) + max_lag_s)
    tracker = tracker_position_signal(tracker_seq.timestamps, T, ok, direction=direction, time_range=window,
                                      reasons=reasons)
    est = estimate_lag(video, tracker, max_lag_s=max_lag_s, step_s=step_s,
                       n_video_frames=video_seq.n_frames, n_tracker_samples=tracker_seq.n_frames)
    return est, how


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
        As :func:`temporal_calibration` (None: the defaults).

    Returns
    -------
    doc : dict
        The content of ``lag.json``.
    est : planecal.temporal.lag.LagEstimate
    """
    from planecal.io.atomic import write_json
    from planecal.io.plus import read_sequence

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
