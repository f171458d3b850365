"""Calibration with the plane's pose unknown: the plane is estimated jointly (11 unknowns).

See ``docs/unknown_plane.md``. Entry point: :func:`calibrate_unknown_plane`. The names are
re-exported lazily: importing one module (the report's, which reads calibration documents) does
not load the compiled normal search.
"""

from planecal import lazy_exports

_EXPORTS = {
    "PoseFrame": "planecal.unknown_plane.model",
    "UnknownPlaneOutcome": "planecal.unknown_plane.procedure",
    "calibrate_unknown_plane": "planecal.unknown_plane.procedure",
    "frames_from_tracking": "planecal.unknown_plane.procedure",
}

__all__ = list(_EXPORTS)
__getattr__ = lazy_exports(__name__, _EXPORTS)
