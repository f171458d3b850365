"""Temporal calibration: the constant clock offset between a tracker and an ultrasound video.

The probe is moved up and down over a plane (the floor of a water tank). Two position signals
follow the same motion: in the video, the depth of the plane's echo line; in the tracker, the
probe's position along its principal direction of motion (or along a given direction, e.g. the
plane's normal once a spatial calibration is known). The offset is the lag that aligns them.

Convention (PLUS, ``vtkPlusTemporalCalibrationAlgo::GetMovingLagSec``): ``tracker_lag_s`` is
the time by which the tracker stream lags the video stream; it minimises the misfit between
``video(t)`` and ``tracker(t + tracker_lag_s)``. Positive: an event stamped ``t`` in the video
is stamped ``t + tracker_lag_s`` by the tracker, so the pose belonging to a video frame stamped
``t`` is the tracker's pose at ``t + tracker_lag_s`` (and PLUS's corrected tracker time is
``t_tracker - tracker_lag_s``).

Method. Like PLUS, the dense tracker signal (tens of Hz) is interpolated linearly at the sparse
video times shifted by each candidate lag (interpolating the video instead would smear its few
samples), on a fixed set of video samples that stay inside the tracker's range over the whole
searched range, so every lag is scored on the same data. Unlike PLUS:

- the score is the Pearson correlation of the two signals, i.e. the best affine fit
  ``video = a + b * tracker`` at each lag: no unit or sign convention is needed (the sign of
  ``b`` says whether the line moves deeper when the probe moves along the direction); PLUS's
  normalised SSD fixes the scale by each signal's standard deviation instead;
- the optimum of the coarse grid is refined by a bounded scalar search (tolerance 1 µs) instead of a
  fixed 1 ms grid;
- frames whose line position does not fit the aligned tracker signal (a wrongly detected line)
  are rejected (residual > 4 robust sigma and > 2 px) and the lag re-estimated;
- it refuses (raises) when the optimum lies at the edge of the searched range, and reports the
  runner-up peak, a standard error from the curvature of the misfit, and (see
  :func:`split_half_lags`) the spread over disjoint halves of the recording.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from planecal.errors import CalibrationFailedError, DatasetError, InsufficientMeasurementsError
from planecal.options import schema_default
from planecal.temporal.signals import PositionSignal

log = logging.getLogger("planecal.temporal")

DEFAULT_MAX_LAG_S = schema_default("temporal[]", "max_lag_s")  # the schema's (PLUS's default maximum moving lag)
DEFAULT_STEP_S = 0.002
MIN_SAMPLES = 20  # video samples needed in the common time range
OUTLIER_SIGMA = 4.0
# Residuals below this are never outliers: a wrongly picked line is tens of px off, while
# detection noise and time-stamp jitter times the line's speed stay near a pixel (and are not
# Gaussian: jitter x a varying speed is heavy-tailed, so 4 robust sigma alone would cut them).
OUTLIER_FLOOR = 2.0
MIN_TRACKER_SWING_MM = 5.0  # below this the probe barely moved: the lag is undetermined
MIN_VIDEO_SWING_PX = 5.0
LOW_CORRELATION = 0.9  # below: a warning
MIN_CORRELATION = 0.5  # below: refused; the tracker explains < 25 % of the line's motion
AMBIGUITY_MARGIN = 0.02


@dataclass(frozen=True, eq=False)
class LagEstimate:
    """The result of :func:`estimate_lag` (see the module docstring for the convention).

    Attributes
    ----------
    tracker_lag_s : float
        Time by which the tracker lags the video, s (PLUS's convention).
    correlation : float
        Pearson correlation of the aligned signals at the optimum (signed; its magnitude is
        the score, 1 = perfect).
    scale : float
        ``b`` of the affine fit ``video_px = a + b * tracker_mm`` (px/mm): with the plane's normal
        as direction, ``1/|b|`` is the depth pixel spacing.
    residual_rms_px, residual_rms_mm : float
        RMS misfit of the affine fit over the samples used, px, and the same expressed as tracker
        displacement (``/ |b|``), mm (PLUS reports the latter as its calibration error).
    lag_std_s : float
        Standard error of the lag from the curvature of the misfit, assuming independent
        residuals (a lower bound when they are correlated; compare :func:`split_half_lags`).
    max_lag_s, step_s : float
        The searched range ``[-max_lag_s, max_lag_s]`` and the coarse grid step.
    second_peak_lag_s, second_peak_correlation : float or None
        The best other local maximum of ``|correlation|`` (None if there is none): a value
        close to ``|correlation|`` means the motion is too regular to tell the lags apart.
    n_video_frames, n_video_used, n_tracker_samples, n_tracker_used : int
        Input sizes and the samples actually correlated.
    video_dropped, tracker_dropped : list of (int, str)
        Samples not used, with why (no line, outlier, outside the common range, invalid pose).
    lags_s, correlations : ndarray
        The coarse correlation curve.
    video, tracker : PositionSignal
        The signals used (for plots).
    warnings : list of str
    scan_line : planecal.temporal.scanline.CentralScanLine or None
        The scan line the video signal was measured along (set by the driver).
    sweep : planecal.temporal.sweep.SweepEstimate or None
        The scan lines' firing times (set by the driver).
    motion : planecal.temporal.checks.MotionCheck or None
        The motion's direction and periodicity (set by the driver).
    """

    tracker_lag_s: float
    correlation: float
    scale: float
    offset: float
    residual_rms_px: float
    residual_rms_mm: float
    lag_std_s: float
    max_lag_s: float
    step_s: float
    second_peak_lag_s: float | None
    second_peak_correlation: float | None
    n_video_frames: int
    n_video_used: int
    n_tracker_samples: int
    n_tracker_used: int
    video_dropped: list
    tracker_dropped: list
    lags_s: np.ndarray
    correlations: np.ndarray
    video: PositionSignal
    tracker: PositionSignal
    warnings: list = field(default_factory=list)
    scan_line: object = None
    sweep: object = None
    motion: object = None

    def to_dict(self) -> dict:
        """JSON-ready summary (the body of ``lag.json``)."""
        d = self.tracker.direction
        return {
            "tracker_lag_s": float(self.tracker_lag_s),
            "convention": "positive when the tracker data lags the video (PLUS): the pose of a "
                          "video frame stamped t is the tracker's pose at t + tracker_lag_s",
            "correlation": float(self.correlation),
            "residual_rms_px": float(self.residual_rms_px),
            "residual_rms_mm": float(self.residual_rms_mm),
            "lag_std_s": float(self.lag_std_s),
            "scale_px_per_mm": float(self.scale),
            "searched_range_s": [-float(self.max_lag_s), float(self.max_lag_s)],
            "grid_step_s": float(self.step_s),
            "second_peak": None if self.second_peak_lag_s is None else {
                "lag_s": float(self.second_peak_lag_s), "correlation": float(self.second_peak_correlation)},
            "tracker_direction": None if d is None else [float(x) for x in d],
            "samples": {
                "video_frames": int(self.n_video_frames), "video_used": int(self.n_video_used),
                "tracker_samples": int(self.n_tracker_samples), "tracker_used": int(self.n_tracker_used),
            },
            "video_dropped": [[int(i), r] for i, r in self.video_dropped],
            "tracker_dropped": [[int(i), r] for i, r in self.tracker_dropped],
            "warnings": list(self.warnings),
            "video_signal": "range of the plane's echo along the central scan line, px",
            "scan_line": None if self.scan_line is None else self.scan_line.to_dict(),
            "scan_line_timing": None if self.sweep is None else self.sweep.to_dict(),
            "motion": None if self.motion is None else self.motion.to_dict(),
        }


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    a = a - a.mean()
    b = b - b.mean()
    den = np.sqrt((a @ a) * (b @ b))
    return float(a @ b / den) if den > 0 else 0.0


def _range_text(s: PositionSignal) -> str:
    return f"{s.times[0]:.3f}..{s.times[-1]:.3f} s" if s.times.size else "empty"


def estimate_lag(video: PositionSignal, tracker: PositionSignal, *, max_lag_s: float = DEFAULT_MAX_LAG_S,
                 step_s: float = DEFAULT_STEP_S, reject_outliers: bool = True,
                 n_video_frames: int | None = None, n_tracker_samples: int | None = None) -> LagEstimate:
    """The tracker lag that best aligns two position signals of the same motion.

    Parameters
    ----------
    video, tracker : PositionSignal
        From :func:`video_position_signal` and :func:`tracker_position_signal` (any units).
    max_lag_s : float
        Lags searched: ``[-max_lag_s, max_lag_s]``. Keep it below half the period of the
        motion, where a sign-flipped signal would fit again.
    step_s : float
        Coarse grid step, s; the optimum is then refined continuously.
    reject_outliers : bool
        Drop video samples whose residual exceeds 4 robust sigma (and 2 px) and re-estimate.
    n_video_frames, n_tracker_samples : int, optional
        Sizes of the inputs before dropping (for the report); default the signals' sizes.

    Returns
    -------
    LagEstimate

    Raises
    ------
    DatasetError
        If the two time ranges do not overlap by enough (wrong files, or clocks offset by more
        than the two recordings' overlap).
    InsufficientMeasurementsError
        If fewer than 20 video samples remain, or a signal barely moves.
    CalibrationFailedError
        If the optimum lies at the edge of the searched range (the true lag may be outside it),
        or the signals correlate at |r| < 0.5 at best (they do not show the same motion).
    """
    if not max_lag_s > 0 or not 0 < step_s <= max_lag_s:
        raise ValueError(f"need max_lag_s > 0 and 0 < step_s <= max_lag_s, got {max_lag_s}, {step_s}")
    tv, yv, tt, yt = video.times, video.values, tracker.times, tracker.values
    n_video_frames = video.times.size + len(video.dropped) if n_video_frames is None else n_video_frames
    n_tracker_samples = tracker.times.size + len(tracker.dropped) if n_tracker_samples is None else n_tracker_samples
    if tt.size < 2 or tv.size == 0:
        raise InsufficientMeasurementsError(f"too few samples: {tv.size} video, {tt.size} tracker")
    inside = (tv - max_lag_s >= tt[0]) & (tv + max_lag_s <= tt[-1])
    if inside.sum() < MIN_SAMPLES:
        raise DatasetError(
            f"the video ({_range_text(video)}) and the tracker ({_range_text(tracker)}) overlap in "
            f"time by too little: {int(inside.sum())} video frames stay inside the tracker's range "
            f"for every lag within ±{max_lag_s:g} s, {MIN_SAMPLES} needed; are the two files one "
            f"acquisition (same clock epoch)? a smaller max lag needs less overlap"
        )
    swing_t = float(np.ptp(np.interp(tv[inside], tt, yt)))
    swing_v = float(np.ptp(yv[inside]))
    if swing_t < MIN_TRACKER_SWING_MM and tracker.unit == "mm":
        raise InsufficientMeasurementsError(
            f"the probe moves only {swing_t:.1f} mm along its principal direction while the video "
            f"runs (< {MIN_TRACKER_SWING_MM:g} mm): move it up and down over the plane by a few cm")
    if swing_v < MIN_VIDEO_SWING_PX and video.unit == "px":
        raise InsufficientMeasurementsError(
            f"the plane's line moves only {swing_v:.1f} px in the video (< {MIN_VIDEO_SWING_PX:g} px): "
            "move the probe up and down over the plane")

    dt_track = float(np.median(np.diff(tt)))
    dropped = list(video.dropped)
    dropped += [(int(i), f"outside the tracker's time range ± the searched lag {max_lag_s:g} s")
                for i in video.indices[~inside]]
    keep = inside.copy()
    lags = np.arange(-max_lag_s, max_lag_s + 0.5 * step_s, step_s)

    def score(lag, k):
        return _pearson(yv[k], np.interp(tv[k] + lag, tt, yt))

    from scipy.optimize import minimize_scalar  # here, not at the top: it cost every planecal command's start 0.5 CPU-s

    outliers: list = []
    for it in range(6):
        if keep.sum() < MIN_SAMPLES:
            raise InsufficientMeasurementsError(
                f"only {int(keep.sum())} video frames fit the tracker signal ({MIN_SAMPLES} needed)")
        r = np.array([score(L, keep) for L in lags])
        k = int(np.argmax(np.abs(r)))
        lo, hi = lags[max(k - 1, 0)], lags[min(k + 1, lags.size - 1)]
        res = minimize_scalar(lambda L, k_=keep: -abs(score(L, k_)), bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-6})
        lag = float(res.x) if -res.fun >= abs(r[k]) else float(lags[k])
        x = np.interp(tv + lag, tt, yt)
        b, a = np.polyfit(x[keep], yv[keep], 1)
        resid = yv - (a + b * x)
        if not reject_outliers or it == 5:
            break
        sigma = 1.4826 * np.median(np.abs(resid[keep] - np.median(resid[keep])))
        limit = max(OUTLIER_SIGMA * sigma, OUTLIER_FLOOR)
        new_keep = inside & (np.abs(resid) <= limit)
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
        outliers = [(int(i), f"line position off the aligned tracker signal by {resid[j]:.1f} {video.unit} "
                             f"(> {limit:.1f}: {OUTLIER_SIGMA:g} robust sigma, at least {OUTLIER_FLOOR:g})")
                    for j, i in enumerate(video.indices) if inside[j] and not keep[j]]
    corr = score(lag, keep)
    if abs(corr) < MIN_CORRELATION:
        raise CalibrationFailedError(
            f"the video and tracker signals do not follow each other: the best |r| is {abs(corr):.3f} "
            f"(at lag {lag:+.4f} s; {MIN_CORRELATION} needed): is the probe moved up and down over the "
            "plane, is the line detected in the frames, and is --transform the probe's pose?")
    if abs(lag) > max_lag_s - step_s:
        raise CalibrationFailedError(
            f"the best alignment is at the edge of the searched range (lag {lag:+.4f} s, range "
            f"±{max_lag_s:g} s, |r| = {abs(corr):.3f} there): the true offset may lie outside it, or the "
            f"recording is not of a plane while the probe moves up and down; search a larger range "
            f"(--max-lag), keeping it below half the period of the up-and-down motion")
    rms = float(np.sqrt(np.mean(resid[keep] ** 2)))
    # standard error: d(video)/d(lag) = b * tracker velocity at the aligned times
    h = 0.5 * dt_track
    vel = (np.interp(tv[keep] + lag + h, tt, yt) - np.interp(tv[keep] + lag - h, tt, yt)) / (2 * h)
    info = float(np.sum((b * vel) ** 2))
    dof = max(int(keep.sum()) - 3, 1)
    sigma2 = float(np.sum(resid[keep] ** 2)) / dof
    lag_std = float(np.sqrt(sigma2 / info)) if info > 0 else float("inf")

    absr = np.abs(r)
    peaks = [i for i in range(lags.size)
             if absr[i] >= absr[max(i - 1, 0)] and absr[i] >= absr[min(i + 1, lags.size - 1)]]
    # the main lobe: everything reachable from the optimum while |r| decreases
    lobe_lo = lobe_hi = k
    while lobe_lo > 0 and absr[lobe_lo - 1] <= absr[lobe_lo]:
        lobe_lo -= 1
    while lobe_hi < lags.size - 1 and absr[lobe_hi + 1] <= absr[lobe_hi]:
        lobe_hi += 1
    others = [i for i in peaks if i < lobe_lo or i > lobe_hi]
    second = max(others, key=lambda i: absr[i]) if others else None

    warnings = []
    if abs(corr) < LOW_CORRELATION:
        warnings.append(
            f"the aligned signals correlate only at |r| = {abs(corr):.3f} (< {LOW_CORRELATION}): the "
            "line detection or the tracking is unreliable, or the motion is not along the plane's normal")
    if second is not None and absr[second] > abs(corr) - AMBIGUITY_MARGIN:
        warnings.append(
            f"a second lag ({lags[second]:+.3f} s, |r| = {absr[second]:.3f}) fits almost as well as the "
            f"best ({lag:+.3f} s, |r| = {abs(corr):.3f}): the motion is too regular to tell them apart; "
            "record a less periodic motion or narrow the searched range")
    if outliers:
        warnings.append(f"{len(outliers)} video frame(s) rejected as outliers of the alignment")

    t_dropped = list(tracker.dropped)
    n_track_used = int(np.sum((tt >= tv[keep].min() + lag - dt_track) & (tt <= tv[keep].max() + lag + dt_track)))
    return LagEstimate(
        tracker_lag_s=lag, correlation=corr, scale=float(b), offset=float(a),
        residual_rms_px=rms, residual_rms_mm=rms / abs(b) if b != 0 else float("inf"),
        lag_std_s=lag_std, max_lag_s=float(max_lag_s), step_s=float(step_s),
        second_peak_lag_s=None if second is None else float(lags[second]),
        second_peak_correlation=None if second is None else float(r[second]),
        n_video_frames=int(n_video_frames), n_video_used=int(keep.sum()),
        n_tracker_samples=int(n_tracker_samples), n_tracker_used=n_track_used,
        video_dropped=sorted(dropped + outliers), tracker_dropped=sorted(t_dropped),
        lags_s=lags, correlations=r, video=video.subset(keep), tracker=tracker, warnings=warnings,
    )


def split_lags(video: PositionSignal, tracker: PositionSignal, parts: int = 2, **options) -> list[float]:
    """The lag estimated separately on ``parts`` disjoint, consecutive time segments of the video.

    An honest precision figure: the segments share no video frame, and their spread also shows
    errors the curvature-based ``lag_std_s`` misses (correlated residuals, a latency that
    drifts during the recording). ``std(lags) / sqrt(parts)`` estimates the standard error of
    the whole recording's lag. ``options`` are those of :func:`estimate_lag`.

    Returns
    -------
    list of float, length ``parts``
        In time order, s.
    """
    if parts < 2:
        raise ValueError(f"parts must be >= 2, got {parts}")
    edges = np.quantile(video.times, np.linspace(0.0, 1.0, parts + 1))
    out = []
    for k in range(parts):
        keep = (video.times >= edges[k]) & ((video.times < edges[k + 1]) if k < parts - 1 else (video.times <= edges[k + 1]))
        out.append(estimate_lag(video.subset(keep), tracker, **options).tracker_lag_s)
    return out


def split_half_lags(video: PositionSignal, tracker: PositionSignal, **options) -> list[float]:
    """The lag on the first and on the second half (in time) of the video: ``split_lags(parts=2)``."""
    return split_lags(video, tracker, 2, **options)
