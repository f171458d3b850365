"""Temporal calibration of two PLUS recordings: the estimate, ``lag.json`` and its plot."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from planecal.errors import DatasetError, PlanecalError
from planecal.temporal.checks import check_motion
from planecal.temporal.lag import DEFAULT_MAX_LAG_S, DEFAULT_STEP_S, MIN_SAMPLES, estimate_lag, split_lags
from planecal.temporal.plot import plot_alignment
from planecal.temporal.scanline import central_scan_line
from planecal.temporal.signals import tracker_position_signal, video_position_signal
from planecal.temporal.sweep import estimate_sweep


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
        Fan mask: for the line detector, and it gives the central scan line (default: the
        imaged region estimated from the frames, :func:`planecal.temporal.scanline.central_scan_line`).
    progress : callable(done, total), optional
        Called per video frame.

    Returns
    -------
    estimate : LagEstimate
        With ``scan_line``, ``motion`` (the checks below) and ``sweep`` (the scan lines'
        firing times, :func:`planecal.temporal.sweep.estimate_sweep`; None if it could not be
        estimated, with a warning).
    transform_used : str
        The stored or composed transform (e.g. ``"inv(ReferenceToTracker) @ ProbeToTracker"``).

    Raises
    ------
    planecal.errors.DegenerateConfigurationError
        The motion is not mostly perpendicular to the plane, or has fewer than 3 up-and-down
        cycles (:func:`planecal.temporal.checks.check_motion`).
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
    scan_line = central_scan_line(mask, video_seq.images)
    video = video_position_signal(video_seq.images, video_seq.timestamps, video_seq.image_valid, mask, progress,
                                  scan_line=scan_line)
    window = (np.nanmin(video_seq.timestamps) - max_lag_s, np.nanmax(video_seq.timestamps) + max_lag_s)
    tracker = tracker_position_signal(tracker_seq.timestamps, T, ok, direction=direction, time_range=window,
                                      reasons=reasons)
    est = estimate_lag(video, tracker, max_lag_s=max_lag_s, step_s=step_s,
                       n_video_frames=video_seq.n_frames, n_tracker_samples=tracker_seq.n_frames)
    good = ok & np.isfinite(tracker_seq.timestamps) & np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)
    order = np.flatnonzero(good)[np.argsort(tracker_seq.timestamps[good], kind="stable")]
    t_poses, poses = tracker_seq.timestamps[order], T[order]
    keep = np.concatenate([[True], np.diff(t_poses) > 0])
    t_poses, poses = t_poses[keep], poses[keep]
    motion = check_motion(est.video, tracker, t_poses, poses, est.tracker_lag_s)
    warnings = list(est.warnings) + list(motion.warnings)
    try:
        sweep = estimate_sweep(est.video, scan_line, tracker, t_poses, poses, est.tracker_lag_s, est.scale,
                               lag_options={"max_lag_s": max_lag_s, "step_s": step_s})
    except PlanecalError as exc:
        sweep = None
        warnings.append(f"the scan lines' firing times were not estimated: {exc}")
    return dataclasses.replace(est, scan_line=scan_line, sweep=sweep, motion=motion, warnings=warnings), how


def plus_video_local_time_offset_sec(tracker_lag_s: float) -> float:
    """The video device's ``LocalTimeOffsetSec`` that makes PLUS apply ``tracker_lag_s`` (the
    tracker's at 0): :func:`planecal.io.plus_config.video_local_time_offset_sec`, where the sign is
    derived from PlusLib."""
    from planecal.io.plus_config import video_local_time_offset_sec

    return float(video_local_time_offset_sec(tracker_lag_s))


def run_temporal(video, tracker, out, *, transform=None, max_lag_s=None, step_s=None, direction=None,
                 mask=None, progress=None):
    """Estimate the lag, write ``out`` (lag.json) and the plot beside it (same name, ``.png``).

    Parameters
    ----------
    video, tracker : str or Path
        PLUS files (may be the same file).
    out : str or Path
        The JSON written (atomically); must end in ``.json``.
    transform, max_lag_s, step_s, direction, progress
        As :func:`temporal_calibration` (None: the defaults).
    mask : str or Path or array_like (H, W), optional
        The fan mask (a PNG, nonzero inside, or an array); default: estimated from the frames.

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
    if isinstance(mask, (str, Path)):
        mask = _read_mask(mask, vseq.images.shape[1:])
    est, how = temporal_calibration(vseq, tseq, transform=transform, max_lag_s=max_lag, step_s=step,
                                    direction=direction, mask=mask, progress=progress)
    doc = {"format_version": 1, "video": Path(video).name, "tracker": Path(tracker).name, "transform": how}
    doc.update(est.to_dict())
    doc["plus_video_local_time_offset_sec"] = plus_video_local_time_offset_sec(est.tracker_lag_s)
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


def _read_mask(path, shape):
    import cv2

    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise DatasetError(f"--mask {path}: not a readable image")
    if m.shape != tuple(shape):
        raise DatasetError(f"--mask {path}: {m.shape[1]}x{m.shape[0]} px, the video's frames are "
                           f"{shape[1]}x{shape[0]} px")
    if not m.any():
        raise DatasetError(f"--mask {path}: every pixel is 0 (expected nonzero inside the imaged region)")
    return m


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


def summary_details(doc: dict) -> list[str]:
    """The scan line, its timing and the PLUS setting, a line each."""
    out = []
    sl, sw = doc.get("scan_line"), doc.get("scan_line_timing")
    if sl is not None:
        where = (f"column {sl['central_column_px']:.1f}" if sl["kind"] == "linear"
                 else f"angle {sl['lateral']:+.4f} rad from the apex ({sl['apex_px'][0]:.1f}, {sl['apex_px'][1]:.1f}) px")
        line = f"video signal: the echo's depth along the central scan line ({sl['kind']} probe, {where})"
        if sw is not None and sw["detected"]:
            line += (f"; scan lines fired from the {sw['first_line']} over {sw['sweep_s'] * 1000:.1f} "
                     f"± {sw['sweep_std_s'] * 1000:.1f} ms (the lag refers to the middle of the sweep)")
        elif sw is not None:
            ms = lambda x: "n/a" if x is None else f"{x * 1000:.1f}"  # noqa: E731
            line += f"; no sequential firing detected (sweep {ms(sw['sweep_s'])} ± {ms(sw['sweep_std_s'])} ms)"
        out.append(line)
    off = doc.get("plus_video_local_time_offset_sec")
    if off is not None:
        out.append(f"PLUS: add {off:+.4f} s to the video device's LocalTimeOffsetSec (a device's data sit at device time "
                   "+ LocalTimeOffsetSec; the tracker's unchanged)")
    return out
