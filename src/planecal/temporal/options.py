"""Options of one temporal calibration (an entry of the config list ``temporal``)."""

from __future__ import annotations

from planecal.options import Options, section


@section("temporal[]")
class TemporalOptions(Options):
    """One pair of PLUS streams whose tracker lag the pipeline estimates (descriptions in the schema).

    Attributes
    ----------
    name : str
        Report folder name (``reports/<name>/lag.json``).
    video, tracker : str
        PLUS files with the images and with the poses (may be the same file).
    transform : str or None
        The probe's pose (``<From>To<To>``); None: ``ProbeToReference``.
    max_lag_s : float
        Lags searched: ``[-max_lag_s, max_lag_s]``.
    """

    name: str
    video: str
    tracker: str
    transform: str | None
    max_lag_s: float
