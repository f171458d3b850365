"""The scan lines' firing times for the recordings a user calibrates: the lag document, the
marker's velocity at each frame, the correction or the warning, and what the calibration
document records (``line_timing``).

:mod:`planecal.measurements.line_timing` holds the model and the correction; this module
connects them to the inputs: ``lag.json`` of ``planecal temporal`` (``tracker_lag_s``,
``scan_line``, ``scan_line_timing``), the tracker samples of a PLUS recording (the twists come
from pose interpolation, :func:`~planecal.measurements.line_timing.marker_twists`) and, when
no timing is given, a worst-case sweep for :func:`unmodelled_motion_check`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planecal.errors import DatasetError, PlanecalError
from planecal.measurements.line_timing import (
    DEFAULT_TOLERANCE_MM,
    REMEDY,
    LineTiming,
    marker_twists,
    sweep_motion_mm,
    unmodelled_motion_warning,
)

__all__ = ["LagDocument", "MovingInputs", "moving_inputs", "WORST_CASE_MAX_SWEEP_S", "applied_record", "frame_twists", "read_lag_document",
           "unmodelled_motion_check", "worst_case_timing"]

#: The longest sweep assumed when the timing is unknown, s: a B-mode frame of 256 scan lines
#: 130 mm deep takes 45 ms at 1540 m/s; 100 ms is a 10 Hz frame rate. A recording that keeps
#: only every n-th frame has a longer frame interval than its scanner's sweep, hence the cap.
WORST_CASE_MAX_SWEEP_S = 0.1


@dataclass(frozen=True)
class LagDocument:
    """What a calibration uses of ``lag.json``.

    Attributes
    ----------
    path : Path
    tracker_lag_s : float
        PLUS's convention: the pose of a frame stamped ``t`` is the tracker's at ``t + tracker_lag_s``.
    timing : LineTiming or None
        None when the document has no scan-line timing or its sweep was not detected.
    sweep_s : float or None
    first_line : str or None
        ``"left"`` or ``"right"``: the image side fired first.
    note : str
        Why ``timing`` is None ("" when it is not).
    """

    path: Path
    tracker_lag_s: float
    timing: LineTiming | None
    sweep_s: float | None
    first_line: str | None
    note: str


def _field(doc, path, keys: str, expected: str, check):
    cur = doc
    for k in keys.split("."):
        if not isinstance(cur, dict) or k not in cur:
            raise DatasetError(f"{path}: missing field {keys!r} (expected {expected}; is it the lag.json of "
                               "planecal temporal?)")
        cur = cur[k]
    if not check(cur):
        raise DatasetError(f"{path}: {keys} = {cur!r}: expected {expected}")
    return cur


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def read_lag_document(path) -> LagDocument:
    """Read ``lag.json`` (written by ``planecal temporal``).

    Raises
    ------
    DatasetError
        A missing or unreadable file, or a missing or malformed field (the message names the
        file and the field).
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: no such file (expected the lag.json of planecal temporal)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: not a readable JSON file ({exc})") from None
    if not isinstance(doc, dict):
        raise DatasetError(f"{path}: expected a JSON object (the lag.json of planecal temporal)")
    lag = float(_field(doc, path, "tracker_lag_s", "a finite number of seconds", _finite))
    sw = doc.get("scan_line_timing")
    if sw is None:
        return LagDocument(path, lag, None, None, None, "the lag document has no scan_line_timing (written by an "
                                                            "older planecal temporal)")
    if not _field(doc, path, "scan_line_timing.detected", "true or false", lambda x: isinstance(x, bool)):
        return LagDocument(path, lag, None, None, None, "planecal temporal did not detect the scan lines' sweep "
                                                            "(scan_line_timing.detected: false)")
    _field(doc, path, "scan_line_timing.seconds_per_lateral", "a finite number (s per lateral unit)", _finite)
    _field(doc, path, "scan_line.kind", "'linear' or 'curvilinear'", lambda x: x in ("linear", "curvilinear"))
    _field(doc, path, "scan_line.lateral", "a finite number (the central scan line)", _finite)
    if doc["scan_line"]["kind"] == "curvilinear":
        _field(doc, path, "scan_line.apex_px", "[u, v] of the fan's apex, px",
               lambda x: isinstance(x, list) and len(x) == 2 and all(_finite(v) for v in x))
    sweep = sw.get("sweep_s")
    return LagDocument(path, lag, LineTiming.from_lag_document(doc), float(sweep) if _finite(sweep) else None,
                       sw.get("first_line"), "")


def frame_twists(times, poses, frame_times: dict) -> dict:
    """The marker's velocity at each frame's reference time.

    Parameters
    ----------
    times : (N,) ; poses : (N, 4, 4)
        Tracker samples (``reference_from_marker``), any order; non-finite times are left out.
    frame_times : dict
        Frame id -> the tracker time of the frame's central scan line (its stamp plus the
        tracker lag).

    Returns
    -------
    dict
        Frame id -> twist (6,) (:func:`~planecal.measurements.line_timing.marker_twists`);
        frames whose pose cannot be interpolated are left out.
    """
    t = np.asarray(times, float)
    P = np.asarray(poses, float)
    keep = np.isfinite(t) & np.all(np.isfinite(P.reshape(len(P), -1)), axis=1)
    order = np.flatnonzero(keep)[np.argsort(t[keep], kind="stable")]
    t, P = t[order], P[order]
    uniq = np.concatenate([[True], np.diff(t) > 0])
    t, P = t[uniq], P[uniq]
    if len(t) < 3 or not frame_times:
        return {}
    ids = list(frame_times)
    tw, ok = marker_twists(t, P, np.array([frame_times[i] for i in ids], float))
    return {i: tw[k] for k, i in enumerate(ids) if ok[k]}


@dataclass(frozen=True, eq=False)
class MovingInputs:
    """What the firing-time model needs of a PLUS-sourced sequence.

    Attributes
    ----------
    twists : dict
        Frame id -> the marker's velocity (6,) at the frame's reference time.
    frame_times : (F,) ndarray
        Tracker times of the frames' central scan lines (stamp + lag), s.
    images : (N, H, W) ndarray
        The video's frames (the scan lines' extent).
    lag : LagDocument or None
    lag_s : float or None
        The tracker lag the poses were interpolated with (None: the recording's own pairing).
    lag_source : str
    """

    twists: dict
    frame_times: np.ndarray
    images: np.ndarray
    lag: object
    lag_s: float | None
    lag_source: str


def moving_inputs(ds, tracking, name: str) -> MovingInputs | None:
    """The :class:`MovingInputs` of sequence ``name`` (None without a PLUS source)."""
    from planecal.io.plus import read_sequence
    from planecal.io.plus_transforms import resolve_transform

    seq = ds.sequences[name]
    src = seq.plus
    if src is None:
        return None
    video = read_sequence(Path(src.file))
    tracker = video if src.tracker is None else read_sequence(Path(src.tracker))
    T, ok, _, _ = resolve_transform(tracker, src.transform)
    track = tracking.sequences[name]
    lag_s = None if track.tracker_lag_s is None else float(track.tracker_lag_s)
    lag = read_lag_document(src.lag_document) if src.lag_document is not None else None
    if isinstance(src.tracker_lag_s, (int, float)):
        source = "dataset.yaml plus.tracker_lag_s"
    elif src.tracker_lag_s == "estimate":
        source = "estimated from the recording"
    elif lag is not None:
        source = "lag document"
    else:
        source = "none (0)" if src.tracker is not None else "none: the recording's own pairing"
    times = {f.id: float(video.timestamps[f.plus_index]) + (lag_s or 0.0) for f in track.frames if f.plus_index is not None}
    twists = frame_twists(tracker.timestamps[ok], T[ok], times)
    return MovingInputs(twists, np.array(list(times.values()), float), video.images, lag, lag_s, source)


def worst_case_timing(frame_times, images) -> tuple[LineTiming, float]:
    """A sweep as long as a frame interval (at most :data:`WORST_CASE_MAX_SWEEP_S`), over the
    scan lines seen in ``images`` (N, H, W); returns the timing and its sweep, s."""
    from planecal.temporal.scanline import central_scan_line

    t = np.sort(np.asarray([x for x in frame_times if np.isfinite(x)], float))
    period = float(np.median(np.diff(t))) if t.size > 1 else WORST_CASE_MAX_SWEEP_S
    sweep = min(period, WORST_CASE_MAX_SWEEP_S)
    return LineTiming.worst_case(sweep, central_scan_line(images=images)), sweep


def unmodelled_motion_check(meas, twists: dict, calibration, timing: LineTiming, sweep_s: float, recalibrate, *,
                            uncertainty_mm: float | None, image_size, lag: LagDocument | None = None,
                            tolerance_mm: float = DEFAULT_TOLERANCE_MM) -> tuple[str | None, dict]:
    """Whether frames moved during a (worst-case) sweep that is not modelled, and by how much
    that can bias the calibration.

    The bound on the bias is measured, not guessed: the calibration is repeated with the
    worst-case sweep modelled in either direction (``recalibrate(timing)`` returns the
    calibration of the corrected frames, one pass: the unknown-plane path refits its inliers
    from the calibration, :func:`planecal.unknown_plane.moving.refit_inliers`; the known-plane
    path recalibrates), and the larger RMS displacement of mapped points over the image is the
    bound. A warning (with the cause and the remedy) only when
    frames moved by more than ``tolerance_mm`` during the sweep *and* the bound exceeds the
    calibration's own misfit-aware uncertainty ``uncertainty_mm``: below it, modelling the
    timing would not change what the calibration can be trusted to, and the check is a
    diagnostics entry only (``record["judgement"]``). ``lag``: a lag document without a
    detected sweep, which changes the remedy.

    Returns
    -------
    warning : str or None
    record : dict
        ``worst_case_sweep_s``, ``frames``, ``frames_over_tolerance``, ``p50_mm``, ``max_mm``
        (the echo points' motion along their scan lines), ``tolerance_mm``, ``bias_bound_mm``,
        ``uncertainty_mm``, ``judgement``.
    """
    from dataclasses import replace

    from planecal.trust.metric import image_grid

    motion = sweep_motion_mm(meas, twists, calibration, timing)
    vals = np.array(list(motion.values()), float)
    record = {"worst_case_sweep_s": float(sweep_s), "frames": int(vals.size),
              "frames_over_tolerance": int(np.sum(vals > tolerance_mm)),
              "p50_mm": float(np.median(vals)) if vals.size else None,
              "max_mm": float(vals.max()) if vals.size else None, "tolerance_mm": float(tolerance_mm),
              "bias_bound_mm": None, "uncertainty_mm": None if uncertainty_mm is None else float(uncertainty_mm)}
    if record["frames_over_tolerance"] == 0:
        record["judgement"] = "the frames moved less than the tolerance during a worst-case sweep"
        return None, record
    grid = image_grid(image_size)
    X0 = grid @ calibration.h.T + calibration.translation
    bound = 0.0
    for sign in (1.0, -1.0):
        try:
            c = recalibrate(replace(timing, seconds_per_lateral=sign * timing.seconds_per_lateral))
        except PlanecalError as exc:
            # the frames' velocities come from neighbouring poses; poses far apart in time (a
            # set of separate positions, not a sweep) give velocities that describe no motion
            # during a frame, and the hypothetical correction destroys the geometry
            record["judgement"] = ("not bounded, not a warning: the calibration with a worst-case sweep modelled "
                                   f"was refused ({type(exc).__name__}); the frames' velocities, taken from "
                                   "neighbouring poses, do not describe a motion during a frame (poses far apart "
                                   "in time: separate positions rather than a sweep)")
            return None, record
        bound = max(bound, float(np.sqrt(np.mean(np.sum((grid @ c.h.T + c.translation - X0) ** 2, axis=1)))))
    record["bias_bound_mm"] = bound
    if uncertainty_mm is not None and bound <= uncertainty_mm:
        record["judgement"] = (f"modelling a worst-case sweep moves the calibration by {bound:.2f} mm, less than its "
                               f"uncertainty ({uncertainty_mm:.2f} mm): reported, not a warning")
        return None, record
    record["judgement"] = "warning"
    note = (f" with a sweep of up to {sweep_s * 1000:.0f} ms (the frame interval; the scanner's is not known; modelling "
            f"it moves the calibration by up to {bound:.2f} mm RMS over the image"
            + ("" if uncertainty_mm is None else f", more than its uncertainty {uncertainty_mm:.2f} mm") + ")")
    remedy = REMEDY if lag is None else (
        f"{lag.path.name} has no detected sweep ({lag.note}): repeat planecal temporal on a recording with a "
        "faster up-down motion over the plane, or scan more slowly")
    return unmodelled_motion_warning(meas, twists, calibration, timing, tolerance_mm, sweep_note=note,
                                     remedy=remedy), record


def applied_record(lag: LagDocument | None, lag_applied_s: float | None, report: dict | None, *,
                   lag_source: str) -> dict:
    """The calibration document's ``line_timing`` entry (docs/calibration_document.md)."""
    rec = {"lag_document": None if lag is None else lag.path.name,
           "tracker_lag_s": None if lag_applied_s is None else float(lag_applied_s),
           "tracker_lag_source": lag_source,
           "correction": "applied" if report is not None else "not applied"}
    if lag is not None and lag.timing is None:
        rec["correction_note"] = lag.note + ": the tracker lag only"
    if report is not None:
        rec.update({"sweep_s": lag.sweep_s, "first_line": lag.first_line,
                    "seconds_per_lateral": lag.timing.seconds_per_lateral, **report})
    return rec
