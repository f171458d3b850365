"""Unknown-plane calibration of frames acquired while moving: with the scan lines' firing times
when a lag document gives them, else with the check that the motion during a sweep is small
(the calibration's inliers refitted with a worst-case sweep modelled in either direction,
:func:`refit_inliers`: two Levenberg-Marquardt runs, not two more calibrations).

See :mod:`planecal.measurements.moving_frames` (the inputs and the record) and
:mod:`planecal.measurements.line_timing` (the correction).
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from planecal.errors import CalibrationFailedError
from planecal.measurements.line_timing import (
    calibrate_pose_frames_with_line_timing,
    corrected_pose_frames,
    pose_frames_measurements,
)
from planecal.measurements.moving_frames import applied_record, unmodelled_motion_check, worst_case_timing
from planecal.trust.verdict import with_warning
from planecal.unknown_plane.refine import refine_unknown_plane

log = logging.getLogger("planecal")

__all__ = ["calibrate_moving_dataset_frames", "calibrate_moving_pose_frames", "inlier_frames", "refit_inliers"]


def calibrate_moving_pose_frames(frames, calibrate, *, twists: dict, frame_times, images, lag=None,
                                 lag_applied_s: float | None = None, lag_source: str = "none", final=None,
                                 refine_points: str = "echo"):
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
    refine_points : {"echo", "endpoints"}
        What ``final`` fits (``refine.points``): the unmodelled-motion check refits the same
        points (:func:`refit_inliers`).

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
    inliers = inlier_frames(frames, up)

    def recalibrate(t):
        return refit_inliers(inliers, up, twists, t, refine_points=refine_points)

    warning, check = unmodelled_motion_check(pose_frames_measurements(frames, up.plane), twists, up.calibration,
                                             timing, sweep, recalibrate, uncertainty_mm=u.get("rms_mm"),
                                             image_size=(images.shape[2], images.shape[1]), lag=lag)
    rec["unmodelled_motion"] = check
    if warning is not None:
        up = replace(up, outcome=with_warning(up.outcome, warning))
    return _with_record(up, rec)


def inlier_frames(frames, up) -> list:
    """The frames of ``up``'s inliers (UnknownPlaneOutcome), each with its inlier candidate only."""
    keep = {int(f): int(c) for f, c, _ in up.outcome.inliers}
    out = []
    for f in frames:
        c = keep.get(int(f.id))
        if c is None:
            continue
        out.append(replace(f, segments=np.asarray(f.segments, float).reshape(-1, 2, 2)[c:c + 1],
                           points=list(f.points[c:c + 1])))
    return out


def refit_inliers(inliers, up, twists: dict, timing, *, refine_points: str = "echo"):
    """The calibration of ``up``'s inlier frames (:func:`inlier_frames`) corrected for the sweep
    ``timing``: Levenberg-Marquardt from ``up``'s calibration and plane on the points the final
    refinement fits (``refine_points``: ``echo``, or ``endpoints``), no new search among the
    candidates. What the unmodelled-motion check measures: how far modelling a sweep moves this
    calibration's fit.

    Raises
    ------
    CalibrationFailedError
        The refinement failed (the corrected points are degenerate).
    """
    fr = corrected_pose_frames(inliers, twists, up.calibration, up.plane, timing)
    if refine_points == "echo":
        pts = [f.points[0] if len(f.points) and len(f.points[0]) >= 2 else f.segments[0] for f in fr]
    elif refine_points == "endpoints":
        pts = [f.segments[0] for f in fr]
    else:
        raise ValueError(f"refine_points must be 'echo' or 'endpoints', got {refine_points!r}")
    try:
        return refine_unknown_plane(up.calibration, up.plane, [f.reference_from_marker for f in fr], pts).calibration
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise CalibrationFailedError(f"the refit with a sweep modelled failed: {exc}") from None


def _with_record(up, rec: dict):
    return replace(up, line_timing=rec)


def calibrate_moving_dataset_frames(frames, inputs, calibrate, *, final=None, refine_points: str = "echo"):
    """:func:`calibrate_moving_pose_frames` with the
    :class:`~planecal.measurements.moving_frames.MovingInputs` of a dataset sequence."""
    return calibrate_moving_pose_frames(frames, calibrate, twists=inputs.twists, frame_times=inputs.frame_times,
                                        images=inputs.images, lag=inputs.lag, lag_applied_s=inputs.lag_s,
                                        lag_source=inputs.lag_source, final=final, refine_points=refine_points)
