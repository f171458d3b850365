"""Accuracy of a calibration.

- :mod:`~planecal.evaluation.pra`: point reconstruction accuracy (PRA) on a wire phantom and
  the reprojection error;
- :mod:`~planecal.evaluation.sound_speed`: from the calibration medium to the validation
  medium (the scan-line remap, or the paper's scaling);
- :mod:`~planecal.evaluation.bands`: the depth bands of the tables;
- :mod:`~planecal.evaluation.accuracy`: error against a reference or ground-truth calibration;
- :mod:`~planecal.evaluation.quality`: quality of the measurements (tracking, candidates, wires).
"""

from planecal.evaluation.accuracy import CalibrationError, calibration_error, mean_std
from planecal.evaluation.bands import (
    DEFAULT_BANDS_MM,
    band_column,
    band_columns,
    band_label,
    band_labels,
    beyond_label,
    depth_band_labels,
)
from planecal.evaluation.pra import PRAResult, point_errors, pra
from planecal.evaluation.sound_speed import SoundSpeedCorrection, speed_of_sound_corrected

__all__ = [
    "DEFAULT_BANDS_MM",
    "CalibrationError",
    "PRAResult",
    "SoundSpeedCorrection",
    "band_column",
    "band_columns",
    "band_label",
    "band_labels",
    "beyond_label",
    "calibration_error",
    "depth_band_labels",
    "mean_std",
    "point_errors",
    "pra",
    "speed_of_sound_corrected",
]
