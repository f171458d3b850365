"""The unknown-plane calibration of one sequence: RANSAC over all candidates, LM, checks.

For recordings of one flat plane whose pose in the tracker's reference frame is unknown (a
water-tank floor, the Stradwin practice of Prager et al. 1998): the plane ``(n, d)`` in the
reference frame is estimated with the calibration (11 unknowns). Known-plane datasets use
:func:`planecal.estimation.procedure.calibrate_sequence` (the paper's method) instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from planecal.errors import InsufficientMeasurementsError
from planecal.estimation.outcome import CalibrationOutcome
from planecal.trust.motion import require_motion, unknown_plane_motion
from planecal.trust.verdict import plausibility_warnings, verdict
from planecal.unknown_plane.model import PARAM_NAMES, PoseFrame, to_reference
from planecal.unknown_plane.observability import (
    observability,
    require_determined,
    require_repeatable,
    weak_warning,
)
from planecal.unknown_plane.options import PlaneUnknownOptions
from planecal.unknown_plane.refine import refine_unknown_plane, stack_points
from planecal.unknown_plane.robust import ransac_unknown_plane
from planecal.unknown_plane.uncertainty import (
    image_grid,
    jackknife_steps,
    stated_uncertainty,
    uncertainty_trust,
    uncertainty_warnings,
)


@dataclass(frozen=True)
class UnknownPlaneOutcome:
    """A calibration with the plane it was estimated with.

    Attributes
    ----------
    outcome : CalibrationOutcome
        The calibration, its 8x8 covariance (the calibration block of the 11x11 one),
        inliers (``(frame, candidate, 0)``), warnings, diagnostics and uncertainty.
    plane : ndarray (4,)
        ``(n, d)`` in the reference frame, ``|n| = 1``, ``d <= 0``.
    covariance : ndarray (11, 11)
        Formal covariance over :data:`planecal.unknown_plane.model.PARAM_NAMES`.
    rms_mm : float
        RMS distance of the inliers' echo points, mapped to the reference frame, to the plane.
    dropped : list of (frame id, reason)
        Frames not used, with why (given by the caller, plus frames with no line found and
        frames whose candidates all miss the plane's line).
    frame_residuals : list of dict
        Per inlier frame: ``frame``, ``candidate``, ``points``, ``rms_px``, ``rms_mm``.
    line_timing : dict or None
        What was done about the scan lines' firing times (:mod:`planecal.unknown_plane.moving`);
        None when not considered (frames without time stamps).
    """

    outcome: CalibrationOutcome
    plane: np.ndarray
    covariance: np.ndarray
    rms_mm: float
    dropped: list = field(default_factory=list)
    frame_residuals: list = field(default_factory=list)
    line_timing: dict | None = None

    @property
    def calibration(self):
        return self.outcome.calibration

    def plane_dict(self) -> dict:
        """The plane, its formal and jackknife standard deviations, JSON-ready."""
        sd = np.sqrt(np.clip(np.diag(self.covariance), 0, None))
        d = {
            "frame": "tracker reference (the frame of the poses)",
            "normal": [float(x) for x in self.plane[:3]],
            "d_mm": float(self.plane[3]),
            "std_normal_deg": float(np.degrees(np.hypot(sd[8], sd[9]))),
            "std_d_mm": float(sd[10]),
        }
        jk = (self.outcome.uncertainty or {}).get("plane")
        if jk:
            d["jackknife_std_normal_deg"] = jk["std_normal_deg"]
            d["jackknife_std_d_mm"] = jk["std_d_mm"]
        return d

    def extra(self) -> dict:
        """Top-level keys for the calibration document (``write_calibration(extra=...)``; pass
        :attr:`dropped` as its ``dropped=``)."""
        out = {
            "method": "unknown_plane",
            "plane": self.plane_dict(),
            "residuals": {"rms_px": float(self.outcome.rms_px), "rms_mm": float(self.rms_mm)},
        }
        if self.line_timing is not None:
            out["line_timing"] = self.line_timing
        return out


def _decimate(pts, max_points):
    pts = np.asarray(pts, float).reshape(-1, 2)
    if max_points is None or len(pts) <= max_points:
        return pts
    return pts[np.round(np.linspace(0, len(pts) - 1, max_points)).astype(int)]


def check_motion(poses, *, options: PlaneUnknownOptions | None = None, name: str = "sequence"):
    """Refuse, before any line is detected or sampled, poses that cannot determine the plane and
    the calibration (:mod:`planecal.trust.motion`, at the most favourable plane orientation;
    limit ``unknown_plane.max_point_std_mm``). Returns the :class:`~planecal.trust.motion.MotionAnalysis`.

    Raises
    ------
    DegenerateConfigurationError
        Naming ``name``, the rotation spreads about the probe's axes and the motion to add.
    """
    o = options if options is not None else PlaneUnknownOptions()
    motion = unknown_plane_motion(poses, limit_mm=o.unknown_plane.max_point_std_mm)
    require_motion(motion, f"{name} (unknown plane)")
    return motion


def calibrate_unknown_plane(
    frames,
    *,
    options: PlaneUnknownOptions | None = None,
    max_points_per_line: int | None = None,
    nominal_spacing_mm=None,
    image_size=None,
    dropped=(),
    jackknife: bool = True,
    name: str = "sequence",
    imaging=None,
) -> UnknownPlaneOutcome:
    """Calibration and plane from tracked frames with line candidates, the plane unknown.

    Parameters
    ----------
    frames : sequence of PoseFrame
    options : PlaneUnknownOptions, optional
        RANSAC's threshold, seed and confidence (``ransac``), what the final LM fits
        (``refine.points``), the sample size, iteration bounds and the refusal threshold
        ``max_point_std_mm`` (``unknown_plane``); default: the configuration schema's defaults.
    max_points_per_line : int, optional
        Evenly spaced subset of each line's echo points (None: all), to bound the cost.
    nominal_spacing_mm : (2,), optional
        For :func:`planecal.estimation.procedure.plausibility_warnings` only (the scales are unknowns).
    image_size : (w, h), optional
        For the reconstructed-point spread (default: the extent of the points).
    dropped : sequence of (frame id, reason)
        Frames the caller already left out (e.g. invalid tracker status), reported as such.
    jackknife : bool
        Compute the delete-one-frame jackknife uncertainty (and refuse on it, below).
    name : str
        Names the sequence in messages.
    imaging : planecal.imaging.model.ImagingModel, optional
        How the frames' images were formed: recorded in the outcome (which speed of sound the
        calibration is for, the media it is exported for). The frames must already be in the
        display of its estimate (:func:`planecal.unknown_plane.dataset_run.displayed_frames`).

    Raises
    ------
    InsufficientMeasurementsError, CalibrationFailedError
        Too few frames with lines; no consistent model.
    DegenerateConfigurationError
        The motion does not determine plane and calibration jointly: before any sampling,
        rotations about fewer than two axes or tilts too small for any plane orientation
        (:mod:`planecal.trust.motion`); after the fit, a singular information matrix or a
        jackknife point spread above ``max_point_std_mm`` (the message names the undetermined combination and what to
        record instead).
    """
    o = options if options is not None else PlaneUnknownOptions()
    threshold_px, refine_points = o.ransac.threshold_px, o.refine.points
    up = o.unknown_plane
    sample_frames, max_iterations, confidence = up.sample_frames, up.max_iterations, o.ransac.confidence
    frames = list(frames)
    with_lines = [f for f in frames if len(f.segments)]
    if len(with_lines) < max(sample_frames, 12):
        raise InsufficientMeasurementsError(
            f"{name}: {len(with_lines)} frames with a line candidate; at least {max(sample_frames, 12)} are needed "
            "for the plane and the calibration (11 unknowns)")
    motion = check_motion([f.reference_from_marker for f in with_lines], options=o, name=name)
    res = ransac_unknown_plane(frames, threshold_px=threshold_px, seed=o.ransac.seed, sample_frames=sample_frames,
                               confidence=confidence, min_iterations=up.min_iterations, max_iterations=max_iterations)
    used = [f.id for f in frames]
    drop = [(int(i), str(r)) for i, r in dropped]
    inl = []
    for f, c in zip(frames, res.choice):
        if c >= 0:
            inl.append((f, int(c)))
        elif len(f.segments) == 0:
            drop.append((int(f.id), "no line found"))
        else:
            drop.append((int(f.id), f"no candidate within {threshold_px:g} px of the plane's line "
                                    f"(closest {res.errors_px[frames.index(f)]:.1f} px)"))
    if len(inl) < 12:
        raise InsufficientMeasurementsError(f"{name}: only {len(inl)} frames have a line on the plane; at least 12 are needed")
    if refine_points == "echo":
        pts = [_decimate(f.points[c] if len(f.points) > c and len(f.points[c]) >= 2 else f.segments[c],
                         max_points_per_line) for f, c in inl]
    elif refine_points == "endpoints":
        pts = [np.asarray(f.segments[c], float) for f, c in inl]
    else:
        raise ValueError(f"refine_points must be 'echo' or 'endpoints', got {refine_points!r}")
    poses = [np.asarray(f.reference_from_marker, float) for f, _ in inl]
    ref = refine_unknown_plane(res.calibration, res.plane, poses, pts)
    obs = observability(ref.information)
    require_determined(obs, f"{name} (unknown plane)")

    P, uv, owner = stack_points(poses, pts, with_owner=True)
    X = to_reference(ref.calibration, P, uv)
    dist_mm = X @ ref.plane[:3] + ref.plane[3]
    rms_mm = float(np.sqrt(np.mean(dist_mm**2)))
    size = image_size if image_size is not None else (float(np.nanmax(uv[:, 0])) + 1, float(np.nanmax(uv[:, 1])) + 1)
    grid = image_grid(size)

    sd = ref.std
    diagnostics = {
        "method": "unknown_plane",
        "observability": obs,
        "rotation_spread_deg": [float(x) for x in motion.spread_deg],
        "motion": motion.to_dict(),
        "parameters": list(PARAM_NAMES),
        "formal_std": {k: float(v) for k, v in zip(PARAM_NAMES, sd)},
        "inlier_frames": len(inl),
        "rms_px": float(ref.rms_px),
        "rms_mm": rms_mm,
        "ransac_iterations": int(res.iterations),
        "lm_iterations": int(ref.iterations),
        "lm_converged": bool(ref.converged),
    }
    uncertainty = None
    if jackknife:
        steps = jackknife_steps(ref, P, uv, owner)
        offsets = np.bincount(owner, weights=dist_mm) / np.bincount(owner)
        uncertainty = stated_uncertainty(ref, steps, poses, grid, formal_std=sd, frame_offsets_mm=offsets)
        require_repeatable(uncertainty["mapped_point_std_mm"]["rms_mm"], obs, up.max_point_std_mm,
                           f"{name} (unknown plane)")
        trust = uncertainty_trust(res.confident, len(inl), len(with_lines))
        uncertainty["trustworthy"] = trust["trustworthy"]
        diagnostics["uncertainty_trust"] = trust
    inlier_ids = [f.id for f, _ in inl]
    out = CalibrationOutcome(
        calibration=ref.calibration,
        covariance=ref.covariance[:8, :8],
        rms_px=ref.rms_px,
        threshold_px=threshold_px,
        frames_used=used,
        inlier_frames=sorted(inlier_ids),
        inliers=[(int(f.id), int(c), 0) for f, c in inl],
        iterations=res.iterations,
        n_measurements=int(sum(len(f.segments) for f in frames)),
        confident=res.confident,
        diagnostics=diagnostics,
        uncertainty=uncertainty,
        imaging=imaging,
    )
    weak = weak_warning(obs)
    warnings = plausibility_warnings(replace(out, confident=True), nominal_spacing_mm)  # its RANSAC advice names ransac.*
    if not res.confident:
        warnings += (f"RANSAC stopped at its iteration bound ({max_iterations} hypotheses) before reaching its "
                     f"confidence {confidence:g} (raise unknown_plane.max_iterations)",)
    warnings += (weak,) if weak else ()
    warnings += uncertainty_warnings(uncertainty, diagnostics.get("uncertainty_trust"), obs)
    # the known-plane document's verdict keys: any warning (weak direction, RANSAC bound,
    # implausible scales, few inliers) is a reason not to be confident
    diagnostics["warnings"] = list(warnings)
    diagnostics.update(verdict(res.confident, warnings))
    out = replace(out, warnings=warnings)
    per_frame = []
    for k, (f, c) in enumerate(inl):
        sel = owner == k
        per_frame.append({"frame": int(f.id), "candidate": int(c), "points": int(sel.sum()),
                          "rms_px": float(np.sqrt(np.mean(ref.residuals[sel] ** 2))),
                          "rms_mm": float(np.sqrt(np.mean(dist_mm[sel] ** 2)))})
    return UnknownPlaneOutcome(out, ref.plane, ref.covariance, rms_mm, sorted(drop), per_frame)


def frames_from_tracking(track, segments: dict) -> list:
    """PoseFrames of one tracked sequence and its segmentation, the plane left out.

    Parameters
    ----------
    track : planecal.tracking.result.SequenceTrack
        Only ``camera_from_marker`` of each frame is used (the reference frame is the
        station: the camera or the tracker's reference).
    segments : dict
        ``{str(frame id): [candidate dicts with "segment" and "points"]}`` of that sequence.
    """
    out = []
    for ft in track.frames:
        cands = segments.get(str(ft.id), [])
        out.append(PoseFrame(
            id=int(ft.id),
            reference_from_marker=np.asarray(ft.camera_from_marker, float),
            segments=np.asarray([c["segment"] for c in cands], float).reshape(-1, 2, 2),
            points=[np.asarray(c["points"], float).reshape(-1, 2) for c in cands],
        ))
    if not out:
        raise InsufficientMeasurementsError(f"sequence {track.name}: no tracked frames")
    return out
