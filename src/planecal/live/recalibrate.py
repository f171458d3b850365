"""One recalibration of the frames collected so far: the library's calibration, and when it
refuses, a provisional estimate that guidance can still predict lines with.

:func:`planecal.unknown_plane.calibrate_unknown_plane` (plane unknown) and
:func:`planecal.estimation.procedure.calibrate_sequence` (plane known) refuse frames that do not
determine the calibration, which is what a session is before its motion is complete. The
refusal is the state to show ("not determined: ..."), and guidance needs a model to predict
which motion would help: then the same RANSAC and refinement run without the refusal (the
result is marked provisional and is never written as the calibration).

Runs in a worker process (:class:`planecal.live.session.LiveSession`), so everything here is
picklable and returns a :class:`Recalibration`.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field, replace

import numpy as np

from planecal.errors import PlanecalError

#: What a recalibration may fail with and the session survives: the library's refusals, and the
#: numerical failures of weak data (a jackknife replicate with a negative scale raises ValueError
#: in ``planecal.unknown_plane.uncertainty``; a singular system LinAlgError).
RECOVERABLE = (PlanecalError, ValueError, np.linalg.LinAlgError)

__all__ = ["Recalibration", "recalibrate_unknown", "recalibrate_known"]


@dataclass(frozen=True, eq=False)
class Recalibration:
    """The outcome of one recalibration.

    Attributes
    ----------
    n_frames : int
        Frames it was given (the first ``n_frames`` kept frames).
    outcome : CalibrationOutcome or None
        The library's calibration, when it accepted the frames.
    plane_outcome : UnknownPlaneOutcome or None
        With the plane unknown: the whole result (plane, per-frame residuals).
    error : str or None
        Why the library refused (or could not yet calibrate).
    calibration : Calibration or None
        The estimate lines are predicted with: the outcome's, or the provisional one.
    plane : ndarray (4,) or None
        The plane in the reference frame (estimated, or the known one).
    inliers : dict
        ``{frame id: candidate index}`` of the frames the estimate explains.
    cpu_s, wall_s : float
        Process CPU time and wall time of the recalibration.
    """

    n_frames: int
    outcome: object = None
    plane_outcome: object = None
    error: str | None = None
    calibration: object = None
    plane: np.ndarray | None = None
    inliers: dict = field(default_factory=dict)
    cpu_s: float = 0.0
    wall_s: float = 0.0

    @property
    def provisional(self) -> bool:
        return self.outcome is None and self.calibration is not None

    @property
    def confident(self) -> bool:
        return bool(self.outcome is not None and (self.outcome.diagnostics or {}).get("confident"))

    @property
    def reasons(self) -> list[str]:
        """Why the library's calibration is not confident (empty when it is, or when there is none)."""
        return list((self.outcome.diagnostics or {}).get("reasons", [])) if self.outcome is not None else []

    def stated(self) -> dict | None:
        """The uncertainty the written calibration document states, or None without one:
        ``error_mm`` (PLUS's ``Error``: :func:`planecal.io.plus_xml.transform_error_mm`, the
        misfit-aware mapped points' p50), ``p95_mm``, and ``worst_mm``, the least determined
        direction's misfit-aware (jackknife) std in mapped-point mm (plane unknown:
        ``uncertainty.worst_direction_std_mm``; plane known: the first of
        ``diagnostics.observability.misfit_directions``); each None when not computed."""
        if self.outcome is None:
            return None
        from planecal.io.plus_xml import transform_error_mm

        u = self.outcome.uncertainty or {}
        pe = u.get("point_error_mm") or {}
        worst = u.get("worst_direction_std_mm")
        if worst is None:
            md = ((self.outcome.diagnostics or {}).get("observability") or {}).get("misfit_directions") or []
            worst = md[0]["std_mm"] if md else None
        fin = (lambda v: None if v is None or not np.isfinite(v) else float(v))
        return {"error_mm": transform_error_mm(u), "p95_mm": fin(pe.get("p95")), "worst_mm": fin(worst)}


def _timed(fn):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn(*args, **kwargs)
        return replace(out, cpu_s=time.process_time() - c0, wall_s=time.perf_counter() - w0)
    return wrapper


def recorded(outcome):
    """The calibration that predicts lines in the recorded images: the one for the calibration
    medium (the estimate is the scanner-speed display grid with the scan-geometry model)."""
    im = getattr(outcome, "imaging", None)
    if im is None:
        return outcome.calibration
    return im.for_medium(outcome.calibration, im.calibration_speed).calibration


@_timed
def recalibrate_unknown(frames, *, options=None, image_size=None, nominal_spacing_mm=None, name="live",
                        imaging=None) -> Recalibration:
    """The unknown-plane calibration of ``frames`` (PoseFrame list), or a provisional estimate.

    Parameters are those of :func:`planecal.unknown_plane.calibrate_unknown_plane`; ``imaging``
    (:class:`~planecal.imaging.model.ImagingModel`): the frames' echoes are moved to its
    estimate's display first, as offline (:func:`planecal.unknown_plane.dataset_run.displayed_frames`).
    The guidance gets the calibration for the recorded images (:func:`recorded`).
    """
    from planecal.unknown_plane import calibrate_unknown_plane
    from planecal.unknown_plane.dataset_run import displayed_frames
    from planecal.unknown_plane.options import PlaneUnknownOptions
    from planecal.unknown_plane.refine import refine_unknown_plane
    from planecal.unknown_plane.robust import ransac_unknown_plane

    frames = list(frames)
    o = options if options is not None else PlaneUnknownOptions()
    try:
        up = calibrate_unknown_plane(displayed_frames(frames, imaging), options=o, nominal_spacing_mm=nominal_spacing_mm,
                                     image_size=image_size, name=name, imaging=imaging)
        return Recalibration(len(frames), up.outcome, up, None, recorded(up.outcome), np.asarray(up.plane, float),
                             {int(f): int(c) for f, c, _ in up.outcome.inliers})
    except RECOVERABLE as exc:
        error = str(exc) if isinstance(exc, PlanecalError) else f"the calibration failed: {type(exc).__name__}: {exc}"
    up_o = o.unknown_plane
    try:
        res = ransac_unknown_plane(frames, threshold_px=o.ransac.threshold_px, seed=o.ransac.seed,
                                   sample_frames=up_o.sample_frames, confidence=o.ransac.confidence,
                                   min_iterations=up_o.min_iterations, max_iterations=up_o.max_iterations)
    except RECOVERABLE:
        return Recalibration(len(frames), error=error)
    inl = [(f, int(c)) for f, c in zip(frames, res.choice) if c >= 0]
    cal, plane = res.calibration, np.asarray(res.plane, float)
    try:
        ref = refine_unknown_plane(cal, plane, [f.reference_from_marker for f, _ in inl],
                                   [f.points[c] if len(f.points) > c and len(f.points[c]) >= 2 else f.segments[c]
                                    for f, c in inl], max_iterations=30)
        if np.all(np.isfinite(ref.calibration.translation)):
            cal, plane = ref.calibration, np.asarray(ref.plane, float)
    except RECOVERABLE:
        pass
    return Recalibration(len(frames), None, None, error, cal, plane, {int(f.id): c for f, c in inl})


@_timed
def recalibrate_known(meas, plane_reference, *, options=None) -> Recalibration:
    """The known-plane calibration of ``meas`` (SequenceMeasurements), or a provisional estimate.

    ``plane_reference`` (4,) is the phantom's plane in the reference frame (for the guidance model).
    """
    from planecal.estimation.options import CalibrationOptions
    from planecal.estimation.procedure import calibrate_sequence
    from planecal.estimation.ransac import ransac
    from planecal.estimation.refine import refine

    o = options if options is not None else CalibrationOptions()
    n = len(meas.frames)
    try:
        out = calibrate_sequence(meas, options=o)
        return Recalibration(n, out, None, None, recorded(out), np.asarray(plane_reference, float),
                             {int(f): int(c) for f, c, _ in out.inliers})
    except RECOVERABLE as exc:
        error = str(exc) if isinstance(exc, PlanecalError) else f"the calibration failed: {type(exc).__name__}: {exc}"
    arr = meas.arrays()
    try:
        res = ransac(arr.planes, arr.segments, frames=arr.frames, line_ids=arr.line_ids, plane_ids=arr.plane_ids,
                     options=o.ransac)
    except RECOVERABLE:
        return Recalibration(n, error=error)
    keep = np.flatnonzero(res.inliers)
    cal = res.calibration
    try:
        pts = [arr.points[k] if len(arr.points[k]) >= 2 else arr.segments[k] for k in keep]
        cal = refine(cal, arr.planes[keep], pts).calibration
    except RECOVERABLE:
        pass
    return Recalibration(n, None, None, error, cal, np.asarray(plane_reference, float),
                         {int(arr.frames[k]): int(arr.line_ids[k]) for k in keep})
