"""Unknown-plane frames from a PLUS recording: drops with reasons, line detection.

The poses come from :func:`planecal.io.plus_transforms.resolve_transform` (stored or composed).
"""

from __future__ import annotations

import logging

import numpy as np

from planecal.errors import DatasetError
from planecal.io.plus_transforms import resolve_transform
from planecal.unknown_plane.model import PoseFrame

log = logging.getLogger(__name__)


def shifted_poses(timestamps, poses, valid, tracker_lag_s: float):
    """The recording's own poses interpolated at each frame's time stamp plus ``tracker_lag_s``
    (PLUS's convention, :mod:`planecal.temporal.lag`): for a recording whose poses were paired
    with the frames without the lag.

    Returns
    -------
    poses : (N, 4, 4) ; valid : (N,) bool ; reasons : dict of frame index to str
    """
    from planecal.tracking.interpolate import interpolate_poses

    t = np.asarray(timestamps, float)
    ok = np.asarray(valid, bool) & np.isfinite(t)
    order = np.flatnonzero(ok)[np.argsort(t[ok], kind="stable")]
    order = order[np.concatenate([[True], np.diff(t[order]) > 0])] if order.size else order
    if order.size < 2:
        raise DatasetError("fewer than 2 frames with a valid pose and a time stamp: the tracker lag cannot be applied")
    q = np.where(np.isfinite(t), t + float(tracker_lag_s), t[order][0])
    Tq, found, why = interpolate_poses(t[order], np.asarray(poses, float)[order], q)
    found = found & np.isfinite(t)
    reasons = {i: f"no pose at its time stamp + tracker lag {tracker_lag_s:+.4f} s: {why[i] or 'no time stamp'}"
               for i in np.flatnonzero(~found)}
    return Tq, found, reasons


def frames_from_plus(seq, transform: str | None = None, *, segmentation: dict | None = None, progress=None,
                     tracker_lag_s: float = 0.0):
    """PoseFrames (plane unknown) of every usable frame of a PLUS recording.

    ``transform`` names the probe pose (default ``ProbeToReference``, composed from
    ``ProbeToTracker`` and ``ReferenceToTracker`` when only those are recorded).
    Frames with an invalid pose or image status are dropped with the reason; every other
    frame is segmented with :func:`planecal.segmentation.detect_segments` (a frame without a
    candidate is kept: the calibration reports it as "no line found").

    Returns
    -------
    frames : list of PoseFrame
    dropped : list of (frame index, reason)
    description : str
        The transform used, e.g. ``"ProbeToReference"`` or
        ``"inv(ReferenceToTracker) @ ProbeToTracker"`` (see
        :func:`planecal.io.plus_transforms.resolve_transform`).

    With a ``tracker_lag_s``, the poses are the recording's own ones at each frame's time
    stamp plus the lag (:func:`shifted_poses`); a frame outside their time range is dropped.
    """
    from planecal.segmentation import SegmentationOptions, detect_segments

    poses, valid, desc, reasons = resolve_transform(seq, transform)
    if tracker_lag_s:
        try:
            poses, valid, lag_reasons = shifted_poses(seq.timestamps, poses, valid, tracker_lag_s)
        except DatasetError as exc:
            raise DatasetError(f"{seq.path}: {exc}") from None
        reasons = {**lag_reasons, **reasons}
    if seq.images.size == 0 or seq.images.shape[1] == 0:
        raise DatasetError(f"{seq.path}: the file has no images (a tracker-only buffer?): nothing to calibrate from")
    params = SegmentationOptions.from_config(segmentation)
    frames, dropped = [], []
    for i in range(seq.n_frames):
        if not valid[i]:
            why = reasons.get(i, "invalid")
            dropped.append((i, why if why.startswith("no pose at") else f"INVALID transform: {why}"))
        elif not seq.image_valid[i]:
            dropped.append((i, "INVALID image status"))
        else:
            cands = detect_segments(seq.images[i], None, params=params)
            frames.append(PoseFrame(i, np.asarray(poses[i], float),
                                    np.asarray([c.segment for c in cands], float).reshape(-1, 2, 2),
                                    [np.asarray(c.points, float) for c in cands]))
        if progress is not None:
            progress()
    if not frames:
        raise DatasetError(f"{seq.path}: no frame has a valid {desc} and image (first: {dropped[0][1]})")
    return frames, dropped, desc


#: The speeds of sound a PLUS recording is taken at when nobody says (m/s): the scanner's soft-tissue
#: 1540, the medium water at 20 C, the imaging medium the scanner's.
SCANNER_M_S, WATER_20C_M_S = 1540.0, 1482.0


def recording_imaging_model(seq, *, kind: str = "scan_geometry", scanner_m_s: float | None = None,
                            calibration_m_s: float | None = None, imaging_m_s: float | None = None,
                            nominal_spacing_mm=None):
    """The :class:`~planecal.imaging.model.ImagingModel` of a PLUS recording: the fan its images
    outline (:func:`planecal.scan_geometry.fan_from_images`; the recording's ``ElementSpacing`` or the
    nominal spacing for its mm), the speeds given, else :data:`SCANNER_M_S` and
    :data:`WATER_20C_M_S`."""
    from planecal.imaging.model import ImagingModel
    from planecal.scan_geometry import fan_from_images

    scanner = float(scanner_m_s or SCANNER_M_S)
    spacing = nominal_spacing_mm if nominal_spacing_mm is not None else element_spacing(seq)
    return ImagingModel(kind=kind, geometry=fan_from_images(seq.images, spacing), scanner_speed=scanner,
                        calibration_speed=float(calibration_m_s or WATER_20C_M_S), imaging_speed=float(imaging_m_s or scanner),
                        image_size=(int(seq.images.shape[2]), int(seq.images.shape[1])),
                        nominal_spacing_mm=None if nominal_spacing_mm is None else tuple(float(x) for x in nominal_spacing_mm))


def element_spacing(seq) -> tuple:
    """A recording's ``ElementSpacing`` (x, y), mm/px, or (1, 1) when it has none (PLUS writes 1 1 1)."""
    try:
        sp = [float(x) for x in str((seq.header or {}).get("ElementSpacing", "")).split()]
    except ValueError:
        sp = []
    return (sp[0], sp[1]) if len(sp) >= 2 and sp[0] > 0 and sp[1] > 0 else (1.0, 1.0)


def calibrate_recording(seq, frames, dropped, *, transform: str | None = None, lag=None, lag_in_poses: bool = False,
                        options=None, nominal_spacing_mm=None, name: str | None = None, imaging=None):
    """The unknown-plane calibration of a PLUS recording's frames (``planecal calibrate
    RECORDING.mha``): :func:`planecal.unknown_plane.moving.calibrate_moving_pose_frames` with the
    marker's velocities from the recording's own poses, the scan lines' firing times when the lag
    document ``lag`` has them (else the unmodelled-motion check), the jackknife in the last pass.

    Parameters
    ----------
    seq : planecal.io.plus.PlusSequence
    frames, dropped
        :func:`frames_from_plus` of ``seq`` (with ``tracker_lag_s`` = the lag document's lag
        unless ``lag_in_poses``).
    transform : str, optional
        The pose's transform name (default ``ProbeToReference``).
    lag : planecal.measurements.moving_frames.LagDocument, optional
    lag_in_poses : bool
        The recording's poses already include the lag (the document's lag is not applied again).
    options : PlaneUnknownOptions, optional
    nominal_spacing_mm, name, imaging
        For :func:`planecal.unknown_plane.calibrate_unknown_plane` (``frames`` must already be in
        ``imaging``'s estimate's display: :func:`planecal.unknown_plane.dataset_run.displayed_frames`).

    Returns
    -------
    UnknownPlaneOutcome
    """
    from planecal.io.plus_transforms import DEFAULT_TRANSFORM
    from planecal.measurements.moving_frames import frame_twists
    from planecal.unknown_plane.moving import calibrate_moving_pose_frames
    from planecal.unknown_plane.options import PlaneUnknownOptions
    from planecal.unknown_plane.procedure import calibrate_unknown_plane

    options = options if options is not None else PlaneUnknownOptions()
    poses, valid, _, _ = resolve_transform(seq, transform or DEFAULT_TRANSFORM)
    shift = lag.tracker_lag_s if lag is not None and not lag_in_poses else 0.0
    kw = dict(options=options, nominal_spacing_mm=nominal_spacing_mm, dropped=dropped,
              image_size=(seq.images.shape[2], seq.images.shape[1]), name=name or str(seq.path.name), imaging=imaging)
    times = {f.id: float(seq.timestamps[f.id]) + shift for f in frames}
    return calibrate_moving_pose_frames(
        frames, lambda fr: calibrate_unknown_plane(fr, jackknife=False, **kw),
        final=lambda fr: calibrate_unknown_plane(fr, **kw), twists=frame_twists(seq.timestamps[valid], poses[valid], times),
        frame_times=list(times.values()), images=seq.images, lag=lag,
        lag_applied_s=shift if lag is not None else None,
        lag_source=("lag document" if shift else "already in the recording's poses (--lag-in-poses)")
        if lag is not None else "none", refine_points=options.refine.points)
