"""From the calibration medium to the validation medium: the speed-of-sound correction.

The calibration is made in water; the validation frames are taken in the wire phantom's
gel, where sound is faster. :class:`SoundSpeedCorrection` accounts for it, either as the
paper did (image scales times ``c_validation / c_calibration``, method ``"scale"``), or as
the scanner's physics has it (ranges along each scan line from the virtual apex, method
``"scanline"``; see :mod:`planecal.scan_geometry`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration
from planecal.evaluation.options import EvaluationOptions


def speed_of_sound_corrected(cal: Calibration, c_calibration: float, c_validation: float, axes: str = "both") -> Calibration:
    """The calibration for a medium with another speed of sound.

    A scanner converts echo time to distance with its own assumed speed, so every
    displayed distance along a scan line is off by ``c_medium / c_scanner``. Calibrated in
    one medium and used in another, the scales change by ``c_validation / c_calibration``:
    along both image axes for a curvilinear probe (scan lines fan out from the apex, so
    lateral positions scale with range too), along the rows only (``axes="axial"``) for a
    linear probe.
    """
    k = float(c_validation) / float(c_calibration)
    if axes == "both":
        return cal.with_scale(cal.scale * k)
    if axes == "axial":
        return cal.with_scale(cal.scale * np.array([1.0, k]))
    raise ValueError(f"axes must be 'both' or 'axial', got {axes!r}")


@dataclass(frozen=True)
class SoundSpeedCorrection:
    """From the calibration medium to the validation medium.

    Attributes
    ----------
    ratio : float
        ``c_validation / c_calibration``.
    method : {"scanline", "scale", "none"}
        ``scanline``: validation pixels are moved along their scan lines to where the same
        point shows in the calibration medium, then the calibration applies unchanged;
        ``scale``: the calibration's scales are multiplied by ``ratio`` (the paper);
        ``none``: no correction.
    geometry : ScanGeometry or None
        Needed by ``scanline``.
    axes : {"both", "axial"}
        ``scale`` only: which scales change (default: the schema's ``evaluation.speed_of_sound_axes``).
    """

    ratio: float
    method: str
    geometry: object | None = None
    axes: str = EvaluationOptions.speed_of_sound_axes

    def __post_init__(self):
        if self.method not in ("scanline", "scale", "none"):
            raise ValueError(f"speed-of-sound correction method must be scanline, scale or none, got {self.method!r}")
        if self.method == "scanline" and self.geometry is None:
            raise ValueError("the scanline speed-of-sound correction needs the scan geometry")

    def calibration(self, cal: Calibration) -> Calibration:
        """The calibration to apply to :meth:`to_calibration_image` pixels."""
        if self.method == "scale":
            return speed_of_sound_corrected(cal, 1.0, self.ratio, self.axes)
        return cal

    def to_calibration_image(self, uv) -> np.ndarray:
        """Validation-image pixels (..., 2) -> where they would show in the calibration medium."""
        return self.geometry.remap(uv, self.ratio) if self.method == "scanline" else np.asarray(uv, float)

    def to_validation_image(self, uv) -> np.ndarray:
        """Inverse of :meth:`to_calibration_image`."""
        return self.geometry.remap(uv, 1.0 / self.ratio) if self.method == "scanline" else np.asarray(uv, float)
