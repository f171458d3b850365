"""Is a recording fit for a temporal calibration? The motion's direction and its periodicity.

PLUS's method (and this one) assumes "continuous linear quasi-periodic motion for at least
about 5 full periods ... in the direction perpendicular to the plane's face"
(PlusLib, docs/algorithms/AlgorithmTemporalCalibration.md). Two measures check it:

- **Along the plane's normal.** The depth along a scan line changes with the probe's
  translation ``p`` as ``-(n . dp) / (n . s)``: its gradient is the plane's normal ``n`` in the
  reference frame. Regressing the video depth on the three tracker coordinates (at the
  aligned times; with the probe's orientation, three more coordinates, as regressors too, so
  that a rocking probe's depth change is not ascribed to the marker's sideways swing) gives
  that direction without a spatial calibration; the share of the
  probe's motion (variance of its position) along it says how much of the motion moved the
  plane in the image. Sliding along the plane changes nothing in the image for a flat plane,
  but it enters the principal direction of motion the tracker signal is projected on.
  (A motion along one oblique direction cannot be told from a perpendicular one this way:
  without the pixel spacing, a depth change of ``cos(angle)`` per mm looks like a smaller scale.)
- **Cycles.** Up-and-down reversals of the tracker signal over the video's time range, with a
  hysteresis of a quarter of its swing; a cycle is two reversals. Few cycles leave the lag
  resting on one or two edges of the motion (and a ramp on none).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.errors import DegenerateConfigurationError

__all__ = ["MotionCheck", "check_motion", "count_cycles", "normal_share"]

MIN_NORMAL_SHARE = 0.5  # below: refused (the motion is not mostly along the plane's normal)
MIN_CYCLES = 3.0        # below: refused
ADVISED_CYCLES = 5.0    # below: a warning (PLUS: "at least about 5 full periods")
HYSTERESIS = 0.25       # of the robust swing


@dataclass(frozen=True)
class MotionCheck:
    """The motion's fitness for a temporal calibration.

    Attributes
    ----------
    normal : ndarray (3,)
        The plane's normal in the reference frame, estimated from the video depth (sign: the
        depth grows along it).
    normal_share : float
        Share of the probe's positional variance along ``normal`` (1 = purely perpendicular).
    principal_angle_deg : float
        Angle between ``normal`` and the principal direction of motion.
    cycles : float
        Up-and-down cycles while the video runs.
    warnings : list of str
    """

    normal: np.ndarray
    normal_share: float
    principal_angle_deg: float
    cycles: float
    warnings: list

    def to_dict(self) -> dict:
        num = lambda x: float(x) if np.isfinite(x) else None  # noqa: E731
        return {"plane_normal_estimate": [num(x) for x in self.normal],
                "motion_share_along_normal": num(self.normal_share),
                "principal_motion_angle_to_normal_deg": num(self.principal_angle_deg),
                "cycles": float(self.cycles)}


def count_cycles(values) -> float:
    """Up-and-down cycles of a signal (N,): reversals with a hysteresis of a quarter of its
    swing (2nd to 98th percentile), halved."""
    y = np.asarray(values, float)
    y = y[np.isfinite(y)]
    if y.size < 3:
        return 0.0
    lo, hi = np.percentile(y, [2, 98])
    thr = HYSTERESIS * (hi - lo)
    if not thr > 0:
        return 0.0
    reversals, direction = 0, 0
    lo = hi = ext = y[0]
    for x in y[1:]:
        if direction == 0:  # until the first move by more than the hysteresis
            lo, hi = min(lo, x), max(hi, x)
            if x > lo + thr:
                direction, ext = 1, x
            elif x < hi - thr:
                direction, ext = -1, x
        elif direction * (x - ext) > 0:  # further along the current direction
            ext = x
        elif direction * (ext - x) > thr:  # turned back by more than the hysteresis
            reversals += 1
            direction, ext = -direction, x
    return 0.5 * reversals


def normal_share(video_times, video_values, tracker_times, tracker_poses, lag: float):
    """The plane's normal from the depth's dependence on the probe's position, and the share
    of the probe's motion along it.

    Parameters
    ----------
    video_times, video_values : (N,)
        The video signal (depth along a scan line).
    tracker_times : (M,) increasing; tracker_poses : (M, 4, 4)
        ``reference_from_probe``.
    lag : float
        The tracker lag, s (tracker time = video time + lag).

    Returns
    -------
    normal : ndarray (3,)
    share : float
    """
    from scipy.spatial.transform import Rotation

    from planecal.tracking.interpolate import interpolate_poses

    tq = np.asarray(video_times, float) + lag
    T, ok, _ = interpolate_poses(tracker_times, tracker_poses, tq, max_gap_s=np.inf)
    y = np.asarray(video_values, float)[ok]
    if ok.sum() < 10:
        return np.full(3, np.nan), 0.0
    P = T[ok, :3, 3] - T[ok, :3, 3].mean(axis=0)
    rot = Rotation.from_matrix(T[ok, :3, :3])
    rv = (rot.mean().inv() * rot).as_rotvec()
    X = np.column_stack([np.ones(len(y)), P, rv - rv.mean(axis=0)])
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    g = coef[1:4]
    if not np.linalg.norm(g) > 0:
        return np.full(3, np.nan), 0.0
    n = g / np.linalg.norm(g)
    cov = np.cov(P.T)
    return n, float(n @ cov @ n / np.trace(cov))


def check_motion(video, tracker, tracker_times, tracker_poses, lag: float) -> MotionCheck:
    """Refuse a recording whose motion is not mostly along the plane's normal or too few cycles.

    Parameters
    ----------
    video, tracker : PositionSignal
        The aligned signals (the tracker's ``direction`` is its principal direction).
    tracker_times, tracker_poses : (M,), (M, 4, 4)
        Valid tracker samples (``reference_from_probe``), increasing time.
    lag : float

    Returns
    -------
    MotionCheck

    Raises
    ------
    DegenerateConfigurationError
        Less than half the motion along the plane's normal, or fewer than 3 cycles.
    """
    n, share = normal_share(video.times, video.values, tracker_times, tracker_poses, lag)
    d = tracker.direction
    angle = float(np.degrees(np.arccos(min(1.0, abs(float(n @ d)))))) if d is not None and np.all(np.isfinite(n)) else float("nan")
    inside = (tracker.times >= video.times[0] + lag) & (tracker.times <= video.times[-1] + lag)
    cycles = count_cycles(tracker.values[inside])
    advice = ("record again moving the probe up and down over the plane, perpendicular to it (e.g. the "
              "floor of a water tank), at about 1 Hz for 10-15 s (at least 5 full up-and-down cycles)")
    if share < MIN_NORMAL_SHARE:
        raise DegenerateConfigurationError(
            f"the probe's motion is not mostly perpendicular to the plane: only {100 * share:.0f} % of it "
            f"(< {100 * MIN_NORMAL_SHARE:.0f} %) is along the plane's normal (estimated from the echo's depth), "
            f"the principal direction of motion is {angle:.0f} deg off it; {advice}")
    if cycles < MIN_CYCLES:
        raise DegenerateConfigurationError(
            f"the motion is not periodic enough: {cycles:g} up-and-down cycle(s) while the video runs "
            f"(< {MIN_CYCLES:g}); the lag would rest on one or two edges of the motion; {advice}")
    warnings = []
    if cycles < ADVISED_CYCLES:
        warnings.append(f"only {cycles:g} up-and-down cycles while the video runs (PLUS advises at least "
                        f"{ADVISED_CYCLES:g}): the lag's precision is uncertain; record a longer up-and-down motion")
    return MotionCheck(n, share, angle, cycles, warnings)
