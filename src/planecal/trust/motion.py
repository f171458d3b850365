"""Can the probe's motion determine the calibration? Checked on the poses, before any sampling.

Of a frame's image line, its direction depends on the calibration's rotation and scales; its
*offset* is what places the image. For a point ``X`` of the image (marker frame) on frame
``i``'s plane ``(n_i, d_i)`` (marker frame), ``n_i . X + d_i = 0``. Move every image point by a
translation ``tau`` and a scaling ``e`` about the marker origin, ``X -> X + tau + e X``: frame
``i``'s line moves along the normal by

    n_i . tau - e d_i

(``X`` on the plane: ``e n_i . X = -e d_i``). The motion determines ``(tau, e)`` only through
these numbers, one per frame: with a tracking error of ``sigma`` (mm, per frame, along the
normal) the least-squares covariance of ``(tau, e L)`` is ``sigma^2 (A^T A)^-1`` with the rows
``A_i = (n_i, -d_i / L)``; ``L`` (:data:`~planecal.trust.conditions.LEVER_MM`, 100 mm) is the
distance from the marker at which a relative scale error ``e`` moves a point by ``e L``. Its
largest standard deviation, ``sigma / sqrt(lambda_min(A^T A))``, is a **lower bound** of the
mapped-point error the motion allows: the rotation, the two scales separately and (unknown
plane) the plane's tilt are unknowns too, and the segmentation adds its own error. The
section 4.3 conditions make ``A`` singular: one orientation (``n_i`` constant: rank 2),
normals in one plane (rotation about one axis parallel to the plane: ``tau`` along the axis
free), all planes through one point ``X0`` (``(tau, e) = (-e X0, e)`` free).

With the plane unknown (``n`` in the reference frame, ``n_i = R_i^T n``,
``d_i = n . p_i + d`` for the pose ``(R_i, p_i)``), ``d`` is one more unknown: rows
``(n_i, -n . p_i / L, 1)``, and the bound is the Schur complement's. It depends on the plane's
normal, which is not known before the calibration: the check takes the **most favourable**
normal (a search over the hemisphere), so that it refuses only motions that no plane
orientation would make usable. Translations only, or rotations about a single axis, are
singular for every normal (docs/unknown_plane.md, cases 1-2); small tilts leave the image's
depth below the marker against the plane's distance determined only to second order in the
tilt angle.

A motion is refused when that lower bound, at the configured tracking error
(``diagnostics.tracking_noise_mm``, 0.15 mm), exceeds :data:`MAX_MOTION_STD_MM` (10 mm, the
unknown plane's ``max_point_std_mm``): no calibration from it could be trusted to the 1 mm
tolerance unless the tracker were 10 times more precise than assumed. Measured
(``python tools/motion_check_table.py``, docs/trust.md): known-plane simulated sessions and
every trial draw of the default study 0.1-2.5 mm; unknown-plane freehand sessions with +-10 to
+-25 deg tilts 0.4-8 mm, +-5 deg 11-32 mm; the real PLUS single-wall sweep 1.7 mm, the PLUS
near-translation water-tank recording 20 mm; the degenerate simulated motions unbounded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.errors import DegenerateConfigurationError, PoorlyDeterminedError
from planecal.trust.conditions import LEVER_MM, advice
from planecal.trust.options import TOLERANCE_MM, TRACKING_NOISE_MM

#: Refuse a motion whose lower bound of the mapped-point std (mm, at the tracking error)
#: exceeds this: 10 x the 1 mm tolerance, the unknown plane's jackknife refusal level.
MAX_MOTION_STD_MM = 10.0

#: A rotation spread below this (deg RMS) "meets" a section 4.3 condition (gives no lever:
#: ``spread * LEVER_MM < tolerance``, as :func:`planecal.trust.conditions.classify`); it names
#: the problem, and makes the refusal a :class:`DegenerateConfigurationError` rather than a
#: :class:`PoorlyDeterminedError`.
MIN_SPREAD_DEG = float(np.degrees(TOLERANCE_MM / LEVER_MM))


@dataclass(frozen=True)
class MotionAnalysis:
    """What a sequence's poses can determine.

    Attributes
    ----------
    plane_known : bool
    n_frames : int
    spread_deg : ndarray (3,) or (2,)
        Unknown plane: RMS rotation spread of the poses about their principal axes
        (descending, degrees; rotations in the probe's (marker) frame). Known plane: RMS
        spread of the marker-frame plane normals about the two principal axes across their
        mean (the probe's tilts relative to the plane; turns about the normal change no
        plane and are not seen).
    axes : ndarray (3, k)
        The principal axes (marker frame, columns) of ``spread_deg``.
    std_mm : float
        Lower bound of the mapped-point std (mm) the motion allows at ``sigma_mm`` (inf when
        singular).
    sigma_mm : float
        The per-frame tracking error assumed.
    weakest : ndarray (4,)
        The least determined combination ``(tau (3), e L)`` (unit vector).
    limit_mm : float
        The refusal level (:func:`require_motion`).
    normal : ndarray (3,) or None
        Unknown plane: the most favourable normal (reference frame) the bound was taken at.
    cause : str
        The condition met or nearest (a key of :data:`planecal.trust.conditions.ADVICE`).
    condition_angle_deg : float or None
        Known plane: how far the planes are from meeting ``cause``, as an angle (the normals'
        least spread, or the planes' RMS distance from their common point over
        :data:`~planecal.trust.conditions.LEVER_MM`); below :data:`MIN_SPREAD_DEG` it is met.
    """

    plane_known: bool
    n_frames: int
    spread_deg: np.ndarray
    axes: np.ndarray
    std_mm: float
    sigma_mm: float
    weakest: np.ndarray
    normal: np.ndarray | None = None
    cause: str = "unknown"
    condition_angle_deg: float | None = None
    limit_mm: float = MAX_MOTION_STD_MM

    def to_dict(self) -> dict:
        """JSON-ready (``diagnostics.motion`` of the calibration document)."""
        d = {
            "plane_known": self.plane_known,
            "frames": self.n_frames,
            "spread_deg": [round(float(s), 4) for s in self.spread_deg],
            "axes_marker": np.round(self.axes.T, 4).tolist(),
            "predicted_std_mm": None if not np.isfinite(self.std_mm) else round(float(self.std_mm), 4),
            "tracking_noise_mm": float(self.sigma_mm),
            "limit_mm": float(self.limit_mm),
            "cause": self.cause,
        }
        if self.condition_angle_deg is not None:
            d["condition_angle_deg"] = round(float(self.condition_angle_deg), 4)
        if self.normal is not None:
            d["most_favourable_normal"] = np.round(self.normal, 4).tolist()
        return d


def rotation_spread(rotations) -> tuple[np.ndarray, np.ndarray]:
    """RMS spread of rotations about their principal axes, in the body (marker) frame.

    Parameters
    ----------
    rotations : (F, 3, 3) or (F, 4, 4)
        ``reference_from_marker`` rotations (or poses).

    Returns
    -------
    spread_deg : (3,)
        Descending, degrees RMS: the singular values of the rotation vectors of
        ``mean^T R_i`` about their mean, over ``sqrt(F)``.
    axes : (3, 3)
        The principal axes (columns, marker frame).
    """
    from scipy.spatial.transform import Rotation

    R = np.asarray(rotations, float)[:, :3, :3]
    mean = Rotation.from_matrix(R).mean().as_matrix()
    rv = Rotation.from_matrix(np.einsum("ji,fjk->fik", mean, R)).as_rotvec()
    _, s, Vt = np.linalg.svd(rv - rv.mean(axis=0), full_matrices=False)
    s = np.pad(s, (0, 3 - len(s)))
    return np.degrees(s / np.sqrt(len(rv))), Vt.T if Vt.shape[0] == 3 else np.eye(3)


def normal_spread(normals) -> tuple[np.ndarray, np.ndarray]:
    """RMS spread (2,) (deg, descending) of unit normals about the two principal axes across
    their mean, and those axes (3, 2) (marker frame)."""
    n = np.asarray(normals, float)
    m = n.mean(axis=0)
    m /= np.linalg.norm(m) or 1.0
    tang = n - np.outer(n @ m, m)  # the normals' departure from the mean, across it
    _, s, Vt = np.linalg.svd(tang, full_matrices=False)
    # a departure along w is a rotation about m x w
    axes = np.cross(m, Vt[:2])
    axes = (axes / np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), 1e-300)).T
    return np.degrees(np.arcsin(np.clip(s[:2] / np.sqrt(len(n)), 0, 1))), axes


def _bound(S, sigma):
    """``sigma / sqrt(lambda_min)`` and the eigenvector of (..., 4, 4) information blocks."""
    w, V = np.linalg.eigh(S)
    scale = np.maximum(np.abs(w[..., -1]), 1e-300)
    lam = w[..., 0]
    std = np.where(lam > 1e-12 * scale, sigma / np.sqrt(np.maximum(lam, 1e-300)), np.inf)
    return std, V[..., :, 0]


def hemisphere(n: int) -> np.ndarray:
    """``n`` unit vectors (n, 3) spread evenly (Fibonacci) over the hemisphere z >= 0."""
    k = np.arange(n) + 0.5
    z = k / n
    phi = np.pi * (1 + 5**0.5) * k
    r = np.sqrt(1 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def known_plane_motion(planes, frames, *, sigma_mm: float = TRACKING_NOISE_MM,
                       limit_mm: float = MAX_MOTION_STD_MM) -> MotionAnalysis:
    """The motion analysis of a known-plane sequence from its marker-frame planes.

    Parameters
    ----------
    planes : (K, 4)
        Marker-frame planes ``(n, d)``, one row per measurement (a frame's plane repeated for
        each of its candidates counts once).
    frames : (K,)
        Frame id of each row.
    """
    P = np.asarray(planes, float).reshape(-1, 4)
    P = P / np.linalg.norm(P[:, :3], axis=1, keepdims=True)
    f = np.asarray(frames, float).reshape(-1, 1)
    P = np.unique(np.column_stack([f, np.round(P, 12)]), axis=0)[:, 1:]
    A = np.column_stack([P[:, :3], -P[:, 3] / LEVER_MM])
    H = A.T @ A
    std, v = _bound(H, sigma_mm)
    spread, axes = normal_spread(P[:, :3])
    # how far the planes are from the two conditions a tilted motion can still meet, as angles
    # (as planecal.trust.conditions.section_43): the normals' tilt out of one common plane
    # (parallel intersections), the planes' RMS distance from the point closest to all of them
    # over the lever (common point)
    X0, *_ = np.linalg.lstsq(P[:, :3], -P[:, 3], rcond=None)
    angles = {"parallel_intersections": float(spread[1]),
              "common_point": float(np.degrees(np.sqrt(np.mean((P[:, :3] @ X0 + P[:, 3]) ** 2)) / LEVER_MM))}
    cause = "one_orientation" if spread[0] < MIN_SPREAD_DEG else min(angles, key=angles.get)
    angle = float(spread[0]) if cause == "one_orientation" else angles[cause]
    return MotionAnalysis(True, int(len(set(np.asarray(frames).tolist()))), spread, axes, float(std), float(sigma_mm),
                          v, None, cause, angle, float(limit_mm))


def _moments(poses):
    """Per-frame ``M_i = [R_i^T; p_i^T / L]`` (F, 4, 3): ``M_i n`` is ``(n_i, n . p_i / L)``."""
    T = np.asarray(poses, float)
    return np.concatenate([np.transpose(T[:, :3, :3], (0, 2, 1)), T[:, None, :3, 3] / LEVER_MM], axis=1)


def _schur(Q, m, F, N):
    """Information (G, 4, 4) of ``(tau, e L)`` with ``d`` eliminated, for normals N (G, 3)."""
    H = np.einsum("ajbk,gj,gk->gab", Q, N, N)
    h = N @ m.T  # (G, 4): sum_i M_i n
    S = H - np.einsum("ga,gb->gab", h, h) / F
    S[:, 3, :] *= -1  # the row is -n.p_i / L
    S[:, :, 3] *= -1
    return S


def unknown_plane_motion(poses, *, sigma_mm: float = TRACKING_NOISE_MM, limit_mm: float = MAX_MOTION_STD_MM,
                         n_normals: int = 2000) -> MotionAnalysis:
    """The motion analysis of an unknown-plane sequence from its poses, at the most favourable
    plane normal.

    Parameters
    ----------
    poses : (F, 4, 4)
        ``reference_from_marker`` of the frames that image the plane.
    n_normals : int
        Normals tried over the hemisphere (then refined around the best).
    """
    from scipy.optimize import minimize

    T = np.asarray(poses, float)
    F = len(T)
    M = _moments(T)
    Q = np.einsum("iaj,ibk->ajbk", M, M)
    m = M.sum(axis=0)
    N = hemisphere(n_normals)
    std, _ = _bound(_schur(Q, m, F, N), sigma_mm)
    best = N[int(np.argmin(std))]

    def cost(x):
        n = best + x[0] * e1 + x[1] * e2
        n /= np.linalg.norm(n)
        s, _ = _bound(_schur(Q, m, F, n[None]), 1.0)
        return float(np.log(s[0])) if np.isfinite(s[0]) else 1e3

    e1 = np.cross(best, [1.0, 0, 0] if abs(best[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(best, e1)
    if np.isfinite(std.min()):
        r = minimize(cost, np.zeros(2), method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-6, "initial_simplex":
                                                                        [[0, 0], [0.03, 0], [0, 0.03]]})
        cand = best + r.x[0] * e1 + r.x[1] * e2
        cand /= np.linalg.norm(cand)
        if cost(r.x) < cost(np.zeros(2)):
            best = cand
    s, v = _bound(_schur(Q, m, F, best[None]), sigma_mm)
    spread, axes = rotation_spread(T)
    if spread[0] < MIN_SPREAD_DEG:
        cause = "translation_only"
    elif spread[1] < MIN_SPREAD_DEG:
        cause = "one_axis"
    else:
        cause = "small_tilts"
    return MotionAnalysis(False, F, spread, axes, float(s[0]), float(sigma_mm), v[0], best, cause, None, float(limit_mm))


def offset_covariance(poses, normal, *, sigma_mm: float = TRACKING_NOISE_MM) -> np.ndarray:
    """Covariance (5, 5) of ``(tau, e L, d')`` that the line offsets alone leave, with the
    plane's normal ``normal`` (reference frame) known: ``sigma^2 (A^T A)^-1``, rows
    ``(R_i^T n, -n . p_i / L, 1)``; ``d' = delta d - e d`` (``d`` the plane's offset). The
    floor of the unknown-plane calibration's uncertainty at its estimated normal (see
    :func:`planecal.unknown_plane.uncertainty.motion_floor`); huge where singular."""
    T = np.asarray(poses, float)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    A = np.column_stack([np.einsum("fji,j->fi", T[:, :3, :3], n), -(T[:, :3, 3] @ n) / LEVER_MM, np.ones(len(T))])
    w, V = np.linalg.eigh(A.T @ A)
    w = np.maximum(w, 1e-12 * max(w[-1], 1e-300))
    return sigma_mm**2 * (V / w) @ V.T


def describe_spread(a: MotionAnalysis) -> str:
    """The measured spreads in words, with the axes (marker frame)."""
    # the axis of a nil spread is arbitrary: not shown
    ax = ", ".join(f"{s:.2f} deg" + (f" about ({', '.join(f'{c:+.2f}' for c in a.axes[:, k])})" if s >= 0.005 else "")
                   for k, s in enumerate(a.spread_deg))
    if a.plane_known:
        return (f"the probe's tilts relative to the plane (the plane normal's spread in the probe's marker frame) are "
                f"{ax} RMS (turns about the plane's normal change no plane and do not count)")
    return f"the probe's rotations spread {ax} RMS about their principal axes (the probe's marker frame)"


def require_motion(a: MotionAnalysis, where: str) -> None:
    """Refuse a motion whose lower bound of the mapped-point std exceeds its ``limit_mm``.

    Raises
    ------
    DegenerateConfigurationError
        When a section 4.3 condition is met (spread below :data:`MIN_SPREAD_DEG`, or a
        singular design); :class:`~planecal.errors.PoorlyDeterminedError` when the motion
        only nearly meets one. The message names ``where``, the problem, the measured
        spreads, the bound and the motion to add.
    """
    limit_mm = a.limit_mm
    if a.std_mm <= limit_mm:
        return
    problem, remedy = advice(a.cause)
    met = (not np.isfinite(a.std_mm) or a.spread_deg[1] < MIN_SPREAD_DEG
           or (a.condition_angle_deg is not None and a.condition_angle_deg < MIN_SPREAD_DEG))
    if a.plane_known:
        bound = "is unbounded" if not np.isfinite(a.std_mm) else f"is at least {a.std_mm:.3g} mm"
        what = "the frames' planes (the tracked poses)"
    else:
        bound = ("is unbounded whatever the plane's orientation" if not np.isfinite(a.std_mm) else
                 f"is at least {a.std_mm:.3g} mm even for the most favourable plane orientation")
        what = f"the {a.n_frames} tracked poses"
    raise (DegenerateConfigurationError if met else PoorlyDeterminedError)(
        f"{where}: the probe's motion cannot determine the calibration: {problem}. Measured on {what}, before any "
        f"line is fitted: {describe_spread(a)}. With a tracking error of {a.sigma_mm:g} mm per frame the calibration's "
        f"mapped-point error {bound} (limit {limit_mm:g} mm). Remedy: {remedy}")
