"""Guidance: how well each direction of the calibration is determined now, and which probe
motion would help it most.

The frames a calibration has seen give an information matrix over the calibration (and, for a
plane whose pose is unknown, the plane's three parameters, eliminated by their Schur
complement). Its generalised eigen-directions in the metric of mapped points
(:func:`planecal.trust.directions.directions`) are the directions of the calibration, each with
the RMS mapped-point standard deviation (mm) it leaves: the *determinacy*.

**Frame-level information.** The noise-only information of :mod:`planecal.trust.observability`
counts every echo point of a line as an independent measurement; it is 6-9 times too optimistic
on the simulated sessions (docs/trust.md: noise-only true/stated 5.9-9.1), because what moves a
line (tracking, the echo's offset from the plane, the speed-of-sound map) moves all of its
points together. Here a frame's line counts as what it is, two constraints (its offset and its
angle): its information is that of two points at ``centre +- L / (2 sqrt 3)`` along the line (the
first two moments of points spread evenly over a length ``L``), and the noise of those two
points is estimated from the frames themselves: the RMS residual, at those two points, of each
frame's own fitted line to the model's line (``2 F - P`` degrees of freedom), never below the
point scatter over ``sqrt(k)``. For white point noise this is the noise-only information; for
noise shared by a frame's points it is what the frame jackknife sees.

**Candidate motions.** A motion (:data:`MOTIONS`) moves the probe from its current pose: a
rotation about one of the image's axes (or the plane's normal) through the point where the
current line meets the centre of the image, or a translation. Each is tried as
:data:`HYPOTHETICAL_FRAMES` frames (both signs, the two ends of its range), their lines predicted by
the current model, clipped to the image (and the fan mask), kept only when at least
:data:`MIN_CHORD_FRACTION` of the image width long (a frame that loses the plane adds nothing).
The motion advised is the one whose frames leave the smallest worst-direction standard
deviation (ties broken by the next-worst, and so on): chosen from the information matrix, not
from a fixed script.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planecal.calibration import Calibration
from planecal.geometry import clip_line_to_image, make_transform, rotvec_to_matrix
from planecal.trust.directions import describe_direction, directions
from planecal.trust.metric import image_grid, mapping_metric

__all__ = ["Motion", "MOTIONS", "GuidanceModel", "Determinacy", "Advice", "representative_points",
           "frame_sigma", "determinacy", "advise", "move_pose"]

#: Frames per candidate motion: both signs, the two ends of the motion's range.
HYPOTHETICAL_FRAMES = 4

#: A predicted line shorter than this fraction of the image width is not seen (the floor left the image).
MIN_CHORD_FRACTION = 0.25


@dataclass(frozen=True)
class Motion:
    """A probe motion a user can make.

    Attributes
    ----------
    key : str
    text : str
        The instruction, as shown.
    kind : {"rotate", "translate"}
    axis : {"elevation", "lateral", "normal", "plane"}
        Rotation: about the image's elevation axis (the scan-plane normal: the line tilts in the
        image), its lateral axis, or the phantom plane's normal (through the imaged point).
        Translation: along the plane's normal, or within the plane (along the image's lateral
        and elevation directions projected onto it).
    amounts : (float, float)
        The range of the motion: degrees or mm.
    """

    key: str
    text: str
    kind: str
    axis: str
    amounts: tuple


MOTIONS = (
    Motion("tilt_sideways", "tilt the probe sideways (rock it within the scan plane) by 15-30 deg", "rotate",
           "elevation", (15.0, 30.0)),
    Motion("tilt_front_back", "tilt the probe front-to-back (about its lateral axis) by 15-30 deg", "rotate",
           "lateral", (15.0, 30.0)),
    Motion("turn_vertical", "turn the probe about the vertical by 30-60 deg", "rotate", "normal", (30.0, 60.0)),
    Motion("raise_lower", "raise or lower the probe by 10-20 mm", "translate", "normal", (10.0, 20.0)),
    Motion("move_region", "move to another region of the floor, 30-60 mm away", "translate", "plane", (30.0, 60.0)),
)


@dataclass(frozen=True, eq=False)
class GuidanceModel:
    """The current estimate that predicts lines: a calibration and the phantom plane.

    Attributes
    ----------
    calibration : Calibration
    plane : ndarray (4,)
        The plane ``(n, d)`` in the frame of the poses (the tracker's reference), ``|n| = 1``.
    plane_unknown : bool
        The plane's three parameters are estimated too (and eliminated from the determinacy).
    image_size : (w, h)
    mask : ndarray (h, w) bool, optional
        Where the image shows tissue (the fan); a predicted line counts only inside it.
    """

    calibration: Calibration
    plane: np.ndarray
    plane_unknown: bool
    image_size: tuple
    mask: np.ndarray | None = None

    @property
    def n_params(self) -> int:
        return 11 if self.plane_unknown else 8

    def jacobian(self, poses, uv) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (m,) and Jacobian (m, P) of image points ``uv`` (m, 2) of frames with
        ``poses`` (m, 4, 4) (``reference_from_marker``), over (delta, t, ax, ay[, plane])."""
        from planecal.unknown_plane.refine import residuals_jacobian

        cal, pl = self.calibration, np.asarray(self.plane, float)
        r, J = residuals_jacobian(cal.rotation, cal.translation, cal.scale, pl[:3] / np.linalg.norm(pl[:3]),
                                  pl[3] / np.linalg.norm(pl[:3]), np.asarray(poses, float).reshape(-1, 4, 4),
                                  np.asarray(uv, float).reshape(-1, 2))
        return r, J[:, : self.n_params]

    def predicted_chord(self, pose, coverage: float = 1.0) -> np.ndarray | None:
        """The end points (2, 2) of the plane's predicted line in a frame with ``pose``, clipped
        to the image (and the mask), shortened about its centre to ``coverage``; None when the
        line misses the image or is shorter than :data:`MIN_CHORD_FRACTION` of its width."""
        from planecal.unknown_plane.model import image_lines

        line = image_lines(self.calibration, self.plane, np.asarray(pose, float)[None])[0]
        if not np.all(np.isfinite(line)):
            return None
        seg = clip_line_to_image(line, self.image_size, margin=2.0)
        if seg is None:
            return None
        if self.mask is not None:
            s = np.linspace(0.0, 1.0, 64)[:, None]
            pts = seg[0] + s * (seg[1] - seg[0])
            ij = np.clip(np.round(pts).astype(int), 0, [self.mask.shape[1] - 1, self.mask.shape[0] - 1])
            inside = self.mask[ij[:, 1], ij[:, 0]]
            if inside.sum() < 2:
                return None
            k = np.flatnonzero(inside)
            seg = np.array([pts[k[0]], pts[k[-1]]])
        if np.linalg.norm(seg[1] - seg[0]) < MIN_CHORD_FRACTION * self.image_size[0]:
            return None
        c, half = seg.mean(axis=0), 0.5 * (seg[1] - seg[0]) * coverage
        return np.array([c - half, c + half])


def representative_points(points) -> np.ndarray:
    """Two points (2, 2) with the first two moments of a line's points: the centre of the points
    +- sqrt(3) times their standard deviation along the line (+- L / (2 sqrt 3) for points spread
    evenly over a length L; for a segment's two end points pass them as ``points``)."""
    p = np.asarray(points, float).reshape(-1, 2)
    p = p[np.all(np.isfinite(p), axis=1)]
    c = p.mean(axis=0)
    if len(p) == 2:  # a segment: its ends stand for points spread evenly between them
        half = 0.5 * (p[1] - p[0]) / np.sqrt(3.0)
        return np.array([c - half, c + half])
    _, s, vt = np.linalg.svd(p - c, full_matrices=False)
    half = vt[0] * s[0] / np.sqrt(len(p))
    return np.array([c - half, c + half])


def frame_sigma(model: GuidanceModel, poses, points) -> float:
    """The frame-level noise (px) of the lines of frames with ``poses`` (F, 4, 4) and inlier
    ``points`` (F arrays (k, 2)) under ``model`` (see the module docstring).

    Returns the larger of the RMS residual of the frames' representative points
    (``2 F - P`` degrees of freedom) and the point scatter about the lines over ``sqrt(k)``.
    """
    F, P = len(points), model.n_params
    if F == 0:
        return 1.0
    rep, pt, k = [], [], []
    for T, pts in zip(poses, points):
        pts = np.asarray(pts, float).reshape(-1, 2)
        rep.append((T, representative_points(pts)))
        r, _ = model.jacobian(np.repeat(np.asarray(T, float)[None], len(pts), 0), pts)
        # the points' scatter about their own best line (what the model cannot explain either way)
        q = pts - pts.mean(axis=0)
        _, s, _ = np.linalg.svd(q, full_matrices=False)
        pt.append(float(s[-1] ** 2 / max(len(pts) - 2, 1)))
        k.append(len(pts))
    R = np.concatenate([model.jacobian(np.repeat(np.asarray(T, float)[None], 2, 0), u)[0] for T, u in rep])
    dof = 2 * F - P
    frame_level = float(np.sqrt(R @ R / dof)) if dof > 0 else 0.0
    point_level = float(np.sqrt(np.mean(np.asarray(pt) / np.asarray(k))))
    return max(frame_level, point_level, 1e-3)


def information(model: GuidanceModel, poses, rep_points, sigma_px: float) -> np.ndarray:
    """Frame-level information (P, P) of frames with ``poses`` (F, 4, 4) and representative
    points ``rep_points`` (F, 2, 2) at noise ``sigma_px``."""
    P = model.n_params
    if len(poses) == 0:
        return np.zeros((P, P))
    T = np.repeat(np.asarray(poses, float).reshape(-1, 4, 4), 2, axis=0)
    _, J = model.jacobian(T, np.asarray(rep_points, float).reshape(-1, 2))
    return J.T @ J / sigma_px**2


@dataclass(frozen=True)
class Determinacy:
    """How well each direction of the calibration is determined.

    Attributes
    ----------
    std_mm : ndarray (8,)
        RMS mapped-point standard deviation of each direction, worst first (inf: undetermined).
    texts : list of str
        Each direction in words (:func:`planecal.trust.directions.describe_direction`).
    target_mm : float
    sigma_px : float
        The frame-level line noise the information was scaled with.
    """

    std_mm: np.ndarray
    texts: list
    target_mm: float
    sigma_px: float

    @property
    def worst_mm(self) -> float:
        return float(self.std_mm[0])

    @property
    def met(self) -> bool:
        """Every direction at or below the target."""
        return bool(np.all(self.std_mm <= self.target_mm))

    def to_dict(self) -> dict:
        return {"target_mm": float(self.target_mm), "sigma_px": float(self.sigma_px), "met": self.met,
                "directions": [{"std_mm": None if not np.isfinite(s) else float(s), "text": t}
                               for s, t in zip(self.std_mm, self.texts)]}


def _calibration_information(model: GuidanceModel, info: np.ndarray) -> np.ndarray:
    """The calibration block (8, 8) of ``info`` with the plane's parameters eliminated."""
    if info.shape[0] == 8:
        return info
    A, B, C = info[:8, :8], info[:8, 8:], info[8:, 8:]
    return A - B @ np.linalg.pinv(C, rcond=1e-12) @ B.T


def _std(model: GuidanceModel, info: np.ndarray, grid, metric):
    return directions(_calibration_information(model, info), metric)


def determinacy(model: GuidanceModel, info: np.ndarray, *, target_mm: float, sigma_px: float = 1.0) -> Determinacy:
    """The per-direction determinacy of an information matrix (P, P) under ``model``."""
    grid = image_grid(model.image_size)
    M = mapping_metric(model.calibration, grid)
    std, V = _std(model, info, grid, M)
    texts = [describe_direction(model.calibration, V[:, k], grid)["text"] for k in range(8)]
    return Determinacy(np.asarray(std, float), texts, float(target_mm), float(sigma_px))


def move_pose(model: GuidanceModel, pose, motion: Motion, amount: float, sign: float,
              pivot_uv=None) -> np.ndarray:
    """``pose`` (4, 4, ``reference_from_marker``) moved by ``motion``: ``sign * amount`` deg or mm.

    Rotations turn about an axis through the reference-frame point of ``pivot_uv`` (default: the
    image centre's point); lateral and elevation are the image's axes in that pose, normal the
    plane's. Translations ``"plane"`` alternate, by the sign, between the image's lateral and
    elevation directions projected onto the plane.
    """
    cal = model.calibration
    T = np.asarray(pose, float)
    Rw = T[:3, :3] @ cal.rotation  # reference_from_probe rotation: columns lateral, axial, elevation
    n = np.asarray(model.plane[:3], float) / np.linalg.norm(model.plane[:3])
    if pivot_uv is None:
        pivot_uv = 0.5 * (np.asarray(model.image_size, float) - 1)
    X = T[:3, :3] @ cal.image_to_marker(np.asarray(pivot_uv, float)) + T[:3, 3]
    if motion.kind == "rotate":
        axis = {"elevation": Rw[:, 2], "lateral": Rw[:, 0], "normal": n}[motion.axis]
        Q = rotvec_to_matrix(axis / np.linalg.norm(axis) * np.radians(sign * amount))
        return make_transform(Q, X - Q @ X) @ T
    if motion.axis == "normal":
        step = n * sign * amount
    else:
        d = Rw[:, 0] if sign > 0 else Rw[:, 2]
        d = d - n * (d @ n)
        step = d / (np.linalg.norm(d) or 1.0) * amount * (1.0 if sign > 0 else -1.0)
    out = T.copy()
    out[:3, 3] += step
    return out


@dataclass(frozen=True)
class Advice:
    """The state of a calibration and the motion that would help it most.

    Attributes
    ----------
    determinacy : Determinacy
        Now.
    motion : Motion or None
        The motion advised (None when every direction meets the target, or none helps).
    text : str
        One sentence for the user.
    predicted_worst_mm : dict
        Per motion key: the worst-direction std (mm) after its :data:`HYPOTHETICAL_FRAMES` frames
        (inf: still undetermined), and how many of them would see the plane (``seen``).
    """

    determinacy: Determinacy
    motion: Motion | None
    text: str
    predicted_worst_mm: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"motion": None if self.motion is None else self.motion.key, "text": self.text,
                "determinacy": self.determinacy.to_dict(),
                "predicted_worst_mm": {k: {"worst_mm": None if not np.isfinite(v["worst_mm"]) else v["worst_mm"],
                                           "seen": v["seen"]} for k, v in self.predicted_worst_mm.items()}}


def advise(model: GuidanceModel, poses, points, *, target_mm: float, base_pose=None, motions=MOTIONS,
           coverage: float | None = None) -> Advice:
    """The determinacy of the frames so far and the candidate motion that improves it most.

    Parameters
    ----------
    model : GuidanceModel
        The current calibration and plane.
    poses : (F, 4, 4)
        ``reference_from_marker`` of the frames whose line the model explains.
    points : list of F arrays (k, 2)
        Each frame's inlier line points (px).
    target_mm : float
        Every direction's std should be at most this (mm of mapped points).
    base_pose : (4, 4), optional
        Where the probe is now (default: the last of ``poses``): the motions start there.
    motions : sequence of Motion
    coverage : float, optional
        The fraction of a predicted chord a detector sees (default: the median of the frames'
        detected extent over their predicted chord, at most 1).

    Returns
    -------
    Advice
    """
    poses = np.asarray(poses, float).reshape(-1, 4, 4)
    sigma = frame_sigma(model, poses, points)
    rep = np.array([representative_points(p) for p in points]).reshape(-1, 2, 2)
    info = information(model, poses, rep, sigma)
    grid = image_grid(model.image_size)
    M = mapping_metric(model.calibration, grid)
    std_now, V = _std(model, info, grid, M)
    texts = [describe_direction(model.calibration, V[:, k], grid)["text"] for k in range(8)]
    det = Determinacy(np.asarray(std_now, float), texts, float(target_mm), float(sigma))
    if coverage is None:
        ratios = []
        for T, p in zip(poses, points):
            chord = model.predicted_chord(T)
            if chord is not None:
                ext = np.linalg.norm(rep_extent(p))
                ratios.append(min(1.0, ext / np.linalg.norm(chord[1] - chord[0])))
        coverage = float(np.median(ratios)) if ratios else 0.8
    base = poses[-1] if base_pose is None else np.asarray(base_pose, float)
    chord0 = model.predicted_chord(base)
    pivot = chord0.mean(axis=0) if chord0 is not None else None
    scores, keys = {}, {}
    for m in motions:
        reps, hyp = [], []
        for amount in m.amounts:
            for sign in (1.0, -1.0):
                T = move_pose(model, base, m, amount, sign, pivot)
                chord = model.predicted_chord(T, coverage)
                if chord is not None:
                    hyp.append(T)
                    reps.append(representative_points(chord))
        extra = information(model, np.asarray(hyp).reshape(-1, 4, 4), np.asarray(reps).reshape(-1, 2, 2), sigma)
        s, _ = _std(model, info + extra, grid, M)
        scores[m.key] = {"worst_mm": float(s[0]), "seen": len(hyp)}
        keys[m.key] = tuple(float(x) for x in s)
    if det.met:
        return Advice(det, None, f"every direction is determined to {target_mm:g} mm: no further motion is needed",
                      scores)
    best = min(motions, key=lambda m: keys[m.key])
    if keys[best.key] >= tuple(float(x) for x in std_now) or scores[best.key]["seen"] == 0:
        text = ("no candidate motion keeps the plane in view from here: bring the plane's line back into the "
                "middle of the image")
        return Advice(det, None, text, scores)
    after = scores[best.key]["worst_mm"]
    now = det.worst_mm
    text = (f"{best.text} (worst direction, {texts[0] or 'a combination'}: "
            f"{_mm(now)} -> {_mm(after)} predicted after {scores[best.key]['seen']} such frames)")
    return Advice(det, best, text, scores)


def rep_extent(points) -> np.ndarray:
    """The vector (2,) spanned by a line's points along the line (their full extent)."""
    p = np.asarray(points, float).reshape(-1, 2)
    if len(p) == 2:
        return p[1] - p[0]
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    s = (p - c) @ vt[0]
    return vt[0] * (s.max() - s.min())


def _mm(x: float) -> str:
    return "undetermined" if not np.isfinite(x) else f"{x:.2f} mm"
