"""Calibration with the plane's pose unknown: the plane is estimated jointly (11 unknowns).

See ``docs/unknown_plane.md``. Entry point: :func:`calibrate_unknown_plane`.
"""

from planecal.unknown_plane.model import PoseFrame
from planecal.unknown_plane.procedure import UnknownPlaneOutcome, calibrate_unknown_plane, frames_from_tracking

__all__ = ["PoseFrame", "UnknownPlaneOutcome", "calibrate_unknown_plane", "frames_from_tracking"]
