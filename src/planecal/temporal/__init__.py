"""Temporal calibration: the constant clock offset between a tracker and an ultrasound video.

- :mod:`~planecal.temporal.signals`: the video and tracker position signals;
- :mod:`~planecal.temporal.lag`: the lag that aligns them (:func:`estimate_lag`), and its spread;
- :mod:`~planecal.temporal.driver`: two PLUS recordings to ``lag.json`` (:func:`run_temporal`);
- :mod:`~planecal.temporal.plot`: the figure.
"""

from planecal import lazy_exports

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


# re-exports are imported on first use (planecal.lazy_exports)
__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = sorted(_EXPORTS)
