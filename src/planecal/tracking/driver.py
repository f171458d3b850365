"""Track a whole dataset: intrinsics, phantom poses, probe poses, marker-frame phantom geometry."""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from planecal.errors import DatasetError, InsufficientMeasurementsError, PlanecalError
from planecal.geometry import invert_rigid, pose_problem, transform_planes
from planecal.io.images import read_image
from planecal.tracking.board import find_board
from planecal.tracking.intrinsics import Intrinsics, calibrate_intrinsics
from planecal.tracking.options import TrackingOptions
from planecal.tracking.pose import estimate_pose
from planecal.tracking.result import FrameTrack, PhantomPose, SequenceTrack, TrackingResult

__all__ = ["track_dataset", "DEFAULT_MAX_RMS_PX"]

log = logging.getLogger("planecal.tracking")

# Clean detections reproject at 0.05-0.3 px; a mis-detected grid or a smeared board at
# several px. 1 px keeps every honest frame and rejects the broken ones.
DEFAULT_MAX_RMS_PX = TrackingOptions().max_rms_px  # the schema's tracking.max_rms_px


def _rel(ds, p) -> str | None:
    if p is None:
        return None
    try:
        return str(Path(p).relative_to(ds.root))
    except ValueError:
        return str(p)


def as_progress(callback):
    """A ``progress(done, total, message)`` callable from ``callback``, which may also be a
    logger's method such as ``log.info`` (called as ``log.info("%s: %d/%d", message, done,
    total)``), or None."""
    import logging

    if callback is None:
        return None
    if isinstance(getattr(callback, "__self__", None), (logging.Logger, logging.LoggerAdapter)):
        return lambda done, total, message: callback("%s: %d/%d", message, done, total)
    return callback


class _Progress:
    def __init__(self, callback, total: int):
        self.callback, self.total, self.done = as_progress(callback), total, 0

    def step(self, message: str) -> None:
        self.done += 1
        if self.callback is not None:
            self.callback(self.done, self.total, message)


def _board_text(ds, marker: str) -> str:
    b = ds.markers[marker]
    return f"board {b.rows}x{b.columns} (rows x columns of inner corners, {b.columns} along the marker's x axis, markers.{marker})"


def _phantom_geometry(ds, phantom_name: str):
    ph = ds.phantoms[phantom_name]
    planes = None if ph.planes is None else np.asarray(ph.planes, dtype=float)
    wires = None
    if ph.wires:
        wires = np.array([[w.point, w.direction] for w in ph.wires], dtype=float)  # (W, 2, 3)
    ids = None if not ph.wires else [w.id for w in ph.wires]
    return planes, wires, ids


def _marker_geometry(camera_from_marker, camera_from_phantom, planes, wires):
    """Phantom planes (P, 4) and wires (W, 2, 3) mapped into the marker frame."""
    marker_from_phantom = invert_rigid(camera_from_marker) @ camera_from_phantom
    pm = None if planes is None else transform_planes(marker_from_phantom, planes)
    wm = None
    if wires is not None:
        R, t = marker_from_phantom[:3, :3], marker_from_phantom[:3, 3]
        wm = np.stack([wires[:, 0] @ R.T + t, wires[:, 1] @ R.T], axis=1)
    return pm, wm


# --------------------------------------------------------------------------- camera mode
def _intrinsics(ds, progress, workers) -> Intrinsics:
    cam = ds.camera
    if cam.matrix is not None:
        dist = np.zeros(5) if cam.distortion is None else np.asarray(cam.distortion, dtype=float)
        return Intrinsics(np.asarray(cam.matrix, dtype=float), dist, image_size=tuple(cam.image_size))
    b = cam.calibration_board
    try:
        intr = calibrate_intrinsics(cam.calibration_images, b, image_size=cam.image_size, progress=progress,
                                    workers=workers)
    except InsufficientMeasurementsError as exc:
        raise DatasetError(
            f"{ds.file}: camera.calibration: {exc}; check camera.calibration.board rows/columns "
            f"({b.rows}x{b.columns} inner corners, not squares) and camera.image_size"
        ) from None
    for k, reason in intr.dropped:
        log.info("intrinsics: %s dropped: %s", _rel(ds, cam.calibration_images[k]), reason)
    return intr


def _phantom_pose_camera(ds, name: str, intr: Intrinsics, max_rms_px: float) -> PhantomPose:
    ph = ds.phantoms[name]
    if ph.pose is not None:
        return PhantomPose(name, np.asarray(ph.pose, dtype=float), "given")
    if ph.pose_image is None or ph.marker is None:
        raise DatasetError(f"{ds.file}: phantoms.{name}: needs a 'pose' or a 'pose_image' with a 'marker'")
    board = ds.markers[ph.marker]
    img = read_image(ph.pose_image, expected_size=ds.camera.image_size, what=f"phantom {name!r} pose image")
    corners, reason = find_board(img, board)
    if corners is None:
        raise DatasetError(
            f"{ph.pose_image}: phantom {name!r}: {reason}: check markers.{ph.marker} rows/columns "
            f"(inner corners, not squares) and that the image shows the whole board"
        )
    try:
        pose = estimate_pose(corners, board, intr)
    except ValueError as exc:
        raise DatasetError(f"{ph.pose_image}: phantom {name!r}: {exc}") from None
    if pose.rms_px > max_rms_px:
        raise DatasetError(
            f"{ph.pose_image}: phantom {name!r}: {_board_text(ds, ph.marker)} reprojects at "
            f"{pose.rms_px:.2f} px RMS > {max_rms_px:g} px: check markers.{ph.marker}.square_mm, the "
            "camera intrinsics, and that the board is flat and sharp"
        )
    log.info("phantom %s: pose from %s, RMS %.3f px", name, _rel(ds, ph.pose_image), pose.rms_px)
    return PhantomPose(name, pose.camera_from_marker, "pose_image", pose.rms_px, pose.n_points)


def _track_camera_frame(ds, frame, board, intr, max_rms_px):
    """((pose, corners), "") or (None, reason)."""
    if frame.problem:  # found by the loader: an unreadable or wrongly sized image
        return None, frame.problem
    try:
        img = read_image(frame.camera, expected_size=ds.camera.image_size, what=f"camera frame {frame.id}")
    except DatasetError as exc:
        return None, str(exc)
    corners, reason = find_board(img, board)
    if corners is None:
        return None, f"{_rel(ds, frame.camera)}: probe {reason}"
    try:
        pose = estimate_pose(corners, board, intr)
    except ValueError as exc:
        return None, f"{_rel(ds, frame.camera)}: {exc}"
    if not np.isfinite(pose.rms_px) or pose.rms_px > max_rms_px:
        return None, f"{_rel(ds, frame.camera)}: probe board reprojection RMS {pose.rms_px:.2f} px > {max_rms_px:g} px"
    return (pose, corners), ""


def _track_frames_camera(ds, key, label, phantom, frames, geometry, cam_from_ph, intr, max_rms_px, prog, workers):
    board = ds.markers["probe"]
    planes, wires, wire_ids = geometry

    def one(frame):
        return _track_camera_frame(ds, frame, board, intr, max_rms_px)

    if workers > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            outs = []
            for out in pool.map(one, frames):
                outs.append(out)
                prog.step(f"{key}: tracking the probe")
    else:
        outs = []
        for frame in frames:
            outs.append(one(frame))
            prog.step(f"{key}: tracking the probe")
    kept, dropped = [], []
    for frame, (found, reason) in zip(frames, outs):
        if found is None:
            dropped.append((frame.id, reason))
            log.debug("%s frame %s dropped: %s", key, frame.id, reason)
            continue
        pose, corners = found
        pm, wm = _marker_geometry(pose.camera_from_marker, cam_from_ph, planes, wires)
        kept.append(FrameTrack(frame.id, pose.camera_from_marker, pose.rms_px, pose.n_points, pm, wm,
                               _rel(ds, frame.ultrasound), corners=np.round(corners, 4)))
    if frames and not kept:
        first = dropped[0][1]
        raise DatasetError(
            f"{ds.file}: {label}: the probe {_board_text(ds, 'probe')} was not usable in any of the "
            f"{len(frames)} camera frames (first: {first}); check markers.probe rows/columns (inner "
            "corners, not squares) and that the camera images show the probe's board"
        )
    _log_summary(key, kept, dropped)
    return SequenceTrack(key, phantom, kept, dropped, wire_ids)


def _log_summary(key, kept, dropped):
    rms = [f.rms_px for f in kept if f.rms_px is not None]
    tail = f", RMS median {np.median(rms):.3f} px, max {np.max(rms):.3f} px" if rms else ""
    log.info("%s: %d frames kept, %d dropped%s", key, len(kept), len(dropped), tail)


# --------------------------------------------------------------------------- tracker mode
def _pose_problem(T: np.ndarray) -> str:
    """Why a tracker pose (4, 4) is unusable, or ''."""
    why = pose_problem(T, rigid_tol=1e-3, last_row_tol=1e-6)
    return f"pose unusable: {why}: is it the probe marker's pose?" if why else ""


def _track_frames_given(ds, key, label, phantom, frames, geometry, cam_from_ph, prog):
    planes, wires, wire_ids = geometry
    kept, dropped = [], []
    for frame in frames:
        prog.step(f"{key}: reading poses")
        if frame.problem:  # found by the loader: an unreadable image or an invalid pose
            dropped.append((frame.id, frame.problem))
            continue
        if frame.pose is None:
            dropped.append((frame.id, "no pose given"))
            continue
        T = np.asarray(frame.pose, dtype=float)
        why = _pose_problem(T)
        if why:
            dropped.append((frame.id, why))
            continue
        pm, wm = _marker_geometry(T, cam_from_ph, planes, wires)
        kept.append(FrameTrack(frame.id, T, None, None, pm, wm, _rel(ds, frame.ultrasound)))
    if frames and not kept:
        raise DatasetError(f"{ds.file}: {label}: no frame has a usable pose")
    _log_summary(key, kept, dropped)
    return SequenceTrack(key, phantom, kept, dropped, wire_ids)


def _track_plus(ds, key, seq, geometry, cam_from_ph, prog, cache):
    from planecal.io.plus import read_sequence

    src = seq.plus
    path = Path(src.file)
    if path not in cache:
        cache[path] = read_sequence(path)
    ps = cache[path]
    w, h = ds.ultrasound.image_size
    if ps.images.shape[1:] != (h, w):
        raise DatasetError(f"{path}: sequences.{key}.plus.file: frames are {ps.images.shape[2]}x{ps.images.shape[1]} px, "
                           f"expected {w}x{h} px (width x height, ultrasound.image_size)")
    if src.tracker is not None or src.tracker_lag_s is not None or src.lag_document is not None:
        return _track_plus_timed(ds, key, seq, ps, geometry, cam_from_ph, prog, cache)
    if src.transform not in ps.transforms:
        raise DatasetError(
            f"{path}: sequences.{key}.plus.transform: no transform {src.transform!r} in the file "
            f"(available: {', '.join(sorted(ps.transforms)) or 'none'})"
        )
    F = ps.n_frames
    indices = list(range(F)) if src.frames == "all" else [int(i) for i in src.frames]
    bad = [i for i in indices if not 0 <= i < F]
    if bad:
        raise DatasetError(f"{path}: sequences.{key}.plus.frames: indices {bad[:5]} outside 0..{F - 1}")
    reasons = dict(ps.dropped(src.transform))
    T_all, valid = ps.transforms[src.transform], ps.valid[src.transform]
    planes, wires, wire_ids = geometry
    kept, dropped = [], []
    for i in indices:
        prog.step(f"{key}: reading PLUS poses")
        if not valid[i]:
            dropped.append((i, f"{_rel(ds, path)} frame {i}: {src.transform} {reasons.get(i, 'invalid')}"))
            continue
        if not ps.image_valid[i]:
            dropped.append((i, f"{_rel(ds, path)} frame {i}: image status invalid"))
            continue
        why = _pose_problem(np.asarray(T_all[i], dtype=float))
        if why:
            dropped.append((i, f"{_rel(ds, path)} frame {i}: {src.transform} {why}"))
            continue
        pm, wm = _marker_geometry(T_all[i], cam_from_ph, planes, wires)
        kept.append(FrameTrack(i, np.asarray(T_all[i], dtype=float), None, None, pm, wm, None, i))
    if indices and not kept:
        raise DatasetError(
            f"{path}: sequences.{key}: every selected frame's {src.transform} is invalid "
            f"(first: {dropped[0][1]}); check plus.transform and the tracker's recording"
        )
    if len(kept) > 1 and all(np.array_equal(f.camera_from_marker, kept[0].camera_from_marker) for f in kept[1:]):
        raise DatasetError(
            f"{path}: sequences.{key}: all {len(kept)} frames have the same {src.transform}: the tracker did "
            "not update (a frozen or disconnected tool?); a calibration needs the probe moved between frames"
        )
    _log_summary(key, kept, dropped)
    return SequenceTrack(key, seq.phantom, kept, dropped, wire_ids, _rel(ds, path))


def _track_plus_timed(ds, key, seq, video, geometry, cam_from_ph, prog, cache):
    """PLUS frames whose poses are interpolated from a tracker stream at the frames' time stamps
    plus the tracker lag (given, or estimated from the recording); see docs/dataset_format.md."""
    from planecal.io.plus import read_sequence
    from planecal.io.plus_transforms import resolve_transform
    from planecal.tracking.interpolate import interpolate_poses

    src = seq.plus
    field_ = f"sequences.{key}.plus"
    tpath = Path(src.tracker) if src.tracker is not None else Path(src.file)
    if tpath not in cache:
        cache[tpath] = read_sequence(tpath)
    tracker = cache[tpath]
    try:
        T, ok, how, reasons = resolve_transform(tracker, src.transform)
    except DatasetError as exc:
        raise DatasetError(f"{field_}.transform: {exc}") from None
    ts = tracker.timestamps
    ok = ok & np.isfinite(ts)
    if ok.sum() < 2:
        raise DatasetError(f"{tpath}: {field_}: fewer than 2 tracker samples with a valid {how} and a time stamp")
    lag = src.tracker_lag_s
    if src.lag_document is not None:
        from planecal.measurements.moving_frames import read_lag_document

        try:
            doc = read_lag_document(src.lag_document)
        except DatasetError as exc:
            raise DatasetError(f"{ds.file}: {field_}.lag_document: {exc}") from None
        if lag is None:
            lag = doc.tracker_lag_s
            log.info("%s: tracker lag %+.2f ms from %s", key, lag * 1000, _rel(ds, src.lag_document))
    if lag == "estimate":
        from planecal.dataset.frames import ultrasound_mask
        from planecal.temporal.driver import temporal_calibration

        try:
            est, _ = temporal_calibration(video, tracker, transform=src.transform, mask=ultrasound_mask(ds))
        except PlanecalError as exc:
            raise DatasetError(f"{ds.file}: {field_}.tracker_lag_s: estimate: {exc}") from None
        lag = est.tracker_lag_s
        log.info("%s: tracker lag estimated %+.2f ms (|r| = %.4f, residual %.2f px, standard error %.2f ms)",
                 key, lag * 1000, abs(est.correlation), est.residual_rms_px, est.lag_std_s * 1000)
        for w in est.warnings:
            log.warning("%s: temporal calibration: %s", key, w)
    elif lag is None:
        lag = 0.0
        log.warning("%s: separate video and tracker streams but no %s.tracker_lag_s: assuming the clocks agree "
                    "(lag 0); estimate it with 'tracker_lag_s: estimate' or 'planecal temporal'", key, field_)
    lag = float(lag)
    order = np.flatnonzero(ok)[np.argsort(ts[ok], kind="stable")]
    try:
        T_q, found, why_q = interpolate_poses(ts[order], T[order], video.timestamps + lag)
    except ValueError as exc:
        raise DatasetError(f"{tpath}: {field_}: tracker samples cannot be interpolated: {exc}") from None
    F = video.n_frames
    indices = list(range(F)) if src.frames == "all" else [int(i) for i in src.frames]
    bad = [i for i in indices if not 0 <= i < F]
    if bad:
        raise DatasetError(f"{src.file}: {field_}.frames: indices {bad[:5]} outside 0..{F - 1}")
    planes, wires, wire_ids = geometry
    kept, dropped = [], []
    vname = _rel(ds, src.file)
    for i in indices:
        prog.step(f"{key}: interpolating PLUS poses")
        if not video.image_valid[i]:
            dropped.append((i, f"{vname} frame {i}: image status invalid"))
            continue
        if not np.isfinite(video.timestamps[i]):
            dropped.append((i, f"{vname} frame {i}: no time stamp"))
            continue
        if not found[i]:
            dropped.append((i, f"{vname} frame {i}: no tracker pose: {why_q[i]} (tracker lag {lag:+.4f} s)"))
            continue
        why = _pose_problem(T_q[i])
        if why:
            dropped.append((i, f"{vname} frame {i}: interpolated {how} {why}"))
            continue
        pm, wm = _marker_geometry(T_q[i], cam_from_ph, planes, wires)
        kept.append(FrameTrack(i, T_q[i], None, None, pm, wm, None, i))
    if indices and not kept:
        raise DatasetError(
            f"{ds.file}: {field_}: no frame has a tracker pose (first: {dropped[0][1]}); check that the "
            f"two files are one acquisition and the tracker lag"
        )
    log.info("%s: poses %s from %s interpolated at the video time stamps %+.4f s", key, how, _rel(ds, tpath), lag)
    _log_summary(key, kept, dropped)
    return SequenceTrack(key, seq.phantom, kept, dropped, wire_ids, vname, lag)


# --------------------------------------------------------------------------- driver
@contextmanager
def opencv_single_threaded():
    """OpenCV's own worker threads off for the enclosed calls, restored after.

    With them, OpenCV 5.0 returns board poses that differ from run to run (by ~1e-5 in the
    marker-frame planes of the same images), which breaks planecal's same-input-same-bytes
    rule; the tracking stage parallelises over frames instead (``workers``).
    """
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


def track_dataset(dataset, *, max_rms_px: float = DEFAULT_MAX_RMS_PX, progress=None, workers: int = 1) -> TrackingResult:
    """Track every frame of a dataset.

    Camera mode: intrinsics (given, or calibrated from ``camera.calibration``), each used
    phantom's ``camera_from_phantom`` (given, or from its ``pose_image``), the probe board's
    ``camera_from_marker`` in every frame of every sequence and of the validation, and per frame
    the phantom planes (and wires) in the marker frame::

        plane_marker = transform_planes(inv(camera_from_marker) @ camera_from_phantom, plane_phantom)

    Tracker mode: the poses are the frames' ``pose`` matrices or a PLUS file's transform.

    A frame whose image is unreadable, whose board is not found or reprojects above
    ``max_rms_px``, or whose tracker pose is invalid, is dropped and its (id, reason)
    recorded in :attr:`SequenceTrack.dropped`.

    Parameters
    ----------
    dataset : Dataset or str or Path
        A loaded dataset or its folder.
    max_rms_px : float
        Reprojection-RMS threshold for a board pose, px.
    progress : callable(done, total, message), optional
        Called after each image or pose; a logger's method (e.g. ``log.info``) is also
        accepted.
    workers : int
        Threads for the per-frame detection (OpenCV releases the GIL).

    Returns
    -------
    TrackingResult

    Raises
    ------
    DatasetError
        If a phantom's board is not found (or reprojects badly) in its pose image, if the
        intrinsics cannot be computed, or if every frame of a sequence is dropped; the
        message names the file and the likely cause.
    """
    from planecal.dataset import load as load_dataset

    ds = dataset if hasattr(dataset, "sequences") else load_dataset(dataset)
    used = sorted({s.phantom for s in ds.sequences.values()} | ({ds.validation.phantom} if ds.validation else set()))
    cache: dict = {}
    n_frames = sum(len(s.frames) for s in ds.sequences.values()) + (len(ds.validation.frames) if ds.validation else 0)
    if ds.tracking == "tracker":
        from planecal.io.plus import read_sequence

        for seq in ds.sequences.values():
            if seq.plus is not None:
                path = Path(seq.plus.file)
                if path not in cache:
                    cache[path] = read_sequence(path)
                n_frames += cache[path].n_frames if seq.plus.frames == "all" else len(seq.plus.frames)
    prog = _Progress(progress, n_frames)
    sequences: dict[str, SequenceTrack] = {}
    validation = None

    if ds.tracking == "camera":
        with opencv_single_threaded():
            intr = _intrinsics(ds, as_progress(progress), workers)
            phantoms = {name: _phantom_pose_camera(ds, name, intr, max_rms_px) for name in used}
            for key, seq in ds.sequences.items():
                sequences[key] = _track_frames_camera(
                    ds, key, f"sequences.{key}", seq.phantom, seq.frames, _phantom_geometry(ds, seq.phantom),
                    phantoms[seq.phantom].camera_from_phantom, intr, max_rms_px, prog, workers)
            if ds.validation:
                v = ds.validation
                validation = _track_frames_camera(
                    ds, "validation", "validation", v.phantom, v.frames, _phantom_geometry(ds, v.phantom),
                    phantoms[v.phantom].camera_from_phantom, intr, max_rms_px, prog, workers)
        return TrackingResult(ds.name, "camera", float(max_rms_px), intr, phantoms, sequences, validation)

    phantoms = {}
    for name in used:
        ph = ds.phantoms[name]
        if ph.pose_unknown:  # estimated with the calibration: poses only, no marker-frame planes
            phantoms[name] = PhantomPose(name, np.eye(4), "unknown")
            continue
        if ph.pose is None:
            raise DatasetError(f"{ds.file}: phantoms.{name}.pose: required with tracking: tracker")
        phantoms[name] = PhantomPose(name, np.asarray(ph.pose, dtype=float), "given")
    for key, seq in ds.sequences.items():
        geom = _phantom_geometry(ds, seq.phantom)
        T_ph = phantoms[seq.phantom].camera_from_phantom
        if seq.plus is not None:
            sequences[key] = _track_plus(ds, key, seq, geom, T_ph, prog, cache)
        else:
            sequences[key] = _track_frames_given(ds, key, f"sequences.{key}", seq.phantom, seq.frames, geom, T_ph, prog)
    if ds.validation:
        v = ds.validation
        validation = _track_frames_given(ds, "validation", "validation", v.phantom, v.frames,
                                         _phantom_geometry(ds, v.phantom), phantoms[v.phantom].camera_from_phantom, prog)
    return TrackingResult(ds.name, "tracker", None, None, phantoms, sequences, validation)
