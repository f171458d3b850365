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
from planecal.measurements.moving_frames import applied_record, frame_twists, unmodelled_motion_check, worst_case_timing
from planecal.trust.verdict import with_warning

log = logging.getLogger("planecal")

__all__ = ["calibrate_moving_pose_frames"]


def calibrate_moving_pose_frames(frames, calibrate, *, times, poses, frame_times: dict, images, lag=None,
                                 lag_applied_s: float | None = None, lag_source: str = "none", final=None):
    """Calibrate unknown-plane frames, modelling the scan lines' firing times when ``lag`` has them.

    Parameters
    ----------
    frames : list of PoseFrame
    calibrate : callable(frames) -> UnknownPlaneOutcome
        The procedure of the intermediate passes; ``final`` (default ``calibrate``) the last.
    times : (N,) ; poses : (N, 4, 4)
        The tracker samples (``reference_from_marker``) the frames' poses come from.
    frame_times : dict
        Frame id -> tracker time of its central scan line (stamp + the tracker lag applied).
    images : (N, H, W)
        The frames (the scan lines' extent for the worst-case sweep).
    lag : planecal.measurements.moving_frames.LagDocument, optional
    lag_applied_s : float, optional
        The tracker lag the poses were paired with (recorded).
    lag_source : str
        Where that lag came from (recorded).

    Returns
    -------
    up : UnknownPlaneOutcome
        With a warning when frames moved by more than the tolerance during a worst-case sweep
        that was not modelled.
    record : dict
        The calibration document's ``line_timing`` entry.
    """
    final = calibrate if final is None else final
    twists = frame_twists(times, poses, frame_times)
    if lag is not None and lag.timing is not None:
        up, report = calibrate_pose_frames_with_line_timing(frames, twists, lag.timing, calibrate, final=final)
        log.info("scan-line timing applied (%s): %d of %d frames moved more than %.2g mm during their sweep",
                 lag.path.name, report["frames_over_tolerance"], report["frames"], report["tolerance_mm"])
        return up, applied_record(lag, lag_applied_s, report, lag_source=lag_source)
    up = final(frames)
    rec = applied_record(lag, lag_applied_s, None, lag_source=lag_source)
    if not twists:
        rec["unmodelled_motion"] = None
        return up, rec
    timing, sweep = worst_case_timing(np.asarray(list(frame_times.values()), float), images)
    u = (up.outcome.uncertainty or {}).get("mapped_point_std_mm") or {}

    def recalibrate(t):
        return calibrate(corrected_pose_frames(frames, twists, up.calibration, up.plane, t)).calibration

    warning, check = unmodelled_motion_check(pose_frames_measurements(frames, up.plane), twists, up.calibration,
                                             timing, sweep, recalibrate, uncertainty_mm=u.get("rms_mm"),
                                             image_size=(images.shape[2], images.shape[1]), lag=lag)
    rec["unmodelled_motion"] = check
    if warning is not None:
        up = replace(up, outcome=with_warning(up.outcome, warning))
    return up, rec
