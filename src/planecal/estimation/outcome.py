"""The result of one sequence's calibration (:class:`CalibrationOutcome`) and its JSON form.

Its own module so that what only reads or writes calibration documents (the evaluation, the
reports, the Rerun recordings) does not import the estimation code and its compiled kernels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planecal.calibration import PARAM_NAMES, Calibration

__all__ = ["CalibrationOutcome"]


@dataclass(frozen=True)
class CalibrationOutcome:
    """A calibration with its uncertainty and the measurements it used.

    Attributes
    ----------
    calibration : Calibration
    covariance : ndarray, shape (8, 8)
        Over ``(rotvec (rad), t (mm), ax, ay)``.
    rms_px : float
        RMS point-line distance of the refinement.
    threshold_px : float
    frames_used : list of int
        The frames given to RANSAC.
    inlier_frames : list of int
    inliers : list of (frame id, candidate index, plane index)
    iterations : int
        RANSAC samples drawn.
    n_measurements : int
        (candidate, plane) pairs given to RANSAC.
    confident : bool
        RANSAC reached its confidence before ``max_iterations``.
    warnings : tuple of str
        Reasons to distrust the result (see :func:`planecal.trust.verdict.plausibility_warnings`).
    diagnostics : dict
        JSON-ready checks of the calibration (observability, competing models, goodness of
        fit, ...), written as ``diagnostics`` in the calibration document.
    uncertainty : dict or None
        JSON-ready misfit-aware uncertainty (method, per-parameter std, mapped-point error),
        written as ``uncertainty`` when computed.
    initial : Calibration or None
        The model the LM refinement started from: RANSAC's, or the competing model the
        physics favours (not written to the document).
    sensitivity : dict or None
        How far the calibration moves per stated error of each declared number
        (:func:`planecal.trust.sensitivity.sensitivity`), written as ``sensitivity`` when
        computed (``calibrate_sequence(..., declared=...)``).
    imaging : planecal.imaging.model.ImagingModel or None
        How the images were formed and which speed of sound :attr:`calibration` is for; written
        as ``imaging_model`` with the ``media`` section (the calibration for the imaging medium,
        which is what is exported, and for the calibration medium). None for measurements that
        do not say (synthetic ones): the calibration is then for the measurements as given.
    """

    calibration: Calibration
    covariance: np.ndarray
    rms_px: float
    threshold_px: float
    frames_used: list
    inlier_frames: list
    inliers: list
    iterations: int
    n_measurements: int
    confident: bool = True
    warnings: tuple = ()
    diagnostics: dict = field(default_factory=dict)
    uncertainty: dict | None = None
    initial: Calibration | None = None
    sensitivity: dict | None = None
    imaging: object = None

    @property
    def std(self) -> np.ndarray:
        """Standard deviations (8,) of ``(rotvec, t, ax, ay)``."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0, None))

    def to_dict(self) -> dict:
        d = self.calibration.to_dict()
        d.update(
            covariance=self.covariance.tolist(),
            std={k: float(v) for k, v in zip(PARAM_NAMES, self.std)},
            rms_px=float(self.rms_px),
            threshold_px=float(self.threshold_px),
            frames_used=[int(i) for i in self.frames_used],
            inlier_frames=[int(i) for i in self.inlier_frames],
            inliers=[[int(a), int(b), int(c)] for a, b, c in self.inliers],
            ransac_iterations=int(self.iterations),
            n_measurements=int(self.n_measurements),
            ransac_confident=bool(self.confident),
            warnings=list(self.warnings),
        )
        if self.diagnostics:
            d["diagnostics"] = self.diagnostics
        if self.uncertainty is not None:
            d["uncertainty"] = self.uncertainty
        if self.sensitivity is not None:
            d["sensitivity"] = self.sensitivity
        if self.imaging is not None:
            d["imaging_model"] = self.imaging.to_dict()
            d["media"] = self.imaging.media(self.calibration, self.covariance)
        return d

    @property
    def exported(self) -> Calibration:
        """The calibration for the imaging medium: what PLUS and 3D Slicer are given (the
        estimate itself when it is for that medium, or when the imaging model is not known)."""
        if self.imaging is None:
            return self.calibration
        return self.imaging.for_medium(self.calibration, self.imaging.imaging_speed).calibration

    def with_imaging_speed(self, speed: float) -> CalibrationOutcome:
        """The same outcome exported for an imaging medium of ``speed`` m/s."""
        from dataclasses import replace

        if self.imaging is None:
            raise ValueError("this calibration does not record its imaging model: it cannot be converted to another medium")
        return replace(self, imaging=self.imaging.with_imaging_speed(speed))

    @classmethod
    def from_dict(cls, d: dict) -> CalibrationOutcome:
        return cls(
            calibration=Calibration.from_dict(d),
            covariance=np.asarray(d["covariance"], float),
            rms_px=float(d["rms_px"]),
            threshold_px=float(d["threshold_px"]),
            frames_used=list(d["frames_used"]),
            inlier_frames=list(d["inlier_frames"]),
            inliers=[tuple(x) for x in d["inliers"]],
            iterations=int(d["ransac_iterations"]),
            n_measurements=int(d["n_measurements"]),
            confident=bool(d.get("ransac_confident", True)),
            warnings=tuple(d.get("warnings", ())),
            diagnostics=dict(d.get("diagnostics", {})),
            uncertainty=d.get("uncertainty"),
            sensitivity=d.get("sensitivity"),
            imaging=_imaging(d.get("imaging_model")),
        )


def _imaging(d):
    if not d:
        return None
    from planecal.imaging.model import ImagingModel

    return ImagingModel.from_dict(d)
