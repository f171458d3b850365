"""The calibration procedure on one sequence: RANSAC over all candidates, then LM.

Used by the pipeline (the all-frame calibration and every trial) and by
``planecal calibrate``. Paper sections 5.2 and 5.3.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from planecal.errors import DegenerateConfigurationError, InsufficientMeasurementsError
from planecal.estimation.competing import check_competing
from planecal.estimation.options import CalibrationOptions
from planecal.estimation.outcome import CalibrationOutcome
from planecal.estimation.ransac import ransac
from planecal.estimation.refine import refine
from planecal.imaging.model import imaging_model_for
from planecal.measurements.plane_lines import SequenceMeasurements
from planecal.trust.assess import assess
from planecal.trust.competing import judge_competitor
from planecal.trust.conditions import explain_measurements
from planecal.trust.declared_checks import check_declared
from planecal.trust.motion import known_plane_motion, require_motion
from planecal.trust.verdict import consistency_verdict, plausibility_warnings, verdict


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
        RANSAC, refinement, competing-model check, diagnostics and the imaging model (default:
        the configuration schema's defaults). Candidates the physics prior demoted (``meas``
        built with a scan geometry) are kept out of RANSAC's minimal samples. With the
        scan-geometry model (``options.imaging.kind``) and measurements that record their speeds
        of sound and scan geometry (a dataset's), the echoes are moved along their scan lines to
        the scanner's display first (:mod:`planecal.imaging.model`), and the calibration is the
        one for the scanner's own speed; ``outcome.imaging`` says which.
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
    imaging = imaging_model_for(meas, o.imaging.kind)
    if imaging is not None:  # the scan-geometry model: echoes moved to the scanner's display
        meas = meas.displayed_for(imaging)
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
        imaging=imaging,
    )
    checked = None
    if declared is not None:
        size = image_size if image_size is not None else _extent(pts)
        medium = None
        if imaging is not None:  # the estimate's speed for the axial check, the medium's speed a declared number
            from planecal.estimation.medium_sensitivity import medium_sensitivity

            declared = replace(declared, speeds_m_s={**(declared.speeds_m_s or {}), "estimate": imaging.estimate_speed})
            medium = medium_sensitivity(ref.calibration, imaging, arr.planes[keep], pts, size)
        checked = check_declared(ref.calibration, declared, in_frames, arr.plane_ids[keep], arr.planes[keep], pts, size,
                                 uncertainty=unc, covariance=ref.covariance,
                                 goodness_of_fit=diagnostics.get("goodness_of_fit"), tolerance_mm=dg.tolerance_mm,
                                 motion=out.diagnostics.get("motion"), medium=medium,
                                 offset_allowance_mm=plane_test_allowance(imaging))
        out.diagnostics["consistency"] = checked.consistency
        out.diagnostics["accuracy_basis"] = checked.basis
    notes = tuple(checked.notes) if checked else ()
    warnings = (plausibility_warnings(out, meas.nominal_spacing_mm) + ((comp_warning,) if comp_warning else ())
                + tuple(diag_warnings) + (tuple(checked.warnings) if checked else ()) + notes)
    out.diagnostics["warnings"] = list(warnings)
    out.diagnostics.update(verdict(res.confident, warnings, informational=notes))
    out.diagnostics.update(consistency_verdict(out.diagnostics.get("goodness_of_fit"), out.diagnostics.get("consistency")))
    return replace(out, warnings=warnings, sensitivity=checked.sensitivity if checked else None)


def plane_test_allowance(imaging) -> float:
    """The plane test's offset allowance for the model the calibration used
    (:mod:`planecal.trust.consistency`): the 8-DOF model's misfit, or, with the scan-geometry model,
    only the phantom pose's shared error."""
    from planecal.trust.consistency import GEOMETRY_OFFSET_ALLOWANCE_MM, OFFSET_ALLOWANCE_MM

    return GEOMETRY_OFFSET_ALLOWANCE_MM if imaging is not None and imaging.kind == "scan_geometry" else OFFSET_ALLOWANCE_MM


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
