"""When each scan line was fired: the sweep time of a frame and its direction, from the recording.

A scanner fires its scan lines one after another across the frame. While the probe moves,
each scan line sees the plane where it is at its own instant, so a plane moving along the
scan lines at depth rate ``rho_dot`` is drawn tilted: the range at lateral coordinate ``l``
is the central range at time ``t + k (l - l_c)``, and the line's slope along the scan lines
gains ``k * rho_dot``. ``k`` (s per lateral unit) is the sweep rate: positive when the scan
lines on the left (smaller column or angle) are fired first; the sweep time is ``|k|`` times
the lateral extent of the imaged scan lines.

:func:`estimate_sweep` measures ``k`` twice, independently:

1. **From the tilts** (the estimate used). Each frame's slope along the scan lines is
   regressed on the depth rate the tracker predicts at the aligned time (its position along
   the motion, times the fitted px/mm scale), with the probe's orientation (its rotation
   vector relative to the mean, three components) and the central range as further
   regressors, so that real tilts of the probe, which the tracker sees, are not taken for
   timing. The slope is the difference of the ranges a quarter of the extent either side
   of the centre. For a curvilinear probe slope and rate are divided by the central range
   (a flat plane seen from the apex has ``rho(l) = D / cos(l - l_n)``), and the rate is
   multiplied by the finite difference's exact factor for that plane,
   ``cos(l_n) (1 / cos(h - l_n) + 1 / cos(h + l_n)) / 2`` (``h`` the half span, ``l_n`` the
   angle of the line's normal from the central ray), so that ``k`` is not biased by the fan
   (by 4-7 % without it). The partial correlation of slope and rate tests the firing-time
   explanation of the tilts.
2. **From the scan lines' own lags** (a check). Each scan line's range over the frames is a
   signal of its own; aligned with the tracker like the central one, its lag is the central
   lag plus ``k (l - l_c)``. The least-squares slope of the lags of five scan lines (10 % to
   90 % of the extent) against their lateral coordinate is a second ``k``; it is less precise
   (the probe's rocking moves the off-centre scan lines' ranges, which the tracker's position
   signal does not contain), and the lags re-timed with the first ``k`` (``timed_lag_s``)
   should agree across the image.

Standard errors are the spread over the four quarters of the recording (residuals are
correlated in time, so formal least-squares errors are too small); ``k`` counts as detected
beyond three of them.

Whether a frame's time stamp marks the start, the middle or the end of its sweep cannot be
told from a recording: it is a constant and part of the clock offset. The lag of the central
scan line therefore refers the stamp to the middle of the sweep: a frame stamped ``t`` shows
the scan line at ``l`` as the tracker saw the probe at ``t + tracker_lag_s + k (l - l_c)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planecal.errors import PlanecalError

__all__ = ["SweepEstimate", "estimate_sweep", "scan_line_times"]

SLOPE_HALF_SPAN = 0.25  # slope from the ranges at the centre -+ this fraction of the extent
DETECTION_SIGMA = 3.0
LAG_FRACTIONS = (0.1, 0.3, 0.5, 0.7, 0.9)  # scan lines whose own lags are reported
OUTLIER_SIGMA = 4.0


@dataclass(frozen=True)
class SweepEstimate:
    """The sweep rate of the scan lines and what it explains.

    Attributes
    ----------
    seconds_per_lateral : float
        ``k`` from the tilt regression: the time from one scan line to the next per lateral
        unit (s per column, or per rad for a curvilinear probe); positive when the left side
        is fired first.
    std : float
        Its standard error (spread over the recording's quarters).
    lateral_extent : float
        Of the imaged scan lines (columns, or rad).
    lags_seconds_per_lateral, lags_std : float
        ``k`` from the scan lines' own lags, and its standard error (NaN if too few aligned).
    correlation : float
        Partial correlation of the line's slope with the depth rate (orientation and range
        regressed out): near +-1 when timing explains the tilts.
    n_frames : int
    tilt_std_deg, residual_tilt_std_deg : float
        The line's tilt (linear: ``atan`` of the slope; curvilinear: of the normalised slope)
        over the frames, and what is left of it after the regression.
    sweep_motion_mm : dict
        Percentiles (``p50``, ``p95``, ``max``) of the plane's displacement along the scan
        lines during one sweep, mm of tracker motion (``|rho_dot| * sweep / |scale|``).
    scan_line_lags : list of dict
        For scan lines across the image (``fraction`` of the extent, ``lateral``): the lag
        of that scan line's range signal with the frame's time stamp (``raw_lag_s``) and with
        the scan line's own time from the tilt regression's ``k`` (``timed_lag_s``). A
        consistent timing model makes the second constant across the image.
    """

    seconds_per_lateral: float
    std: float
    lateral_extent: float
    lags_seconds_per_lateral: float
    lags_std: float
    correlation: float
    n_frames: int
    tilt_std_deg: float
    residual_tilt_std_deg: float
    sweep_motion_mm: dict
    scan_line_lags: list = field(default_factory=list)

    @property
    def sweep_s(self) -> float:
        """Time from the first to the last scan line, s."""
        return abs(self.seconds_per_lateral) * self.lateral_extent

    @property
    def sweep_std_s(self) -> float:
        return self.std * self.lateral_extent

    @property
    def detected(self) -> bool:
        return abs(self.seconds_per_lateral) > DETECTION_SIGMA * self.std

    @property
    def first_line(self) -> str | None:
        """``"left"`` or ``"right"``: the side of the image fired first (None if not detected)."""
        if not self.detected:
            return None
        return "left" if self.seconds_per_lateral > 0 else "right"

    def to_dict(self) -> dict:
        """JSON-ready (non-finite numbers as None)."""
        num = lambda x: float(x) if np.isfinite(x) else None  # noqa: E731
        return {
            "detected": bool(self.detected),
            "sweep_s": num(self.sweep_s),
            "sweep_std_s": num(self.sweep_std_s),
            "first_line": self.first_line,
            "seconds_per_lateral": num(self.seconds_per_lateral),
            "lateral_extent": float(self.lateral_extent),
            "from_scan_line_lags": _finite_or_none({
                "sweep_s": abs(self.lags_seconds_per_lateral) * self.lateral_extent,
                "sweep_std_s": self.lags_std * self.lateral_extent,
                "seconds_per_lateral": self.lags_seconds_per_lateral}),
            "slope_rate_correlation": num(self.correlation),
            "frames": int(self.n_frames),
            "tilt_std_deg": num(self.tilt_std_deg),
            "residual_tilt_std_deg": num(self.residual_tilt_std_deg),
            "sweep_motion_mm": _finite_or_none(self.sweep_motion_mm),
            "scan_line_lags": self.scan_line_lags,
            "time_reference": "the lag refers to the central scan line, i.e. the middle of the sweep; a frame "
                              "stamped t shows the scan line at lateral l as the tracker saw the probe at "
                              "t + tracker_lag_s + seconds_per_lateral * (l - l_centre); whether the device "
                              "stamps the start, middle or end of a frame is part of the offset",
        }


def _finite_or_none(d: dict) -> dict:
    return {k: (float(v) if np.isfinite(v) else None) for k, v in d.items()}


def scan_line_times(times, laterals, lateral_centre: float, seconds_per_lateral: float) -> np.ndarray:
    """The instants (..., K) at which scan lines ``laterals`` (K,) of frames stamped ``times``
    (...,) were fired, on the frames' clock referred to the central scan line."""
    t = np.asarray(times, float)[..., None]
    return t + seconds_per_lateral * (np.asarray(laterals, float) - lateral_centre)


def _regress(y, X):
    """Least squares with one round of outlier rejection; coefficients, kept mask, residuals."""
    keep = np.all(np.isfinite(X), axis=1) & np.isfinite(y)
    for _ in range(2):
        coef, *_ = np.linalg.lstsq(X[keep], y[keep], rcond=None)
        r = y - X @ coef
        mad = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep])))
        new = keep & (np.abs(r) <= OUTLIER_SIGMA * max(mad, 1e-12))
        if np.array_equal(new, keep) or new.sum() < X.shape[1] + 3:
            break
        keep = new
    return coef, keep, r


def estimate_sweep(video, scan_line, tracker, tracker_times, tracker_poses, lag: float, scale: float, *,
                   lag_options=None) -> SweepEstimate:
    """The sweep rate of the scan lines from the lines' slopes and the tracker's motion.

    Parameters
    ----------
    video : PositionSignal
        The video signal used for the lag, with ``lines`` (N, 3).
    scan_line : planecal.temporal.scanline.CentralScanLine
    tracker : PositionSignal
        The probe's position along its motion (mm).
    tracker_times, tracker_poses : array_like, (M,), (M, 4, 4)
        Valid tracker samples, increasing time (for the probe's orientation).
    lag, scale : float
        The estimated tracker lag (s) and the px/mm scale of the aligned fit.
    lag_options : dict, optional
        Passed to :func:`planecal.temporal.lag.estimate_lag` for the scan lines' own lags.

    Returns
    -------
    SweepEstimate

    Raises
    ------
    planecal.errors.InsufficientMeasurementsError
        If fewer than 12 frames give a slope.
    """
    from scipy.spatial.transform import Rotation

    from planecal.errors import InsufficientMeasurementsError
    from planecal.tracking.interpolate import interpolate_poses

    if video.lines is None:
        raise ValueError("estimate_sweep needs the video signal's lines")
    lc, ext = scan_line.lateral, scan_line.extent
    half = SLOPE_HALF_SPAN * ext
    rho = scan_line.ranges(video.lines, [lc - half, lc, lc + half])
    curvi = scan_line.geometry.kind == "curvilinear"
    norm = rho[:, 1] if curvi else np.ones(len(rho))
    slope = (rho[:, 2] - rho[:, 0]) / (2 * half) / norm
    factor = _fan_factor(video.lines, scan_line, half) if curvi else np.ones(len(rho))
    tq = video.times + lag
    h = float(np.median(np.diff(tracker_times)))
    pose_at = lambda q: interpolate_poses(tracker_times, tracker_poses, q, max_gap_s=np.inf)  # noqa: E731
    (P0, f0, _), (Pm, fm, _), (Pp, fp, _) = pose_at(tq), pose_at(tq - h), pose_at(tq + h)
    found = f0 & fm & fp
    rv = np.full((tq.size, 3), np.nan)
    rate = np.full(tq.size, np.nan)
    g = np.full(3, np.nan)
    if found.sum() >= 12:
        mean_rot = Rotation.from_matrix(P0[found, :3, :3]).mean().inv()
        feats = lambda P: np.column_stack([P[found, :3, 3], (mean_rot * Rotation.from_matrix(P[found, :3, :3])).as_rotvec()])  # noqa: E731
        F0 = feats(P0)
        rv[found] = F0[:, 3:]
        # the central range as the probe's pose predicts it (translation and rotation, linear),
        # differentiated in time: the depth rate along the central scan line
        A = np.column_stack([np.ones(found.sum()), F0 - F0.mean(axis=0)])
        good = np.isfinite(rho[found, 1])
        coef_d, *_ = np.linalg.lstsq(A[good], rho[found, 1][good], rcond=None)
        g = coef_d[1:4]
        rate[found] = ((feats(Pp) - feats(Pm)) @ coef_d[1:]) / (2 * h) / norm[found]
    X = np.column_stack([np.ones_like(rate), rate * factor, rv, rho[:, 1]])
    ok = np.all(np.isfinite(X), axis=1) & np.isfinite(slope)
    if ok.sum() < 12:
        raise InsufficientMeasurementsError(f"only {int(ok.sum())} frames give a line slope and a tracker pose: "
                                            "the scan-line timing is not estimated")
    coef, keep, resid = _regress(slope, X)
    k = float(coef[1])
    ks = []
    for part in np.array_split(np.flatnonzero(ok), 4):
        sub = np.zeros(len(slope), bool)
        sub[part] = True
        if sub.sum() >= X.shape[1] + 3:
            ks.append(_regress(np.where(sub, slope, np.nan), X)[0][1])
    std = float(np.std(ks, ddof=1) / np.sqrt(len(ks))) if len(ks) >= 2 else float("inf")
    # partial correlation of slope and rate (the other regressors taken out of both)
    others = np.delete(X, 1, axis=1)[keep]
    ry = slope[keep] - others @ np.linalg.lstsq(others, slope[keep], rcond=None)[0]
    rx = X[keep, 1] - others @ np.linalg.lstsq(others, X[keep, 1], rcond=None)[0]
    corr = float(np.corrcoef(rx, ry)[0, 1]) if rx.std() > 0 and ry.std() > 0 else 0.0
    # the check: each scan line's own lag, on the whole recording and on its quarters
    options = lag_options or {}
    lats, raw = _scan_line_lags(video, scan_line, tracker, options)
    k_lags, _ = _lag_slope(lats, raw, lc)
    kq = []
    edges = np.quantile(video.times, np.linspace(0, 1, 5))
    for q in range(4):
        part = (video.times >= edges[q]) & ((video.times < edges[q + 1]) if q < 3 else (video.times <= edges[q + 1]))
        kq.append(_lag_slope(*_scan_line_lags(video.subset(part), scan_line, tracker, options), lc)[0])
    kq = np.asarray(kq, float)
    kq = kq[np.isfinite(kq)]
    lags_std = float(np.std(kq, ddof=1) / np.sqrt(kq.size)) if kq.size >= 2 else float("nan")
    sweep = abs(k) * ext
    px_per_mm = float(np.linalg.norm(g)) if np.all(np.isfinite(g)) else abs(scale)
    disp = np.abs(rate[ok] * norm[ok]) * sweep / px_per_mm
    rows = []
    for f, lat, lag_raw in zip(LAG_FRACTIONS, lats, raw):
        row = {"fraction": f, "lateral": float(lat), "raw_lag_s": None if not np.isfinite(lag_raw) else float(lag_raw),
               "timed_lag_s": None}
        if np.isfinite(lag_raw):
            row["timed_lag_s"] = _timed_lag(video, scan_line, tracker, lat, k, options)
        rows.append(row)
    return SweepEstimate(
        seconds_per_lateral=k, std=std, lateral_extent=float(ext), lags_seconds_per_lateral=float(k_lags),
        lags_std=lags_std, correlation=corr, n_frames=int(keep.sum()),
        tilt_std_deg=float(np.degrees(np.std(np.arctan(slope[keep])))),
        residual_tilt_std_deg=float(np.degrees(np.std(np.arctan(resid[keep])))),
        sweep_motion_mm={"p50": float(np.percentile(disp, 50)), "p95": float(np.percentile(disp, 95)),
                         "max": float(disp.max())},
        scan_line_lags=rows,
    )


def _fan_factor(lines, scan_line, half: float) -> np.ndarray:
    """(N,) the finite difference's factor for a flat plane seen from the apex (module docstring)."""
    L = np.asarray(lines, float)
    c = scan_line.lateral
    # angle of each line's normal (a, b), from the image's down direction, minus the central ray's
    ln = np.arctan2(L[:, 0], L[:, 1]) - c
    return np.cos(ln) * 0.5 * (1.0 / np.cos(half - ln) + 1.0 / np.cos(half + ln))


def _lag_slope(lats, lags, centre: float):
    """Least-squares slope (and intercept) of lags (K,) against laterals (K,), finite ones only."""
    x, y = np.asarray(lats, float) - centre, np.asarray(lags, float)
    ok = np.isfinite(y)
    if ok.sum() < 3:
        return float("nan"), float("nan")
    b, a = np.polyfit(x[ok], y[ok], 1)
    return float(b), float(a)


def _scan_line_lags(video, scan_line, tracker, options: dict):
    """The laterals (K,) of a few scan lines across the image and each one's lag (K,) with
    the frames' time stamps (NaN where it cannot be estimated)."""
    from planecal.temporal.lag import estimate_lag

    lo, hi = scan_line.lateral_range
    lats = np.array([lo + f * (hi - lo) for f in LAG_FRACTIONS])
    rho = scan_line.ranges(video.lines, lats)
    lags = np.full(lats.size, np.nan)
    for j in range(lats.size):
        ok = np.isfinite(rho[:, j])
        try:
            lags[j] = estimate_lag(video.subset(ok).with_values(rho[ok, j]), tracker, **options).tracker_lag_s
        except PlanecalError:
            pass
    return lats, lags


def _timed_lag(video, scan_line, tracker, lat: float, k: float, options: dict):
    """The lag of scan line ``lat`` with each sample at its scan line's own time (None if none)."""
    from planecal.temporal.lag import estimate_lag

    rho = scan_line.ranges(video.lines, [lat])[:, 0]
    ok = np.isfinite(rho)
    sig = video.subset(ok)
    t_line = scan_line_times(sig.times, [lat], scan_line.lateral, k)[:, 0]
    try:
        return float(estimate_lag(sig.with_values(rho[ok], t_line), tracker, **options).tracker_lag_s)
    except PlanecalError:
        return None
