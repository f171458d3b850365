"""The all-frame calibration of a dataset sequence acquired while moving (a PLUS source): with
the scan lines' firing times when ``plus.lag_document`` gives them, else with the check that
the frames' motion during a sweep does not bias the calibration beyond its uncertainty.

The marker's velocity at each frame comes from the tracker samples the frames' poses were
interpolated from (:func:`planecal.measurements.moving_frames.frame_twists`). Sequences with
frames listed one by one have no time stamps: they are calibrated as before, with no record.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planecal.estimation.procedure import calibrate_sequence
from planecal.measurements.line_timing import calibrate_with_line_timing, corrected_sequence
from planecal.measurements.moving_frames import (
    applied_record,
    frame_twists,
    read_lag_document,
    unmodelled_motion_check,
    worst_case_timing,
)
from planecal.trust.verdict import with_warning

log = logging.getLogger("planecal.estimation")

__all__ = ["MovingInputs", "calibrate_moving_sequence", "moving_inputs"]


@dataclass(frozen=True, eq=False)
class MovingInputs:
    """What the firing-time model needs of a PLUS-sourced sequence.

    Attributes
    ----------
    twists : dict
        Frame id -> the marker's velocity (6,) at the frame's reference time.
    frame_times : (F,) ndarray
        Tracker times of the frames' central scan lines (stamp + lag), s.
    images : (N, H, W) ndarray
        The video's frames (the scan lines' extent).
    lag : LagDocument or None
    lag_s : float
        The tracker lag the poses were interpolated with.
    lag_source : str
    """

    twists: dict
    frame_times: np.ndarray
    images: np.ndarray
    lag: object
    lag_s: float
    lag_source: str


def moving_inputs(ds, tracking, name: str) -> MovingInputs | None:
    """The :class:`MovingInputs` of sequence ``name`` (None without a PLUS source)."""
    from planecal.io.plus import read_sequence
    from planecal.io.plus_transforms import resolve_transform

    seq = ds.sequences[name]
    src = seq.plus
    if src is None:
        return None
    video = read_sequence(Path(src.file))
    tracker = video if src.tracker is None else read_sequence(Path(src.tracker))
    T, ok, _, _ = resolve_transform(tracker, src.transform)
    track = tracking.sequences[name]
    lag_s = float(track.tracker_lag_s or 0.0)
    lag = read_lag_document(src.lag_document) if src.lag_document is not None else None
    if isinstance(src.tracker_lag_s, (int, float)):
        source = "dataset.yaml plus.tracker_lag_s"
    elif src.tracker_lag_s == "estimate":
        source = "estimated from the recording"
    elif lag is not None:
        source = "lag document"
    else:
        source = "none (0)" if src.tracker is not None else "none: the recording's own pairing"
    times = {f.id: float(video.timestamps[f.plus_index]) + lag_s for f in track.frames if f.plus_index is not None}
    twists = frame_twists(tracker.timestamps[ok], T[ok], times)
    return MovingInputs(twists, np.array(list(times.values()), float), video.images, lag, lag_s, source)


def calibrate_moving_sequence(meas, ds, tracking, name: str, *, options, declared=None):
    """Calibrate sequence ``name`` of a dataset from all its frames, modelling the scan lines'
    firing times when the dataset gives them (``plus.lag_document``).

    Parameters
    ----------
    meas : SequenceMeasurements
    ds, tracking
        The dataset and its tracking (the PLUS source, the lag applied).
    options : CalibrationOptions
    declared : optional
        For :func:`~planecal.estimation.procedure.calibrate_sequence`.

    Returns
    -------
    outcome : CalibrationOutcome
        With a warning when frames moved during a worst-case sweep that is not modelled by
        more than the calibration's uncertainty can absorb
        (:func:`~planecal.measurements.moving_frames.unmodelled_motion_check`).
    record : dict or None
        The calibration document's ``line_timing`` entry (None for frames without time stamps).
    """
    def final(m):
        return calibrate_sequence(m, options=options, declared=declared)

    inputs = moving_inputs(ds, tracking, name)
    if inputs is None:
        return final(meas), None
    quick_options = options.replace(diagnostics={"uncertainty": False}, competing={"enabled": False})

    def quick(m):
        return calibrate_sequence(m, options=quick_options)

    lag = inputs.lag
    if lag is not None and lag.timing is not None:
        out, report = calibrate_with_line_timing(meas, inputs.twists, lag.timing, quick, final=final)
        log.info("%s: scan-line timing applied (%s): %d of %d frames moved more than %.2g mm during their sweep",
                 name, lag.path.name, report["frames_over_tolerance"], report["frames"], report["tolerance_mm"])
        return out, applied_record(lag, inputs.lag_s, report, lag_source=inputs.lag_source)
    out = final(meas)
    rec = applied_record(lag, inputs.lag_s, None, lag_source=inputs.lag_source)
    if not inputs.twists:
        rec["unmodelled_motion"] = None
        return out, rec
    timing, sweep = worst_case_timing(inputs.frame_times, inputs.images)
    pe = (out.uncertainty or {}).get("point_error_mm") or {}

    def recalibrate(t):
        return quick(corrected_sequence(meas, inputs.twists, out.calibration, t)).calibration

    image_size = meas.image_size or (inputs.images.shape[2], inputs.images.shape[1])
    warning, check = unmodelled_motion_check(meas, inputs.twists, out.calibration, timing, sweep, recalibrate,
                                             uncertainty_mm=pe.get("p50"), image_size=image_size, lag=lag)
    rec["unmodelled_motion"] = check
    return (with_warning(out, warning) if warning else out), rec
