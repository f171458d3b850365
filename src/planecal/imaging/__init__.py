"""The scanner's image formation in the model, and the calibration for each medium and depth.

- :mod:`~planecal.imaging.model`: :class:`ImagingModel`: which speed of sound a calibration is
  estimated for, and how recorded echoes are moved to that display (the scan-geometry model) or
  left as recorded (the paper's 8-DOF model);
- :mod:`~planecal.imaging.media`: the 8-DOF calibration for images taken at another speed;
- :mod:`~planecal.imaging.transfer`: the same probe's calibration at another depth or zoom;
- :mod:`~planecal.imaging.options`: :class:`ImagingModelOptions` (config section ``imaging_model``).
"""

from planecal import lazy_exports

_EXPORTS = {
    "ImagingModel": "planecal.imaging.model",
    "ImagingModelOptions": "planecal.imaging.options",
    "MediumCalibration": "planecal.imaging.media",
    "calibration_for_medium": "planecal.imaging.media",
    "imaging_model_for": "planecal.imaging.model",
}


# re-exports are imported on first use (planecal.lazy_exports)
__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = sorted(_EXPORTS)
