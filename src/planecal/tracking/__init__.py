"""Tracking: camera intrinsics, checkerboard poses, and the phantom geometry in the marker frame.

Array-level functions (scikit-image style)::

    corners = detect_board(image, board)            # (rows*columns, 2) canonical order, or None
    intr = calibrate_intrinsics(images, board)      # Intrinsics(matrix, distortion, rms_px, used, dropped)
    pose = estimate_pose(corners, board, intr)      # Pose(camera_from_marker (4,4), rms_px, n_points)

Dataset-level driver::

    result = track_dataset(dataset)                 # TrackingResult (JSON: save/load, to_dict/from_dict)
"""

from planecal.tracking.board import canonical_order, detect_board, find_board, refine_corners
from planecal.tracking.driver import DEFAULT_MAX_RMS_PX, track_dataset
from planecal.tracking.intrinsics import Intrinsics, calibrate_intrinsics
from planecal.tracking.pose import Pose, estimate_pose, reprojection_residuals
from planecal.tracking.result import FrameTrack, PhantomPose, SequenceTrack, TrackingResult

__all__ = [
    "DEFAULT_MAX_RMS_PX",
    "FrameTrack",
    "Intrinsics",
    "PhantomPose",
    "Pose",
    "SequenceTrack",
    "TrackingResult",
    "calibrate_intrinsics",
    "canonical_order",
    "detect_board",
    "estimate_pose",
    "find_board",
    "refine_corners",
    "reprojection_residuals",
    "track_dataset",
]
