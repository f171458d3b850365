"""A simulated operator scanning a flat floor: probe poses, line measurements and fast images.

For the live, guided calibration (``planecal live``, docs/live.md): a probe images the floor
``z = 0`` of a station frame placed at a random pose in the tracker's reference frame. The probe's
configuration is a :class:`ProbeState` in the words an operator uses (heading about the vertical,
sideways tilt within the scan plane, front-to-back tilt, where the floor crosses the image, where
on the floor); :class:`FloorScene` turns it into the tracked pose, the floor's true image line,
line measurements with noise (point scatter, a per-frame line offset and tilt, tracker jitter,
spurious candidates) or a B-mode-like image (speckle and a bright line, 5-10 ms at 640 x 480,
for streaming tests; :mod:`planecal.simulate.ultrasound` forms the physical images).

Two operators draw the next state: :func:`careless_operator`, random freehand motion (a
mean-reverting random walk: small tilts, slides, heading changes, as a user who is not told
what to do), and :func:`guided_operator`, which does the same but moves each next pose toward
the motion it was last advised (``advice()`` returns a :data:`planecal.trust.guidance.MOTIONS`
key or None), a random amount within the motion's range, reached over a few frames.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

from planecal.calibration import Calibration
from planecal.geometry import clip_line_to_image, invert_rigid, make_transform, transform_planes
from planecal.simulate.instances import random_rotation, realistic_calibration, wrong_line
from planecal.simulate.scene import rot

__all__ = ["ProbeState", "FloorScene", "careless_operator", "guided_operator", "MOTION_PARAMETER"]

#: The probe looking down: probe x -> station X, probe y (depth) -> station -Z.
_BASE = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]).T


@dataclass(frozen=True)
class ProbeState:
    """The probe as an operator holds it (angles in degrees, positions in mm and px).

    Attributes
    ----------
    heading_deg : float
        Turn about the vertical (the floor's normal).
    sideways_deg : float
        Tilt within the scan plane (about the image's elevation axis): the floor line slopes.
    front_back_deg : float
        Tilt about the image's lateral axis (the scan plane leans forward or back).
    depth_px : float
        The image row where the floor crosses the image's centre column.
    x_mm, y_mm : float
        Where on the floor that point is (station frame).
    """

    heading_deg: float = 0.0
    sideways_deg: float = 0.0
    front_back_deg: float = 0.0
    depth_px: float = 240.0
    x_mm: float = 0.0
    y_mm: float = 0.0


#: The state field each guidance motion changes (raise_lower moves the floor line in the image).
MOTION_PARAMETER = {"tilt_sideways": "sideways_deg", "tilt_front_back": "front_back_deg",
                    "turn_vertical": "heading_deg", "raise_lower": "depth_px", "move_region": "xy"}


@dataclass(frozen=True, eq=False)
class FloorScene:
    """A probe over a flat floor, with the truth.

    Attributes
    ----------
    calibration : Calibration
        The true ``marker_from_image``.
    reference_from_station : ndarray (4, 4)
        Where the floor's station frame is in the tracker's reference frame.
    image_size : (w, h)
    """

    calibration: Calibration
    reference_from_station: np.ndarray
    image_size: tuple = (640, 480)

    @classmethod
    def random(cls, rng: np.random.Generator, image_size=(640, 480), calibration: Calibration | None = None):
        """A scene with the realistic calibration (scaled to the image) and a random floor pose."""
        cal = realistic_calibration() if calibration is None else calibration
        if calibration is None and tuple(image_size) != (640, 480):  # keep the field of view ~ 130 x 130 mm
            cal = cal.with_scale(cal.scale * np.array([640.0, 480.0]) / np.asarray(image_size, float))
        return cls(cal, make_transform(random_rotation(rng), rng.uniform(-300, 300, 3)), tuple(int(x) for x in image_size))

    @property
    def plane(self) -> np.ndarray:
        """The floor ``(n, d)`` in the reference frame, ``|n| = 1``, ``d <= 0``."""
        from planecal.unknown_plane.model import unit_plane

        return unit_plane(transform_planes(self.reference_from_station, np.array([0.0, 0.0, 1.0, 0.0])))

    def station_from_probe(self, s: ProbeState) -> np.ndarray:
        R = rot("z", np.radians(s.heading_deg)) @ _BASE @ rot("z", np.radians(s.sideways_deg)) \
            @ rot("x", np.radians(s.front_back_deg))
        cal = self.calibration
        Xp = np.array([cal.scale[0] * 0.5 * (self.image_size[0] - 1), cal.scale[1] * s.depth_px, 0.0])
        RX = R @ Xp
        return make_transform(R, np.array([s.x_mm, s.y_mm, 0.0]) - RX)

    def pose(self, s: ProbeState) -> np.ndarray:
        """``reference_from_marker`` (4, 4) of the probe in state ``s``."""
        station_from_marker = self.station_from_probe(s) @ invert_rigid(self.calibration.marker_from_probe)
        return self.reference_from_station @ station_from_marker

    def line(self, s: ProbeState) -> np.ndarray:
        """The floor's true image line ``(a, b, c)`` in state ``s``."""
        plane_m = transform_planes(invert_rigid(self.pose(s)), self.plane)
        return self.calibration.plane_to_image_line(plane_m)

    def chord(self, s: ProbeState, margin: float = 2.0):
        """The floor line's part (2, 2) inside the image, or None."""
        line = self.line(s)
        return None if not np.all(np.isfinite(line)) else clip_line_to_image(line, self.image_size, margin=margin)

    def visible(self, s: ProbeState, min_fraction: float = 0.3) -> bool:
        """The floor line crosses at least ``min_fraction`` of the image width."""
        c = self.chord(s)
        return c is not None and np.linalg.norm(c[1] - c[0]) >= min_fraction * self.image_size[0]

    def measure(self, s: ProbeState, rng: np.random.Generator, *, points: int = 40, noise_px: float = 0.4,
                line_offset_px: float = 0.5, line_tilt_deg: float = 0.15, tracker_mm: float = 0.15,
                tracker_deg: float = 0.05, outlier_fraction: float = 0.1):
        """A tracked frame's measurements in state ``s``.

        The detected line is the true one moved by a per-frame offset (``line_offset_px``) and
        tilt (``line_tilt_deg``), covering a random 70-95 % of the chord, with ``noise_px`` point
        scatter; the reported pose is the true one with tracker jitter (``tracker_mm``,
        ``tracker_deg`` RMS per axis); in ``outlier_fraction`` of the frames a spurious
        candidate is added, ranked first or second at random.

        Returns
        -------
        pose : (4, 4)
            The tracked ``reference_from_marker``.
        segments : (C, 2, 2)
        points : list of C arrays (k, 2)
            Empty when the floor is not in view.
        """
        from planecal.geometry import rotvec_to_matrix

        T = self.pose(s)
        J = make_transform(rotvec_to_matrix(np.radians(rng.normal(0, tracker_deg, 3))), rng.normal(0, tracker_mm, 3))
        reported = T @ J
        chord = self.chord(s)
        if chord is None or np.linalg.norm(chord[1] - chord[0]) < 0.25 * self.image_size[0]:
            return reported, np.zeros((0, 2, 2)), []
        line = self.line(s)
        u = np.linspace(rng.uniform(0.0, 0.15), rng.uniform(0.85, 1.0), points)[:, None]
        pts = chord[0] + u * (chord[1] - chord[0])
        nrm = line[:2] / np.hypot(line[0], line[1])
        along = (pts - pts.mean(axis=0)) @ np.array([-nrm[1], nrm[0]])
        offset = rng.normal(0, line_offset_px) + along * np.tan(np.radians(rng.normal(0, line_tilt_deg)))
        pts = pts + (offset + rng.normal(0, noise_px, len(pts)))[:, None] * nrm
        segs, plist = [pts[[0, -1]]], [pts]
        if rng.random() < outlier_fraction:
            w = wrong_line(rng, line, self.image_size)
            wp = w[0] + np.linspace(0.05, 0.95, points)[:, None] * (w[1] - w[0])
            if rng.random() < 0.5:
                segs, plist = [w] + segs, [wp] + plist
            else:
                segs, plist = segs + [w], plist + [wp]
        return reported, np.asarray(segs), plist

    def image(self, s: ProbeState, rng: np.random.Generator, *, thickness_px: float = 1.6,
              speckle: np.ndarray | None = None) -> np.ndarray:
        """A B-mode-like frame (h, w) uint8: Rayleigh speckle, the floor as a bright band with a
        dark shadow below it (the sound does not pass the floor). ``speckle`` (h, w) float32: the
        speckle field to use (default: drawn from ``rng``, Rayleigh with scale 7)."""
        w, h = self.image_size
        img = (rng.rayleigh(7.0, size=(h, w)).astype(np.float32) if speckle is None
               else np.array(speckle, np.float32, copy=True))
        line = self.line(s)
        if np.all(np.isfinite(line)):
            v, u = _pixel_grid(w, h)
            dist = (line[0] * u + line[1] * v + line[2]).astype(np.float32)
            if line[1] < 0:
                dist = -dist  # positive below the line (deeper)
            img += 180.0 * np.exp(-0.5 * (dist / thickness_px) ** 2)
            img *= np.where(dist > 3.0 * thickness_px, 0.35, 1.0).astype(np.float32)
        return np.clip(img, 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=4)
def _pixel_grid(w: int, h: int):
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    v.setflags(write=False)
    u.setflags(write=False)
    return v, u


def _clip_state(s: ProbeState, scene: FloorScene) -> ProbeState:
    h = scene.image_size[1]
    return replace(s, sideways_deg=float(np.clip(s.sideways_deg, -35, 35)),
                   front_back_deg=float(np.clip(s.front_back_deg, -35, 35)),
                   depth_px=float(np.clip(s.depth_px, 0.25 * h, 0.9 * h)),
                   x_mm=float(np.clip(s.x_mm, -120, 120)), y_mm=float(np.clip(s.y_mm, -120, 120)))


def _freehand_step(s: ProbeState, rng: np.random.Generator, scene: FloorScene) -> ProbeState:
    """One frame of careless freehand motion: a mean-reverting random walk with the stationary
    spreads of the PLUS single-wall sweep (tilts of a few degrees: 4-5 sideways, 2-3 front-to-back),
    slides of ~5 mm per frame and slow heading changes."""
    h = scene.image_size[1]
    k = 0.2  # mean reversion per frame
    return _clip_state(ProbeState(
        heading_deg=s.heading_deg + rng.normal(0, 2.0),
        sideways_deg=(1 - k) * s.sideways_deg + rng.normal(0, 2.0),
        front_back_deg=(1 - k) * s.front_back_deg + rng.normal(0, 1.2),
        depth_px=s.depth_px + k * (0.55 * h - s.depth_px) + rng.normal(0, 0.02 * h),
        x_mm=s.x_mm + rng.normal(0, 4.0), y_mm=s.y_mm + rng.normal(0, 4.0)), scene)


def careless_operator(scene: FloorScene, rng: np.random.Generator, start: ProbeState | None = None):
    """Yield probe states of random freehand motion that keep the floor in view, forever."""
    s = start if start is not None else ProbeState(depth_px=0.55 * scene.image_size[1])
    while True:
        for _ in range(50):
            nxt = _freehand_step(s, rng, scene)
            if scene.visible(nxt):
                break
        s = nxt
        yield s


def guided_operator(scene: FloorScene, rng: np.random.Generator, advice, start: ProbeState | None = None,
                    frames_per_move: int = 3):
    """Yield probe states that follow the advice: before each frame ``advice()`` is asked for the
    motion key (or None); a new key sets a goal (the motion's parameter moved by a random amount
    within its range, in a random direction, from where the probe is), approached over
    ``frames_per_move`` frames with the careless operator's jitter on top; with no advice the
    operator moves carelessly."""
    from planecal.trust.guidance import MOTIONS

    ranges = {m.key: m.amounts for m in MOTIONS}
    s = start if start is not None else ProbeState(depth_px=0.55 * scene.image_size[1])
    goal, last, left = None, None, 0
    while True:
        key = advice()
        if key is not None and (key != last or left <= 0):
            goal, left = _goal(s, key, ranges[key], rng, scene), frames_per_move
        last = key
        for _ in range(50):
            base = _freehand_step(s, rng, scene)
            if goal is not None and left > 0:
                f = 1.0 / left
                base = _clip_state(ProbeState(*(b + f * (g - c) for b, g, c in
                                                zip(_vec(base), _vec(goal), _vec(s)))), scene)
            if scene.visible(base):
                break
        left -= 1
        s = base
        yield s


def _vec(s: ProbeState):
    return (s.heading_deg, s.sideways_deg, s.front_back_deg, s.depth_px, s.x_mm, s.y_mm)


def _goal(s: ProbeState, key: str, amounts, rng: np.random.Generator, scene: FloorScene) -> ProbeState:
    amount = rng.uniform(*amounts)
    sign = rng.choice([-1.0, 1.0])
    field = MOTION_PARAMETER[key]
    if field == "xy":
        ang = rng.uniform(0, 2 * np.pi)
        return _clip_state(replace(s, x_mm=s.x_mm + amount * np.cos(ang), y_mm=s.y_mm + amount * np.sin(ang)), scene)
    if field == "depth_px":
        return _clip_state(replace(s, depth_px=s.depth_px + sign * amount / scene.calibration.scale[1]), scene)
    cur = getattr(s, field)
    if field != "heading_deg" and abs(cur + sign * amount) > 32:  # tilt the way that stays in range
        sign = -sign
    return _clip_state(replace(s, **{field: cur + sign * amount}), scene)
