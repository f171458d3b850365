"""The calibration procedure on one sequence: RANSAC over all candidates, then LM.

Used by the pipeline (the all-frame calibration and every trial) and by
``planecal calibrate``. Paper sections 5.2 and 5.3.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import DegenerateConfigurationError, InsufficientMeasurementsError
from planecal.measurements import SequenceMeasurements
from planecal.refine import refine
from planecal.robust import ransac

PARAM_NAMES = ("rx", "ry", "rz", "tx", "ty", "tz", "ax", "ay")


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
        )


#: What can legitimately make a pixel scale differ from the scanner's nominal spacing:
#: the speed of sound of the calibration medium against the scanner's 1540 m/s (water from 0
#: to 40 degC: 1402-1529 m/s; gels and tissue-mimicking media up to 1600 m/s), which scales
#: ranges, and a frame grabber's resampling of analogue video lines (non-square pixels: PAL
#: and NTSC digitised at 720 samples give pixel aspects 59/54 and 10/11, i.e. up to 9 %).
SPEED_RATIO_RANGE = (1402.0 / 1540.0, 1600.0 / 1540.0)
GRABBER_ASPECT_RANGE = (10.0 / 11.0, 1.0 / (10.0 / 11.0))
SCALE_RATIO_BOUNDS = (SPEED_RATIO_RANGE[0] * GRABBER_ASPECT_RANGE[0], SPEED_RATIO_RANGE[1] * GRABBER_ASPECT_RANGE[1])


def plausibility_warnings(out: CalibrationOutcome, nominal_spacing_mm=None, *, min_inlier_fraction: float = 0.5,
                          scale_ratio_bounds=SCALE_RATIO_BOUNDS) -> tuple:
    """Reasons to distrust a calibration that RANSAC and LM did produce.

    RANSAC returns the best-supported model even when the data support no model well (a
    wrong plane pose, a detector that found the wrong echo everywhere): flag few inlier
    frames, scales outside what the speed of sound and a frame grabber can explain
    (:data:`SCALE_RATIO_BOUNDS`, 0.83-1.14 x the nominal spacing), and a search stopped by
    the iteration bound.
    """
    w = []
    n_used, n_in = len(out.frames_used), len(out.inlier_frames)
    if n_used and n_in < min_inlier_fraction * n_used:
        w.append(f"only {n_in} of {n_used} frames are inliers: check the phantom plane pose and the line detections")
    if nominal_spacing_mm is not None:
        nom = np.asarray(nominal_spacing_mm, float)
        ratio = out.calibration.scale / nom
        lo, hi = scale_ratio_bounds
        if np.any((ratio < lo) | (ratio > hi)):
            w.append(
                f"scales {np.round(out.calibration.scale, 5).tolist()} mm/px are {np.round(ratio, 3).tolist()} x the nominal "
                f"spacing {nom.tolist()}, outside the {lo:.2f}-{hi:.2f} that the speed of sound (1402-1600 m/s vs 1540) "
                "and a frame grabber's resampling (up to 10/11) explain: check the nominal spacing, the plane(s), the "
                "motion and the detections"
            )
    if not out.confident:
        w.append("RANSAC stopped at its iteration bound before reaching its confidence (raise ransac.max_iterations)")
    return tuple(w)


def options_from_config(ransac: dict | None = None, refine: dict | None = None, competing: dict | None = None,
                        diagnostics: dict | None = None, *, dataset=None) -> dict:
    """Keyword arguments of :func:`calibrate_sequence` from the pipeline config's ``ransac``,
    ``refine``, ``competing_models`` and ``diagnostics`` sections (missing keys keep the
    function's defaults) and the dataset.

    The one place every caller (the pipeline's rule scripts, ``planecal calibrate``) gets its
    options from, so that the all-frame calibration, the trials, the error budget and the
    methods study calibrate alike.

    Parameters
    ----------
    ransac, refine, competing, diagnostics : dict, optional
        The validated config sections (``competing``: ``competing_models``).
    dataset : planecal.dataset.Dataset, optional
        Gives ``nominal_spacing_mm`` (the scale plausibility check) and ``image_size`` (the
        image over which mapped-point errors are judged).
    """
    ransac, refine = dict(ransac or {}), dict(refine or {})
    keys = {"threshold_px": "threshold_px", "seed": "seed", "confidence": "confidence",
            "min_iterations": "min_iterations", "max_iterations": "max_iterations"}
    out = {dst: ransac[src] for src, dst in keys.items() if src in ransac}
    if "points" in refine:
        out["refine_points"] = refine["points"]
    if competing is not None:
        from planecal.competing import CompetingParams

        out["competing"] = CompetingParams.from_config(competing)
    out.update({k: v for k, v in dict(diagnostics or {}).items() if k in ("tolerance_mm", "tracking_noise_mm", "uncertainty")})
    if dataset is not None:
        out["nominal_spacing_mm"] = dataset.ultrasound.nominal_spacing_mm
        out["image_size"] = tuple(dataset.ultrasound.image_size)
    return out


def calibrate_sequence(
    meas: SequenceMeasurements,
    frame_ids=None,
    *,
    threshold_px: float = 4.0,
    seed: int = 0,
    refine_points: str = "echo",
    confidence: float = 0.999,
    min_iterations: int = 50,
    max_iterations: int = 100000,
    nominal_spacing_mm=None,
    competing=None,
    solver=None,
    sample_size: int = 4,
    image_size=None,
    tolerance_mm: float = 1.0,
    tracking_noise_mm: float = 0.15,
    uncertainty: bool = True,
) -> CalibrationOutcome:
    """RANSAC + LM calibration from the candidates of the chosen frames.

    Parameters
    ----------
    meas : SequenceMeasurements
    frame_ids : sequence of int, optional
        Frames to use (default: all tracked frames).
    threshold_px : float
        RANSAC inlier threshold on the end-point distances.
    seed : int
    refine_points : {"echo", "endpoints"}
        What the final LM fits: each inlier's sub-pixel echo points, or its two end points.
    nominal_spacing_mm : (2,), optional
        The scanner's nominal spacing, for :func:`plausibility_warnings`.
    competing : planecal.competing.CompetingParams, optional
        The competing-model check after RANSAC (default: on, its defaults). Candidates the
        physics prior demoted (``meas`` built with a scan geometry) are kept out of RANSAC's
        minimal samples.
    solver, sample_size
        RANSAC's hypothesis generator and its sample size (default: the 4-frame minimal
        solver; see :func:`planecal.robust.ransac`).
    image_size : (w, h), optional
        The image over which mapped-point errors are judged (default: the points' extent).
    tolerance_mm, tracking_noise_mm : float
        Of :func:`planecal.diagnostics.assess`: the mapped-point std a determined direction
        must stay below, and the tracking error the goodness of fit allows.
    uncertainty : bool
        Compute the jackknife uncertainty (:mod:`planecal.uncertainty`).

    Raises
    ------
    InsufficientMeasurementsError, CalibrationFailedError, DegenerateConfigurationError
        With a message naming the sequence and the frames.
    """
    arr = meas.arrays(frame_ids)
    used = sorted(set(arr.frames.tolist())) if frame_ids is None else sorted(int(i) for i in frame_ids)
    # demoted candidates do not seed models, unless too few frames keep one that may
    sample_mask = arr.sampleable if len(np.unique(arr.frames[arr.sampleable])) >= sample_size else None
    try:
        res = ransac(
            arr.planes,
            arr.segments,
            threshold_px=threshold_px,
            seed=seed,
            frames=arr.frames,
            line_ids=arr.line_ids,
            plane_ids=arr.plane_ids,
            confidence=confidence,
            min_iterations=min_iterations,
            max_iterations=max_iterations,
            sample_mask=sample_mask,
            solver=solver,
            sample_size=sample_size,
        )
    except InsufficientMeasurementsError as exc:
        raise InsufficientMeasurementsError(f"sequence {meas.name}, frames {used}: {exc}") from exc
    except DegenerateConfigurationError as exc:
        from planecal.diagnostics import explain_measurements

        problem, remedy, _ = explain_measurements(arr.planes, arr.points, arr.frames)
        raise DegenerateConfigurationError(
            f"sequence {meas.name}, frames {used}: the measurements do not determine the calibration: {problem}. "
            f"Remedy: {remedy} ({exc})") from exc
    from planecal.competing import check_competing

    comp = check_competing(arr, res.calibration, res.inliers, threshold_px=threshold_px, seed=seed,
                           confidence=confidence, min_iterations=min_iterations, geometry=meas.geometry,
                           params=competing, solver=solver, sample_size=sample_size)
    keep = np.flatnonzero(comp.inliers)
    if refine_points == "echo":
        pts = [arr.points[k] if len(arr.points[k]) >= 2 else arr.segments[k] for k in keep]
    elif refine_points == "endpoints":
        pts = [arr.segments[k] for k in keep]
    else:
        raise ValueError(f"refine_points must be 'echo' or 'endpoints', got {refine_points!r}")
    from planecal.diagnostics import assess, verdict

    where = f"sequence {meas.name}, frames {used}"
    in_frames = arr.frames[keep]
    try:
        ref = refine(comp.calibration, arr.planes[keep], pts)
    except DegenerateConfigurationError as exc:
        # singular normal equations (exact degeneracy): name the motion problem from the RANSAC model
        try:
            assess(comp.calibration, arr.planes[keep], pts, in_frames, where=where, image_size=image_size,
                   tolerance_mm=tolerance_mm, uncertainty=False)
        except DegenerateConfigurationError as named:
            raise DegenerateConfigurationError(str(named)) from exc
        raise
    diagnostics, unc, diag_warnings = assess(
        ref.calibration, arr.planes[keep], pts, in_frames, where=where, image_size=image_size, rms_px=ref.rms_px,
        tolerance_mm=tolerance_mm, tracking_noise_mm=tracking_noise_mm, uncertainty=uncertainty)
    out = CalibrationOutcome(
        calibration=ref.calibration,
        covariance=ref.covariance,
        rms_px=ref.rms_px,
        threshold_px=threshold_px,
        frames_used=used,
        inlier_frames=sorted(set(arr.frames[keep].tolist())),
        inliers=[(int(arr.frames[k]), int(arr.line_ids[k]), int(arr.plane_ids[k])) for k in keep],
        iterations=res.iterations,
        n_measurements=len(arr.planes),
        confident=res.confident,
        initial=comp.calibration,
        diagnostics={"competing_models": comp.record, **diagnostics},
        uncertainty=unc,
    )
    warnings = (plausibility_warnings(out, nominal_spacing_mm) + ((comp.warning,) if comp.warning else ())
                + tuple(diag_warnings))
    out.diagnostics["warnings"] = list(warnings)
    resolved = comp.warning is not None and competitor_resolved(comp.record)
    out.diagnostics.update(verdict(res.confident, warnings, informational=(comp.warning,) if resolved else ()))
    return replace(out, warnings=warnings)


def competitor_resolved(record: dict | None) -> bool:
    """Whether a competing surface (``diagnostics["competing_models"]``) leaves the
    calibration confident: only when RANSAC's own best model was kept as the shallower one,
    the depth of the other is known, and the other explains fewer frames. When RANSAC's best
    model was replaced (the swap), or the competitor is at least as well supported, the data
    do not single out the surface and the competing surface is a reason not to be confident."""
    rec = record or {}
    models = rec.get("models") or []
    kept = [m for m in models if m.get("kept")]
    other = [m for m in models if not m.get("kept")]
    if rec.get("depth_offset") is None or len(kept) != 1 or len(other) != 1:
        return False
    return kept[0].get("role") == "ransac" and len(other[0]["inlier_frames"]) < len(kept[0]["inlier_frames"])


def primary_sequence(meas: dict) -> str:
    """The sequence whose all-frame calibration is *the* calibration of a dataset: the
    first single-plane sequence (the paper's method), else the first sequence."""
    for name, m in meas.items():
        if m.kind == "single_plane":
            return name
    if not meas:
        raise InsufficientMeasurementsError("the dataset has no calibration sequence")
    return next(iter(meas))
