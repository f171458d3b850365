"""Options of the unknown-plane calibration (config sections ``ransac``, ``refine``, ``unknown_plane``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from planecal.estimation.options import RansacOptions, RefineOptions
from planecal.imaging.options import ImagingModelOptions
from planecal.options import Options, section


@section("unknown_plane")
class UnknownPlaneOptions(Options):
    """The unknown-plane calibration's own options (config section ``unknown_plane``).

    Attributes
    ----------
    sample_frames : int
        Frames per RANSAC hypothesis (the normal search needs at least 6).
    repeatability_halves : int
        Random halves of the frames calibrated from scratch for the split-half repeatability.
    repeatability_points_per_line : int
        Evenly spaced echo points per line kept in each half's refinement.
    repeatability_min_iterations : int
        RANSAC's minimum samples in each half.
    max_point_std_mm : float
        Refuse when the frame jackknife puts the reconstructed points' std above this (mm).
    min_iterations, max_iterations : int
        RANSAC's bounds on hypotheses (each one is a normal search, far costlier than a
        known-plane sample: ``ransac.min_iterations`` and ``max_iterations`` do not apply).
    """

    sample_frames: int
    repeatability_halves: int
    repeatability_points_per_line: int
    repeatability_min_iterations: int
    max_point_std_mm: float
    min_iterations: int
    max_iterations: int


@dataclass(frozen=True)
class PlaneUnknownOptions:
    """Everything :func:`~planecal.unknown_plane.procedure.calibrate_unknown_plane` is told.

    ``ransac`` gives the threshold, seed and confidence; ``unknown_plane`` the sample size and
    the iteration bounds; ``refine.points`` what the final LM fits; ``imaging`` the imaging model
    (the dataset's frames are moved to the scanner's display before they reach
    :func:`~planecal.unknown_plane.procedure.calibrate_unknown_plane`).
    """

    ransac: RansacOptions = field(default_factory=RansacOptions)
    refine: RefineOptions = field(default_factory=RefineOptions)
    unknown_plane: UnknownPlaneOptions = field(default_factory=UnknownPlaneOptions)
    imaging: ImagingModelOptions = field(default_factory=ImagingModelOptions)

    @classmethod
    def from_config(cls, config=None) -> PlaneUnknownOptions:
        """From a whole configuration mapping (its ``ransac``, ``refine``, ``unknown_plane`` and
        ``imaging_model`` sections; unknown keys within them refused)."""
        config = dict(config or {})
        return cls(RansacOptions.from_config(config.get("ransac")), RefineOptions.from_config(config.get("refine")),
                   UnknownPlaneOptions.from_config(config.get("unknown_plane")),
                   ImagingModelOptions.from_config(config.get("imaging_model")))

    def replace(self, *, ransac=None, refine=None, unknown_plane=None, imaging=None) -> PlaneUnknownOptions:
        """A copy with options changed by section: ``replace(ransac={"seed": 3})``."""
        return PlaneUnknownOptions(self.ransac if ransac is None else self.ransac.replace(**ransac),
                                   self.refine if refine is None else self.refine.replace(**refine),
                                   self.unknown_plane if unknown_plane is None
                                   else self.unknown_plane.replace(**unknown_plane),
                                   self.imaging if imaging is None else self.imaging.replace(**imaging))
