"""The options of one calibration: RANSAC, refinement, the competing-model check, diagnostics,
the imaging model.

Each class is one section of the configuration (:mod:`planecal.options`: defaults and
descriptions in the configuration schema only). :class:`CalibrationOptions` bundles the five
that :func:`planecal.estimation.procedure.calibrate_sequence` takes, so that the pipeline's
all-frame calibration, its trials, the error budget, the methods study and
``planecal calibrate`` calibrate alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from planecal.errors import ConfigError
from planecal.imaging.options import ImagingModelOptions
from planecal.options import Options, section, unknown_key_message
from planecal.trust.options import DiagnosticsOptions


@section("ransac")
class RansacOptions(Options):
    """RANSAC (config section ``ransac``; :func:`planecal.robust.ransac`).

    Attributes
    ----------
    threshold_px : float
        Largest orthogonal distance (px) of an inlier's end points to its re-projected line.
    confidence : float
        Probability of having drawn an all-inlier sample when RANSAC stops.
    min_iterations, max_iterations : int
        Bounds on the number of minimal samples.
    seed : int
        Seed of the sampler; same inputs and seed, same result.
    batch_size : int
        Samples solved and scored per vectorised batch, at least.
    local_optimization : bool
        Refine whenever the best score improves (Gauss-Newton steps on the inliers).
    """

    threshold_px: float
    confidence: float
    min_iterations: int
    max_iterations: int
    seed: int
    batch_size: int
    local_optimization: bool


@section("refine")
class RefineOptions(Options):
    """The final Levenberg-Marquardt refinement (config section ``refine``).

    Attributes
    ----------
    points : {"echo", "endpoints"}
        What the final LM fits: each inlier's sub-pixel echo points, or its two end points.
    """

    points: str


@section("competing_models")
class CompetingOptions(Options):
    """The competing-model check (config section ``competing_models``;
    :func:`planecal.estimation.competing.check_competing`).

    Attributes
    ----------
    enabled : bool
    min_frame_fraction : float
        "Explains most of the frames": inlier frames of the second model, as a fraction of
        the frames given to RANSAC (0.5: half of them).
    min_offset_mm : float
        RMS distance of the points the two models map the inlier end points to, below which
        they are one surface (detections split in two, within the RANSAC threshold).
    """

    enabled: bool
    min_frame_fraction: float
    min_offset_mm: float


#: The configuration sections of :class:`CalibrationOptions`, by attribute.
CALIBRATION_SECTIONS = {"ransac": "ransac", "refine": "refine", "competing": "competing_models",
                        "diagnostics": "diagnostics", "imaging": "imaging_model"}


@dataclass(frozen=True)
class CalibrationOptions:
    """Everything :func:`~planecal.estimation.procedure.calibrate_sequence` is told.

    Examples
    --------
    >>> opts = CalibrationOptions.from_config({"ransac": {"threshold_px": 3.0}})
    >>> opts.ransac.threshold_px, opts.refine.points
    (3.0, 'echo')
    """

    ransac: RansacOptions = field(default_factory=RansacOptions)
    refine: RefineOptions = field(default_factory=RefineOptions)
    competing: CompetingOptions = field(default_factory=CompetingOptions)
    diagnostics: DiagnosticsOptions = field(default_factory=DiagnosticsOptions)
    imaging: ImagingModelOptions = field(default_factory=ImagingModelOptions)

    @classmethod
    def from_config(cls, config=None) -> CalibrationOptions:
        """From a whole configuration mapping (its ``ransac``, ``refine``, ``competing_models``,
        ``diagnostics`` and ``imaging_model`` sections; other sections are ignored, unknown keys
        within these five refused)."""
        config = dict(config or {})
        return cls(
            ransac=RansacOptions.from_config(config.get("ransac")),
            refine=RefineOptions.from_config(config.get("refine")),
            competing=CompetingOptions.from_config(config.get("competing_models")),
            diagnostics=DiagnosticsOptions.from_config(config.get("diagnostics")),
            imaging=ImagingModelOptions.from_config(config.get("imaging_model")),
        )

    def replace(self, **changes) -> CalibrationOptions:
        """A copy with options changed by section: ``replace(ransac={"seed": 3})``."""
        kw = {}
        for name, values in changes.items():
            if name not in CALIBRATION_SECTIONS:
                raise ConfigError(unknown_key_message("calibration options", name, CALIBRATION_SECTIONS))
            current = getattr(self, name)
            kw[name] = values if isinstance(values, Options) else current.replace(**values)
        return CalibrationOptions(**{**{k: getattr(self, k) for k in CALIBRATION_SECTIONS}, **kw})

    def to_dict(self) -> dict:
        """JSON-ready, keyed by configuration section."""
        return {sec: getattr(self, attr).to_dict() for attr, sec in CALIBRATION_SECTIONS.items()}
