"""Unknown-plane calibration of frames acquired while moving: with the scan lines' firing times
when a lag document gives them, else with the check that the motion during a sweep is small.

See :mod:`planecal.measurements.moving_frames` (the inputs and the record) and
:mod:`planecal.measurements.line_timing` (the correction).
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from planecal.measurements.line_timing import (
    calibrate_pose_frames_with_line_timing,
    corrected_pose_frames,
    pose_frames_measurements,
)
from planecal.measurements.moving_frames import applied_record, unmodelled_motion_check, worst_case_timing
from planecal.trust.verdict import with_warning

log = logging.getLogger("planecal")

__all__ = ["calibrate_moving_dataset_frames", "calibrate_moving_pose_frames"]


def calibrate_moving_pose_frames(frames, calibrate, *, twists: dict, frame_times, images, lag=None,
                                 lag_applied_s: float | None = None, lag_source: str = "none", final=None):
    """Calibrate unknown-plane frames, modelling the scan lines' firing times when ``lag`` has them.

    Parameters
    ----------
    frames : list of PoseFrame
    calibrate : callable(frames) -> UnknownPlaneOutcome
        The procedure of the intermediate passes; ``final`` (default ``calibrate``) the last.
    twists : dict
        Frame id -> the marker's velocity (6,) at the frame's reference time
        (:func:`~planecal.measurements.moving_frames.frame_twists`).
    frame_times : (F,)
        The frames' times, s (their interval bounds the worst-case sweep).
    images : (N, H, W)
        The frames (the scan lines' extent for the worst-case sweep).
    lag : planecal.measurements.moving_frames.LagDocument, optional
    lag_applied_s : float, optional
        The tracker lag the poses were paired with (recorded).
    lag_source : str
        Where that lag came from (recorded).

    Returns
    -------
    UnknownPlaneOutcome
        With ``line_timing`` (the calibration document's entry), and a warning when frames
        moved during a worst-case sweep that was not modelled by more than the calibration's
        uncertainty can absorb.
    """
    final = calibrate if final is None else final
    if lag is not None and lag.timing is not None:
        up, report = calibrate_pose_frames_with_line_timing(frames, twists, lag.timing, calibrate, final=final)
        log.info("scan-line timing applied (%s): %d of %d frames moved more than %.2g mm during their sweep",
                 lag.path.name, report["frames_over_tolerance"], report["frames"], report["tolerance_mm"])
        return _with_record(up, applied_record(lag, lag_applied_s, report, lag_source=lag_source))
    up = final(frames)
    rec = applied_record(lag, lag_applied_s, None, lag_source=lag_source)
    if not twists:
        rec["unmodelled_motion"] = None
        return _with_record(up, rec)
    timing, sweep = worst_case_timing(np.asarray(frame_times, float), images)
    u = (up.outcome.uncertainty or {}).get("mapped_point_std_mm") or {}

    def recalibrate(t):
        return calibrate(corrected_pose_frames(frames, twists, up.calibration, up.plane, t)).calibration

    warning, check = unmodelled_motion_check(pose_frames_measurements(frames, up.plane), twists, up.calibration,
                                             timing, sweep, recalibrate, uncertainty_mm=u.get("rms_mm"),
                                             image_size=(images.shape[2], images.shape[1]), lag=lag)
    rec["unmodelled_motion"] = check
    if warning is not None:
        up = replace(up, outcome=with_warning(up.outcome, warning))
    return _with_record(up, rec)


def _with_record(up, rec: dict):
    return replace(up, line_timing=rec)


def calibrate_moving_dataset_frames(frames, inputs, calibrate, *, final=None):
    """:func:`calibrate_moving_pose_frames` with the
    :class:`~planecal.measurements.moving_frames.MovingInputs` of a dataset sequence."""
    return calibrate_moving_pose_frames(frames, calibrate, twists=inputs.twists, frame_times=inputs.frame_times,
                                        images=inputs.images, lag=inputs.lag, lag_applied_s=inputs.lag_s,
                                        lag_source=inputs.lag_source, final=final)
