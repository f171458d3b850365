"""Options of the tracking stage (config section ``tracking``)."""

from __future__ import annotations

from planecal.options import Options, section


@section("tracking")
class TrackingOptions(Options):
    """Checkerboard tracking (descriptions in the schema).

    Attributes
    ----------
    max_rms_px : float
        A frame whose board reprojection RMS (px) exceeds this is dropped.
    """

    max_rms_px: float
