"""Options of the checks of a calibration (config section ``diagnostics``)."""

from __future__ import annotations

from planecal.options import Options, section


@section("diagnostics")
class DiagnosticsOptions(Options):
    """The checks of every calibration (:func:`planecal.trust.assess.assess`).

    Attributes
    ----------
    tolerance_mm : float
        Mapped-point std (mm, RMS over the image) above which a direction of the calibration is
        not determined (noise-only std: refused) or poorly determined (jackknife std: warned).
        1 mm is the order of the PRA a freehand 3D system is used at.
    tracking_noise_mm : float
        Tracking error at the image along the plane normal (mm, RMS per frame) that the
        goodness of fit allows besides the segmentation's scatter. Camera tracking of the 10 mm
        probe board: the solvePnP pose error of the simulator's corners (0.18 mm, 0.033 deg
        median) moves a point 100-200 mm from the board by ~0.1-0.2 mm; 0.25 for an optical
        tracker specified at 0.25 mm RMS (e.g. NDI Polaris).
    uncertainty : bool
        Compute the jackknife (misfit-aware) uncertainty.
    """

    tolerance_mm: float
    tracking_noise_mm: float
    uncertainty: bool


#: The schema's defaults, for functions called outside a configured calibration.
TOLERANCE_MM = DiagnosticsOptions().tolerance_mm
TRACKING_NOISE_MM = DiagnosticsOptions().tracking_noise_mm
