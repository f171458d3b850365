"""The two position signals of a temporal calibration: the plane's echo in the video, the probe in the tracker."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planecal.errors import DatasetError, InsufficientMeasurementsError


@dataclass(frozen=True, eq=False)
class PositionSignal:
    """A 1-D position over time.

    Attributes
    ----------
    times : ndarray, shape (N,)
        Strictly increasing, s (the stream's own clock).
    values : ndarray, shape (N,)
        Position, in ``unit``.
    unit : str
        ``"px"`` (video) or ``"mm"`` (tracker).
    indices : ndarray, shape (N,), int
        Index of each sample in its source (frame index in the file).
    dropped : list of (int, str)
        Source samples not used, with why.
    direction : ndarray, shape (3,), or None
        Tracker signal: the unit direction (reference frame) the probe's position is projected on.
    lines : ndarray, shape (N, 3), or None
        Video signal: each frame's detected line ``(a, b, c)`` (for the scan-line timing, see
        :mod:`planecal.temporal.sweep`).
    """

    times: np.ndarray
    values: np.ndarray
    unit: str
    indices: np.ndarray
    dropped: list = field(default_factory=list)
    direction: np.ndarray | None = None
    lines: np.ndarray | None = None

    def subset(self, keep) -> PositionSignal:
        """The samples where ``keep`` (N,) bool is True."""
        keep = np.asarray(keep, bool)
        return PositionSignal(self.times[keep], self.values[keep], self.unit, self.indices[keep],
                              list(self.dropped), self.direction, None if self.lines is None else self.lines[keep])

    def with_values(self, values, times=None) -> PositionSignal:
        """The same samples with other values (and times), e.g. another scan line's range."""
        return PositionSignal(self.times if times is None else np.asarray(times, float), np.asarray(values, float),
                              self.unit, self.indices, list(self.dropped), self.direction, self.lines)


def _sorted_signal(times, values, indices, unit, dropped, direction=None, lines=None) -> PositionSignal:
    times, values, indices = (np.asarray(a) for a in (times, values, indices))
    order = np.argsort(times, kind="stable")
    times, values, indices = times[order].astype(float), values[order].astype(float), indices[order].astype(int)
    lines = None if lines is None else np.asarray(lines, float).reshape(-1, 3)[order]
    dup = np.flatnonzero(np.diff(times) <= 0) + 1
    for k in dup:
        dropped.append((int(indices[k]), f"time stamp {times[k]:.6f} s repeats the previous sample's"))
    keep = np.ones(times.size, bool)
    keep[dup] = False
    return PositionSignal(times[keep], values[keep], unit, indices[keep], sorted(dropped), direction,
                          None if lines is None else lines[keep])


def video_position_signal(images, timestamps, image_valid=None, mask=None, progress=None, *,
                          scan_line=None) -> PositionSignal:
    """The depth of the plane's echo along the central scan line, in each video frame.

    The line is the best candidate of :func:`planecal.segmentation.detect_segments`; the
    signal is the range (px) at which it crosses the central scan line
    (:mod:`planecal.temporal.scanline`): the depth that one scan line measured, at the one
    instant it was fired. (Measures that mix scan lines, such as the perpendicular distance
    from a fixed point, mix in the probe's velocity when the scan lines are fired in sequence.)

    Parameters
    ----------
    images : array_like, shape (F, H, W), uint8
    timestamps : array_like, shape (F,)
        Video time stamps, s.
    image_valid : array_like, shape (F,), bool, optional
        False frames (PLUS ``ImageStatus`` not OK) are dropped.
    mask : array_like, shape (H, W), optional
        Fan mask: passed to the detector, and gives the scan lines.
    progress : callable(done, total), optional
    scan_line : planecal.temporal.scanline.CentralScanLine, optional
        Default: from ``mask``, or estimated from the frames.

    Returns
    -------
    PositionSignal
        ``unit = "px"``, ``lines`` set; frames without a line, a time stamp, or whose line does
        not cross the central scan line in ``dropped``.
    """
    from planecal.segmentation import detect_segments
    from planecal.temporal.scanline import central_scan_line

    imgs = np.asarray(images)
    if imgs.ndim != 3 or imgs.shape[0] == 0 or imgs.shape[1] == 0 or imgs.shape[2] == 0:
        raise DatasetError(f"the video has no images (pixel array of shape {imgs.shape}): is it the tracker buffer?")
    F = imgs.shape[0]
    ts = np.asarray(timestamps, dtype=float)
    iv = np.ones(F, bool) if image_valid is None else np.asarray(image_valid, bool)
    scan_line = central_scan_line(mask, imgs) if scan_line is None else scan_line
    t, y, idx, lines, dropped = [], [], [], [], []
    for k in range(F):
        if progress is not None:
            progress(k + 1, F)
        if not iv[k]:
            dropped.append((k, "image status not OK"))
            continue
        if not np.isfinite(ts[k]):
            dropped.append((k, "no time stamp"))
            continue
        cands = detect_segments(imgs[k], mask)
        if not cands:
            dropped.append((k, "no line found"))
            continue
        line = np.asarray(cands[0].line, float)
        rho = float(scan_line.ranges(line[None])[0])
        if not np.isfinite(rho):
            dropped.append((k, "the line does not cross the central scan line"))
            continue
        t.append(ts[k])
        y.append(rho)
        idx.append(k)
        lines.append(line)
    return _sorted_signal(t, y, idx, "px", dropped, lines=np.asarray(lines, float).reshape(-1, 3))


def tracker_position_signal(timestamps, poses, valid=None, *, direction=None, time_range=None,
                            reasons=None) -> PositionSignal:
    """The probe's position along one direction of the reference frame.

    Parameters
    ----------
    timestamps : array_like, shape (N,)
        Tracker time stamps, s.
    poses : array_like, shape (N, 4, 4)
        ``reference_from_probe`` per sample.
    valid : array_like, shape (N,), bool, optional
        Invalid samples (PLUS status not OK) are dropped.
    direction : array_like, shape (3,), optional
        The direction to project on (e.g. the plane's normal). Default: the principal axis of
        the probe positions inside ``time_range`` (PLUS's principal motion detection), its
        sign chosen so that its largest component is positive.
    time_range : (float, float), optional
        Samples used for the principal axis; default all.
    reasons : dict[int, str], optional
        Why each invalid sample is invalid (for ``dropped``).

    Returns
    -------
    PositionSignal
        ``unit = "mm"``, ``direction`` set.
    """
    ts = np.asarray(timestamps, dtype=float)
    T = np.asarray(poses, dtype=float)
    n = ts.size
    ok = np.ones(n, bool) if valid is None else np.asarray(valid, bool).copy()
    reasons = reasons or {}
    dropped = [(int(i), reasons.get(int(i), "pose invalid")) for i in np.flatnonzero(~ok)]
    bad_t = ok & ~np.isfinite(ts)
    bad_p = ok & ~np.all(np.isfinite(T.reshape(n, -1)), axis=1)
    dropped += [(int(i), "no time stamp") for i in np.flatnonzero(bad_t)]
    dropped += [(int(i), "pose has non-finite values") for i in np.flatnonzero(bad_p & ~bad_t)]
    ok &= ~bad_t & ~bad_p
    if ok.sum() < 2:
        raise InsufficientMeasurementsError(f"only {int(ok.sum())} valid tracker sample(s) of {n}: nothing to correlate")
    pos = T[ok, :3, 3]
    if direction is None:
        sel = np.ones(pos.shape[0], bool)
        if time_range is not None:
            sel = (ts[ok] >= time_range[0]) & (ts[ok] <= time_range[1])
            if sel.sum() < 3:
                sel[:] = True
        centred = pos[sel] - pos[sel].mean(axis=0)
        d = np.linalg.svd(centred, full_matrices=False)[2][0]
        d = d if d[np.argmax(np.abs(d))] > 0 else -d
    else:
        d = np.asarray(direction, dtype=float)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) < 1e-12:
            raise ValueError(f"direction must be a non-zero 3-vector, got {direction!r}")
        d = d / np.linalg.norm(d)
    values = (pos - pos.mean(axis=0)) @ d
    return _sorted_signal(ts[ok], values, np.flatnonzero(ok), "mm", dropped, d)
