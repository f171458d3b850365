"""Tracking: camera intrinsics, checkerboard poses, and the phantom geometry in the marker frame.

Array-level functions (scikit-image style)::

    corners = detect_board(image, board)            # (rows*columns, 2) canonical order, or None
    intr = calibrate_intrinsics(images, board)      # Intrinsics(matrix, distortion, rms_px, used, dropped)
    pose = estimate_pose(corners, board, intr)      # Pose(camera_from_marker (4,4), rms_px, n_points)

Dataset-level driver::

    result = track_dataset(dataset)                 # TrackingResult (JSON: save/load, to_dict/from_dict)
"""

from planecal import lazy_exports

_EXPORTS = {
    "canonical_order": "planecal.tracking.board",
    "detect_board": "planecal.tracking.board",
    "find_board": "planecal.tracking.board",
    "refine_corners": "planecal.tracking.board",
    "DEFAULT_MAX_RMS_PX": "planecal.tracking.driver",
    "track_dataset": "planecal.tracking.driver",
    "Intrinsics": "planecal.tracking.intrinsics",
    "calibrate_intrinsics": "planecal.tracking.intrinsics",
    "Pose": "planecal.tracking.pose",
    "estimate_pose": "planecal.tracking.pose",
    "reprojection_residuals": "planecal.tracking.pose",
    "FrameTrack": "planecal.tracking.result",
    "PhantomPose": "planecal.tracking.result",
    "SequenceTrack": "planecal.tracking.result",
    "TrackingResult": "planecal.tracking.result",
}


# re-exports are imported on first use (planecal.lazy_exports)
__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = sorted(_EXPORTS)
