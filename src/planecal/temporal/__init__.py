"""Temporal calibration: the constant clock offset between a tracker and an ultrasound video.

- :mod:`~planecal.temporal.signals`: the video and tracker position signals;
- :mod:`~planecal.temporal.lag`: the lag that aligns them (:func:`estimate_lag`), and its spread;
- :mod:`~planecal.temporal.driver`: two PLUS recordings to ``lag.json`` (:func:`run_temporal`);
- :mod:`~planecal.temporal.plot`: the figure.
"""

_EXPORTS = {
    "run_temporal": "planecal.temporal.driver",
    "temporal_calibration": "planecal.temporal.driver",
    "LagEstimate": "planecal.temporal.lag",
    "estimate_lag": "planecal.temporal.lag",
    "split_half_lags": "planecal.temporal.lag",
    "split_lags": "planecal.temporal.lag",
    "PositionSignal": "planecal.temporal.signals",
    "tracker_position_signal": "planecal.temporal.signals",
    "video_position_signal": "planecal.temporal.signals",
}


def __getattr__(name: str):
    # re-exports are imported on first use, so that importing one submodule of this package
    # does not import the others (and the packages they import: no cycle through __init__)
    if name in _EXPORTS:
        from importlib import import_module

        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = sorted(_EXPORTS)
