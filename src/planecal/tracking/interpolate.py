"""Tracker poses at arbitrary times: rotations interpolated on SO(3), translations linearly.

A tracker and an ultrasound scanner sample at different instants (and, before a temporal
calibration, on clocks offset by a constant). The pose of the probe at an image's (corrected)
time is interpolated between the two tracker samples around it: the rotation along the
geodesic of SO(3) between them (spherical linear interpolation of the unit quaternions,
``scipy.spatial.transform.Slerp``), the translation linearly. Times outside the tracker's
range, or inside a gap between samples longer than ``max_gap_s`` (e.g. the marker was
occluded), get no pose and a reason: extrapolating or bridging a long gap would be a guess.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

__all__ = ["interpolate_poses", "default_max_gap_s"]


def default_max_gap_s(times) -> float:
    """The largest sample gap bridged by default: 5 median sampling intervals, s.

    Missing one or two samples (a dropped packet) is harmless; a longer gap means the tool was
    not tracked and the motion in between is unknown.
    """
    t = np.asarray(times, dtype=float)
    if t.size < 2:
        return 0.0
    return 5.0 * float(np.median(np.diff(np.sort(t))))


def interpolate_poses(times, poses, query, *, max_gap_s: float | None = None):
    """Poses at the ``query`` times from samples ``(times, poses)``.

    Parameters
    ----------
    times : array_like, shape (N,)
        Sample times, s, strictly increasing (N >= 2). Drop invalid samples first.
    poses : array_like, shape (N, 4, 4)
        Rigid transforms (e.g. ``reference_from_probe``) at ``times``.
    query : array_like, shape (Q,)
        Times at which poses are wanted, s (any order).
    max_gap_s : float, optional
        A query time between two samples further apart than this gets no pose. Default:
        :func:`default_max_gap_s` of ``times``. ``numpy.inf`` bridges every gap.

    Returns
    -------
    poses_q : ndarray, shape (Q, 4, 4)
        Interpolated rigid transforms; NaN where ``ok`` is False. A query equal to a sample
        time returns that sample.
    ok : ndarray, shape (Q,), bool
    reasons : list of str, length Q
        ``""`` where ``ok``, else why (outside the tracker's time range, or in a gap).

    Raises
    ------
    ValueError
        If fewer than 2 samples, shapes disagree, a value is non-finite, or ``times`` is not
        strictly increasing (duplicate time stamps with two poses are ambiguous).
    """
    t = np.asarray(times, dtype=float)
    T = np.asarray(poses, dtype=float)
    q = np.atleast_1d(np.asarray(query, dtype=float))
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"need at least 2 pose samples to interpolate, got {t.size}")
    if T.shape != (t.size, 4, 4):
        raise ValueError(f"poses must be ({t.size}, 4, 4) to match times, got {T.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(T))):
        raise ValueError("pose samples and their times must be finite (drop invalid samples first)")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise ValueError(
            f"sample times must be strictly increasing; sample {k + 1} ({t[k + 1]:.6f} s) does not "
            f"follow sample {k} ({t[k]:.6f} s)"
        )
    gap = default_max_gap_s(t) if max_gap_s is None else float(max_gap_s)

    out = np.full((q.size, 4, 4), np.nan)
    ok = np.zeros(q.size, dtype=bool)
    reasons = [""] * q.size
    inside = np.isfinite(q) & (q >= t[0]) & (q <= t[-1])
    # index of the interval [t[j], t[j+1]] holding each query
    j = np.clip(np.searchsorted(t, q, side="right") - 1, 0, t.size - 2)
    width = t[j + 1] - t[j]
    exact = np.isin(q, t)
    in_gap = inside & (width > gap) & ~exact
    for k in np.flatnonzero(~inside):
        reasons[k] = (
            f"time {q[k]:.4f} s is outside the tracker's time range {t[0]:.4f}..{t[-1]:.4f} s"
            if np.isfinite(q[k]) else "time is not finite"
        )
    for k in np.flatnonzero(in_gap):
        reasons[k] = (
            f"time {q[k]:.4f} s falls in a {width[k]:.3f} s gap between tracker samples "
            f"(> {gap:.3f} s bridged)"
        )
    use = inside & ~in_gap
    if np.any(use):
        slerp = Slerp(t, Rotation.from_matrix(T[:, :3, :3]))
        R = slerp(q[use]).as_matrix()
        jj = j[use]
        w = ((q[use] - t[jj]) / width[use])[:, None]
        trans = (1.0 - w) * T[jj, :3, 3] + w * T[jj + 1, :3, 3]
        out[use] = np.eye(4)
        out[use, :3, :3] = R
        out[use, :3, 3] = trans
        ok[use] = True
    return out, ok, reasons
