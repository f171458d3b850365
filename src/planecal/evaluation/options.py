"""Options of the evaluation on the wire phantom (config section ``evaluation``)."""

from __future__ import annotations

from planecal.options import Options, section


@section("evaluation")
class EvaluationOptions(Options):
    """PRA on the wire phantom (descriptions in the schema).

    Attributes
    ----------
    depth_bands_mm : tuple of (lo, hi)
        The depth bands ``[lo, hi)`` of Table 1, mm along the point's scan line.
    speed_of_sound_correction : {"scanline", "scale", "none"}
        From the calibration medium to the validation medium
        (:func:`planecal.study.evaluate.sound_speed_correction`).
    speed_of_sound_axes : {"both", "axial"}
        ``scale`` only: which image scales change.
    """

    depth_bands_mm: tuple
    speed_of_sound_correction: str
    speed_of_sound_axes: str

    @property
    def bands(self) -> tuple[tuple[float, float], ...]:
        """The depth bands as ``(lo, hi)`` float pairs, mm."""
        return tuple((float(lo), float(hi)) for lo, hi in self.depth_bands_mm)
