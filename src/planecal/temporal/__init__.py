"""Temporal calibration: the constant clock offset between a tracker and an ultrasound video.

- :mod:`~planecal.temporal.signals`: the video and tracker position signals;
- :mod:`~planecal.temporal.lag`: the lag that aligns them (:func:`estimate_lag`), and its spread;
- :mod:`~planecal.temporal.driver`: two PLUS recordings to ``lag.json`` (:func:`run_temporal`);
- :mod:`~planecal.temporal.plot`: the figure.
"""

from planecal.temporal.driver import run_temporal, temporal_calibration
from planecal.temporal.lag import LagEstimate, estimate_lag, split_half_lags, split_lags
from planecal.temporal.signals import PositionSignal, tracker_position_signal, video_position_signal

__all__ = ["LagEstimate", "PositionSignal", "estimate_lag", "run_temporal", "split_half_lags", "split_lags",
           "temporal_calibration", "tracker_position_signal", "video_position_signal"]
