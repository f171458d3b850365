"""The calibration procedure on one sequence: RANSAC over all candidates, then LM.

Used by the pipeline (the all-frame calibration and every trial) and by
``planecal calibrate``. Paper sections 5.2 and 5.3.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from planecal.calibration import PARAM_NAMES, Calibration
from planecal.errors import DegenerateConfigurationError, InsufficientMeasurementsError
from planecal.estimation.competing import check_competing
from planecal.estimation.options import CalibrationOptions
from planecal.estimation.ransac import ransac
from planecal.estimation.refine import refine
from planecal.measurements.plane_lines import SequenceMeasurements
from planecal.trust.assess import assess
from planecal.trust.competing import judge_competitor
from planecal.trust.conditions import explain_measurements
from planecal.trust.declared_checks import check_declared
from planecal.trust.motion import known_plane_motion, require_motion
from planecal.trust.verdict import consistency_verdict, plausibility_warnings, verdict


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
        Reasons to distrust the result (see :func:`plausibility_warnings`).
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
        return d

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
        )


def calibrate_sequence(meas: SequenceMeasurements, frame_ids=None, *, options: CalibrationOptions | None = None,
                       solver=None, sample_size: int = 4, declared=None) -> CalibrationOutcome:
    """RANSAC + LM calibration from the candidates of the chosen frames, with its diagnostics.

    Parameters
    ----------
    meas : SequenceMeasurements
        The sequence's measurements; its ``nominal_spacing_mm`` (the scale plausibility check)
        and ``image_size`` (the image over which mapped-point errors are judged; default the
        points' extent) are used when present.
    frame_ids : sequence of int, optional
        Frames to use (default: all tracked frames).
    options : CalibrationOptions, optional
        RANSAC, refinement, competing-model check and diagnostics (default: the configuration
        schema's defaults). Candidates the physics prior demoted (``meas`` built with a scan
        geometry) are kept out of RANSAC's minimal samples.
    solver, sample_size
        RANSAC's hypothesis generator and its sample size (default: the 4-frame minimal
        solver; see :func:`planecal.robust.ransac`).
    declared : planecal.trust.declared.DeclaredGeometry, optional
        The sequence's declared numbers with its tracked poses
        (:func:`planecal.trust.declared.declared_geometry`). With it, the calibration's
        sensitivity to each of them and their consistency with the data are checked
        (:func:`planecal.trust.declared_checks.check_declared`; ``outcome.sensitivity``,
        ``diagnostics["consistency"]``); a contradicted plane or board makes the calibration
        not confident and not consistent. The all-frame calibration passes it; the trials do not.

    Raises
    ------
    InsufficientMeasurementsError, CalibrationFailedError, DegenerateConfigurationError
        With a message naming the sequence and the frames.
    """
    o = options if options is not None else CalibrationOptions()
    ro, dg = o.ransac, o.diagnostics
    image_size = meas.image_size
    arr = meas.arrays(frame_ids)
    used = sorted(set(arr.frames.tolist())) if frame_ids is None else sorted(int(i) for i in frame_ids)
    # demoted candidates do not seed models, unless too few frames keep one that may
    sample_mask = arr.sampleable if len(np.unique(arr.frames[arr.sampleable])) >= sample_size else None
    enough = len(np.unique(arr.frames)) >= sample_size  # else RANSAC says how many are missing
    motion = known_plane_motion(arr.planes, arr.frames, sigma_mm=dg.tracking_noise_mm) if enough else None
    if motion is not None:  # before any sampling: a motion that cannot determine the calibration is refused as such
        require_motion(motion, f"sequence {meas.name}, frames {used}")
    try:
        res = ransac(arr.planes, arr.segments, frames=arr.frames, line_ids=arr.line_ids, plane_ids=arr.plane_ids,
                     sample_mask=sample_mask, options=ro, solver=solver, sample_size=sample_size)
    except InsufficientMeasurementsError as exc:
        raise InsufficientMeasurementsError(f"sequence {meas.name}, frames {used}: {exc}") from exc
    except DegenerateConfigurationError as exc:
        problem, remedy, _ = explain_measurements(arr.planes, arr.points, arr.frames)
        raise DegenerateConfigurationError(
            f"sequence {meas.name}, frames {used}: the measurements do not determine the calibration: {problem}. "
            f"Remedy: {remedy} ({exc})") from exc
    comp = check_competing(arr, res.calibration, res.inliers, ransac_options=ro, geometry=meas.geometry,
                           params=o.competing, solver=solver, sample_size=sample_size, ransac_result=res)
    keep = np.flatnonzero(comp.inliers)
    if o.refine.points == "echo":
        pts = [arr.points[k] if len(arr.points[k]) >= 2 else arr.segments[k] for k in keep]
    elif o.refine.points == "endpoints":
        pts = [arr.segments[k] for k in keep]
    else:
        raise ValueError(f"refine.points must be 'echo' or 'endpoints', got {o.refine.points!r}")
    where = f"sequence {meas.name}, frames {used}"
    in_frames = arr.frames[keep]
    try:
        ref = refine(comp.calibration, arr.planes[keep], pts)
    except DegenerateConfigurationError as exc:
        # singular normal equations (exact degeneracy): name the motion problem from the RANSAC model
        try:
            assess(comp.calibration, arr.planes[keep], pts, in_frames, where=where, image_size=image_size,
                   tolerance_mm=dg.tolerance_mm, uncertainty=False)
        except DegenerateConfigurationError as named:
            raise DegenerateConfigurationError(str(named)) from exc
        raise
    diagnostics, unc, diag_warnings = assess(
        ref.calibration, arr.planes[keep], pts, in_frames, where=where, image_size=image_size, rms_px=ref.rms_px,
        tolerance_mm=dg.tolerance_mm, tracking_noise_mm=dg.tracking_noise_mm, uncertainty=dg.uncertainty)
    competing, comp_warning = judge_competitor(comp.record, arr, comp.inliers)
    out = CalibrationOutcome(
        calibration=ref.calibration,
        covariance=ref.covariance,
        rms_px=ref.rms_px,
        threshold_px=ro.threshold_px,
        frames_used=used,
        inlier_frames=sorted(set(arr.frames[keep].tolist())),
        inliers=[(int(arr.frames[k]), int(arr.line_ids[k]), int(arr.plane_ids[k])) for k in keep],
        iterations=res.iterations,
        n_measurements=len(arr.planes),
        confident=res.confident,
        initial=comp.calibration,
        diagnostics={"competing_models": {**comp.record, **competing}, "motion": motion and motion.to_dict(),
                     **diagnostics},
        uncertainty=unc,
    )
    checked = None
    if declared is not None:
        checked = check_declared(ref.calibration, declared, in_frames, arr.plane_ids[keep], arr.planes[keep], pts,
                                 image_size if image_size is not None else _extent(pts),
                                 uncertainty=unc, covariance=ref.covariance,
                                 goodness_of_fit=diagnostics.get("goodness_of_fit"))
        out.diagnostics["consistency"] = checked.consistency
    notes = tuple(checked.notes) if checked else ()
    warnings = (plausibility_warnings(out, meas.nominal_spacing_mm) + ((comp_warning,) if comp_warning else ())
                + tuple(diag_warnings) + (tuple(checked.warnings) if checked else ()) + notes)
    out.diagnostics["warnings"] = list(warnings)
    out.diagnostics.update(verdict(res.confident, warnings, informational=notes))
    out.diagnostics.update(consistency_verdict(out.diagnostics.get("goodness_of_fit"), out.diagnostics.get("consistency")))
    return replace(out, warnings=warnings, sensitivity=checked.sensitivity if checked else None)


def _extent(points) -> tuple:
    """The points' extent (w, h) px, as :func:`planecal.trust.assess.assess` takes it without an image size."""
    allp = np.concatenate([np.asarray(p, float).reshape(-1, 2) for p in points])
    return (float(np.ceil(allp[:, 0].max())) + 1, float(np.ceil(allp[:, 1].max())) + 1)


def primary_sequence(meas: dict) -> str:
    """The sequence whose all-frame calibration is *the* calibration of a dataset: the
    first single-plane sequence (the paper's method), else the first sequence."""
    for name, m in meas.items():
        if m.kind == "single_plane":
            return name
    if not meas:
        raise InsufficientMeasurementsError("the dataset has no calibration sequence")
    return next(iter(meas))
