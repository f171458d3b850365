"""The imaging model's options (config section ``imaging_model``; defaults in the schema)."""

from __future__ import annotations

from planecal.options import Options, section


@section("imaging_model")
class ImagingModelOptions(Options):
    """Which image formation the calibration models (:mod:`planecal.imaging.model`).

    Attributes
    ----------
    kind : {"scan_geometry", "affine"}
        ``scan_geometry``: the calibration for the scanner's own speed, the recorded echoes
        moved along their scan lines; ``affine``: the paper's 8-DOF fit of the echoes as
        recorded (the calibration for the calibration medium).
    """

    kind: str
