"""Echo points of a moving probe, corrected for the firing times of their scan lines.

A scanner fires its scan lines one after another (:mod:`planecal.temporal.sweep` measures
the sweep). While the probe moves, the echo point on scan line ``l`` was recorded with the
probe's pose at ``t_c + k (l - l_c)``, not at the frame's reference time ``t_c`` (the central
scan line's, which a temporal calibration of the central scan line gives the frame). A
calibration that pairs every point with the frame's one pose sees a line tilted by the
motion (on PLUS's water-tank recording, 5.6 deg RMS).

**Where the correction belongs.** Each point's own pose changes only its plane: in the
frame's marker frame (at ``t_c``) the point ``X = M(p)`` recorded at ``t_i`` lies at
``Delta_i X``, with ``Delta_i = T(t_c)^-1 T(t_i)`` the marker's motion between the two
instants (from the tracker, by pose interpolation). The constraint ``n . Delta_i X + d = 0``
differs from the frame's ``n . X + d = 0`` by ``n . (Delta_i X - X)``, small and smooth; so
instead of a per-point pose inside RANSAC and Levenberg-Marquardt (a new measurement model
for every estimator, check and report), each echo point is moved *along its own scan line*
to where the scan line would have met the plane at ``t_c``: ``p' = p + s e`` with
``n . M(p + s e) = n . Delta_i M(p)``, i.e.

    s = n . (Delta_i M(p) - M(p)) / (n . R (ax e_u, ay e_v, 0)),

and the corrected measurements go through the unchanged procedure. ``M`` (the calibration)
is needed; a first calibration of the uncorrected points serves, and the calibration is
then repeated on the corrected points (:func:`calibrate_with_line_timing`). The correction is
first order in the motion, so an error ``e`` in the first calibration leaves an error of
order ``e`` times the correction, i.e. second order; a second correction pass changes the
result by far less than its uncertainty (measured in docs/real_recordings.md).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from planecal.geometry import matrix_to_rotvec, rotvec_to_matrix

__all__ = ["LineTiming", "calibrate_pose_frames_with_line_timing", "calibrate_with_line_timing", "correct_points", "corrected_pose_frames",
           "corrected_sequence", "marker_twists", "pose_frames_measurements", "sweep_motion_mm", "unmodelled_motion_warning"]

DEFAULT_TOLERANCE_MM = 0.2  # a frame moving more than this during its sweep needs the correction
REMEDY = ("run planecal temporal on an up-down recording of this scanner over a plane and pass its lag.json "
          "(planecal calibrate --lag lag.json; in dataset.yaml: plus.lag_document), or scan more slowly")


@dataclass(frozen=True)
class LineTiming:
    """When each pixel's scan line was fired, relative to the frame's reference time.

    Attributes
    ----------
    seconds_per_lateral : float
        ``k`` (:class:`planecal.temporal.sweep.SweepEstimate`): s per lateral unit, positive
        when the left side is fired first.
    geometry : planecal.scan_geometry.ScanGeometry
        The scan lines, in px (spacing 1 x 1), as :class:`planecal.temporal.scanline.CentralScanLine`.
    lateral_centre : float
        The central scan line (fired at the reference time).
    """

    seconds_per_lateral: float
    geometry: object
    lateral_centre: float

    @classmethod
    def from_lag_document(cls, doc: dict) -> LineTiming:
        """From a ``lag.json`` written by ``planecal temporal`` (its ``scan_line`` and
        ``scan_line_timing``)."""
        from planecal.scan_geometry import ScanGeometry

        sl, sw = doc.get("scan_line"), doc.get("scan_line_timing")
        if sl is None or sw is None:
            raise ValueError("the lag document has no scan_line / scan_line_timing (written by an older planecal?)")
        if sl["kind"] == "linear":
            g = ScanGeometry("linear", np.ones(2), face_row=0.0)
        else:
            g = ScanGeometry("curvilinear", np.ones(2), apex_px=np.asarray(sl["apex_px"], float), radius_mm=0.0)
        return cls(float(sw["seconds_per_lateral"]) if sw["detected"] else 0.0, g, float(sl["lateral"]))

    @classmethod
    def worst_case(cls, frame_period_s: float, scan_line) -> LineTiming:
        """A sweep over the whole frame period (the longest a scanner can take), for bounding
        the motion during a sweep when the timing is unknown; ``scan_line`` is a
        :class:`planecal.temporal.scanline.CentralScanLine`."""
        return cls(float(frame_period_s) / scan_line.extent, scan_line.geometry, scan_line.lateral)

    def offsets(self, uv) -> np.ndarray:
        """Firing time of each pixel's scan line minus the reference time, s (...)."""
        lat, _ = self.geometry.scan_coordinates(np.asarray(uv, float))
        return self.seconds_per_lateral * (lat - self.lateral_centre)

    def directions(self, uv) -> np.ndarray:
        """Unit direction (..., 2) along each pixel's scan line in the image (away from the probe)."""
        uv = np.asarray(uv, float)
        if self.geometry.kind == "linear":
            return np.broadcast_to(np.array([0.0, 1.0]), uv.shape).copy()
        d = uv - np.asarray(self.geometry.apex_px, float)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)


def marker_twists(times, poses, query, *, h: float | None = None):
    """The marker's velocity in its own frame at ``query`` times: ``(omega, v)`` (Q, 6).

    ``T(t + delta) ~ T(t) exp(delta [omega, v])`` (rotation vector rate, rad/s, and the
    translation rate, mm/s, both in the marker frame at ``t``), by central differences of
    the interpolated poses (:func:`planecal.tracking.interpolate.interpolate_poses`) over
    ``+- h`` (default: the median sampling interval).

    Parameters
    ----------
    times : (N,) increasing; poses : (N, 4, 4)
        ``reference_from_marker`` samples (valid ones only).
    query : (Q,)

    Returns
    -------
    twists : ndarray (Q, 6)
        NaN where a pose cannot be interpolated.
    ok : ndarray (Q,) bool
    """
    from planecal.tracking.interpolate import interpolate_poses

    t = np.asarray(times, float)
    q = np.atleast_1d(np.asarray(query, float))
    h = float(np.median(np.diff(t))) if h is None else float(h)
    Tc, okc, _ = interpolate_poses(t, poses, q)
    Tm, okm, _ = interpolate_poses(t, poses, q - h)
    Tp, okp, _ = interpolate_poses(t, poses, q + h)
    ok = okc & okm & okp
    out = np.full((q.size, 6), np.nan)
    if ok.any():
        inv = np.linalg.inv(Tc[ok])
        Dp, Dm = inv @ Tp[ok], inv @ Tm[ok]  # the motions to t + h and to t - h, in the frame at t
        w = (matrix_to_rotvec(Dp[:, :3, :3]) - matrix_to_rotvec(Dm[:, :3, :3])) / (2 * h)
        v = (Dp[:, :3, 3] - Dm[:, :3, 3]) / (2 * h)
        out[ok] = np.concatenate([w, v], axis=1)
    return out, ok


def _delta(twist, dt):
    """Rigid motions ``exp(dt [omega, v])`` to first order in the translation path: rotations
    (K, 3, 3) and translations (K, 3) for twists (6,) or (K, 6) and time offsets (K,)."""
    dt = np.asarray(dt, float).reshape(-1, 1)
    tw = np.asarray(twist, float)
    return rotvec_to_matrix(dt * tw[..., :3]), dt * tw[..., 3:]


def correct_points(uv, twist, plane, calibration, timing: LineTiming) -> np.ndarray:
    """Echo points moved along their scan lines to the frame's reference time.

    Parameters
    ----------
    uv : array_like (K, 2)
        Echo points (px) of one frame (or of several: with per-point twists and planes).
    twist : array_like (6,) or (K, 6)
        The marker's velocity at the frame's reference time (:func:`marker_twists`).
    plane : array_like (4,) or (K, 4)
        The plane in the frame's marker frame at the reference time (unit normal).
    calibration : planecal.calibration.Calibration
        A calibration good to first order (e.g. one of the uncorrected points).
    timing : LineTiming

    Returns
    -------
    ndarray (K, 2)
        ``uv`` where the twist or a point is not finite, or a scan line runs along the plane.
    """
    p = np.asarray(uv, float).reshape(-1, 2)
    tw = np.asarray(twist, float)
    if p.size == 0:
        return p.copy()
    if tw.ndim == 1 and not np.all(np.isfinite(tw)):
        return p.copy()
    n = np.asarray(plane, float)[..., :3]
    X = p @ calibration.h.T + calibration.translation
    Dr, Dt = _delta(tw, timing.offsets(p))
    Xm = np.einsum("kij,kj->ki", Dr, X) + Dt
    e = timing.directions(p)
    den = np.sum((e @ calibration.h.T) * n, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.sum((Xm - X) * n, axis=-1) / den
    s = np.where(np.isfinite(s) & (np.abs(den) > 1e-9), s, 0.0)
    return p + s[:, None] * e


def _correct_frames(items, calibration, timing: LineTiming) -> list:
    """:func:`correct_points` of many point arrays at once: ``items`` is a list of
    ``(points (k, 2), twist (6,), plane (4,))``; returns the corrected arrays in that order."""
    if not items:
        return []
    arrays = [np.asarray(p, float).reshape(-1, 2) for p, _, _ in items]
    counts = [len(a) for a in arrays]
    P = np.concatenate(arrays)
    tw = np.repeat(np.asarray([t for _, t, _ in items], float).reshape(-1, 6), counts, axis=0)
    pl = np.repeat(np.asarray([q for _, _, q in items], float).reshape(-1, 4), counts, axis=0)
    ok = np.all(np.isfinite(tw), axis=1)  # a twist that is not finite leaves its points as they are
    out = P.copy()
    if ok.any():
        out[ok] = correct_points(P[ok], tw[ok], pl[ok], calibration, timing)
    return np.split(out, np.cumsum(counts)[:-1])


def _corrected(frames, twists: dict, planes, calibration, timing: LineTiming) -> list:
    """Each frame's (segments, points) corrected against its plane (``planes``: one (4,) per
    frame, or None to leave the frame as it is)."""
    items, where = [], []
    for f, pl in zip(frames, planes):
        tw = twists.get(f.id)
        if tw is None or pl is None:
            where.append(None)
            continue
        segs = np.asarray(f.segments, float).reshape(-1, 2, 2)
        where.append((len(items), len(segs), len(f.points)))
        items += [(s, tw, pl) for s in segs] + [(p, tw, pl) for p in f.points]
    done = _correct_frames(items, calibration, timing)
    out = []
    for w in where:
        if w is None:
            out.append(None)
            continue
        k, ns, npt = w
        out.append((np.array(done[k:k + ns]).reshape(-1, 2, 2), list(done[k + ns:k + ns + npt])))
    return out


def corrected_sequence(meas, twists: dict, calibration, timing: LineTiming):
    """A copy of a :class:`~planecal.measurements.SequenceMeasurements` with every candidate's
    echo points and segment end points corrected (:func:`correct_points`) against each of the
    frame's planes' first one (the single plane of a plane phantom).

    ``twists`` maps frame id -> (6,); frames without one are left as they are.
    """
    planes = [f.planes[0] if len(f.planes) else None for f in meas.frames]
    done = _corrected(meas.frames, twists, planes, calibration, timing)
    frames = [f if c is None else replace(f, segments=c[0], points=c[1]) for f, c in zip(meas.frames, done)]
    return replace(meas, frames=frames)


def corrected_pose_frames(frames, twists: dict, calibration, plane_reference, timing: LineTiming) -> list:
    """The same for the frames of an unknown-plane calibration
    (:class:`planecal.unknown_plane.model.PoseFrame`): the plane is the one estimated in the
    reference frame (``UnknownPlaneOutcome.plane``), taken into each frame's marker frame.
    A PLUS recording's own poses give the twists: ``marker_twists(stamps, poses, stamps)``."""
    from planecal.geometry import invert_rigid, transform_planes

    pl = np.asarray(plane_reference, float)
    planes = [transform_planes(invert_rigid(f.reference_from_marker), pl) for f in frames]
    done = _corrected(frames, twists, planes, calibration, timing)
    return [f if c is None else replace(f, segments=c[0], points=c[1]) for f, c in zip(frames, done)]


def sweep_motion_mm(meas, twists: dict, calibration, timing: LineTiming) -> dict:
    """How far each frame's echo points move along their scan lines because of the sweep, mm:
    ``{frame id: max |s| * scale}`` over the frame's best candidate (what the correction fixes)."""
    use = [f for f in meas.frames if twists.get(f.id) is not None and len(f.planes) and len(f.points)
           and len(f.points[0])]
    items = [(np.asarray(f.points[0], float), twists[f.id], f.planes[0]) for f in use]
    done = _correct_frames(items, calibration, timing)
    return {f.id: float(np.max(np.linalg.norm((q - p) * calibration.scale, axis=1)))
            for f, (p, _, _), q in zip(use, items, done)}


def unmodelled_motion_warning(meas, twists: dict, calibration, timing: LineTiming,
                              tolerance_mm: float = DEFAULT_TOLERANCE_MM, *, sweep_note: str = "",
                              remedy: str = REMEDY) -> str | None:
    """The warning for a calibration that pairs every echo point with its frame's one pose
    although frames moved by more than ``tolerance_mm`` during their sweep (None if none did).

    ``timing`` is the scanner's (``lag.json``), or :meth:`LineTiming.worst_case` of the frame
    period when it is not known (say so in ``sweep_note``, e.g. " with a sweep of up to 87 ms").
    """
    motion = sweep_motion_mm(meas, twists, calibration, timing)
    over = {k: v for k, v in motion.items() if v > tolerance_mm}
    if not over:
        return None
    return (f"{len(over)} of {len(motion)} frames moved by more than {tolerance_mm:g} mm during their sweep (up to "
            f"{max(over.values()):.2f} mm at the image's edge){sweep_note} and the scan lines' firing times are not "
            f"modelled: the calibration is biased by the motion; {remedy}")


def calibrate_with_line_timing(meas, twists: dict, timing: LineTiming, calibrate, *, passes: int = 2,
                               tolerance_mm: float = DEFAULT_TOLERANCE_MM, final=None):
    """Calibrate a sequence of frames acquired while moving, with each echo point at its scan
    line's time.

    Parameters
    ----------
    meas : SequenceMeasurements
    twists : dict
        Frame id -> the marker's velocity (6,) at the frame's reference time.
    timing : LineTiming
    calibrate : callable(SequenceMeasurements) -> CalibrationOutcome
        The procedure (e.g. ``lambda m: calibrate_sequence(m, options=...)``).
    passes : int
        Corrections after the first calibration (each re-calibrates).
    tolerance_mm : float
        Frames whose points move more than this during the sweep are counted in the report.
    final : callable, optional
        The procedure of the last pass (default ``calibrate``): e.g. with the uncertainty,
        which the intermediate passes do not need.

    Returns
    -------
    outcome : CalibrationOutcome
        Of the last pass.
    report : dict
        ``passes`` (each pass's calibration parameters and RMS), ``sweep_motion_mm``
        (percentiles over the frames), ``frames_over_tolerance``.
    """
    out = calibrate(meas)
    history = [{"rms_px": float(out.rms_px), "params": out.calibration.params().tolist()}]
    for k in range(passes):
        run = final if final is not None and k == passes - 1 else calibrate
        out = run(corrected_sequence(meas, twists, out.calibration, timing))
        history.append({"rms_px": float(out.rms_px), "params": out.calibration.params().tolist()})
    return out, _report(history, sweep_motion_mm(meas, twists, out.calibration, timing), tolerance_mm)


def _report(history: list, motion: dict, tolerance_mm: float) -> dict:
    vals = np.array(list(motion.values())) if motion else np.zeros(0)
    return {
        "passes": history,
        "sweep_motion_mm": ({"p50": float(np.median(vals)), "p95": float(np.percentile(vals, 95)),
                             "max": float(vals.max())} if vals.size else None),
        "frames": int(vals.size),
        "frames_over_tolerance": int(np.sum(vals > tolerance_mm)),
        "tolerance_mm": float(tolerance_mm),
    }


def pose_frames_measurements(frames, plane_reference):
    """Unknown-plane frames (:class:`planecal.unknown_plane.model.PoseFrame`) as a
    :class:`~planecal.measurements.SequenceMeasurements` whose one plane per frame is
    ``plane_reference`` (4,) taken into the frame's marker frame: for :func:`sweep_motion_mm`
    and :func:`unmodelled_motion_warning`."""
    from planecal.geometry import invert_rigid, transform_planes
    from planecal.measurements.plane_lines import FrameMeasurements, SequenceMeasurements

    pl = np.asarray(plane_reference, float)
    out = [FrameMeasurements(f.id, transform_planes(invert_rigid(f.reference_from_marker), pl)[None],
                             np.asarray(f.segments, float).reshape(-1, 2, 2), np.ones(len(f.points)), list(f.points))
           for f in frames]
    return SequenceMeasurements("pose_frames", "single_plane", out)


def calibrate_pose_frames_with_line_timing(frames, twists: dict, timing: LineTiming, calibrate, *, passes: int = 2,
                                           tolerance_mm: float = DEFAULT_TOLERANCE_MM, final=None):
    """:func:`calibrate_with_line_timing` for unknown-plane frames: ``calibrate(frames)`` returns
    an :class:`~planecal.unknown_plane.procedure.UnknownPlaneOutcome`, whose plane and
    calibration correct the frames for the next pass (:func:`corrected_pose_frames`).
    Returns the last pass's outcome and the same report."""
    up = calibrate(frames)
    history = [{"rms_px": float(up.outcome.rms_px), "params": up.calibration.params().tolist()}]
    for k in range(passes):
        run = final if final is not None and k == passes - 1 else calibrate
        up = run(corrected_pose_frames(frames, twists, up.calibration, up.plane, timing))
        history.append({"rms_px": float(up.outcome.rms_px), "params": up.calibration.params().tolist()})
    motion = sweep_motion_mm(pose_frames_measurements(frames, up.plane), twists, up.calibration, timing)
    return up, _report(history, motion, tolerance_mm)
