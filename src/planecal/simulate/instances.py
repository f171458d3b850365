"""Random problem instances with known truth, for tests and the solver benchmark.

Two generators, as in PoseLib's benchmark:

* :func:`random_instance`: random calibration, random segments inside a 640 x 480 image,
  and through each a plane of random orientation (a wide spread of geometries);
* :func:`realistic_instance`: a probe imaging one fixed plane (a tank floor) from varied
  freehand-like poses, so that the planes in the marker frame are those a calibration
  session produces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration
from planecal.geometry import clip_line_to_image, invert_rigid, make_transform, rotvec_to_matrix, transform_planes

IMAGE_SIZE = (640, 480)


@dataclass(frozen=True)
class Instance:
    """Measurements with their truth.

    Attributes
    ----------
    planes : ndarray, shape (K, 4)
        Marker-frame planes.
    segments : ndarray, shape (K, 2, 2)
        Segment end points, px (noisy if noise was asked for).
    truth : Calibration
    frames : ndarray, shape (K,), int
        Frame index of each measurement.
    inlier : ndarray, shape (K,), bool
        False for generated outlier candidates.
    """

    planes: np.ndarray
    segments: np.ndarray
    truth: Calibration
    frames: np.ndarray
    inlier: np.ndarray


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A rotation uniformly distributed on SO(3) (from a uniform unit quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def random_calibration(rng: np.random.Generator, scale_range=(0.05, 0.5), translation_mm=100.0) -> Calibration:
    """Random R (uniform), t (uniform in a cube of half-side ``translation_mm``), unequal scales."""
    ax, ay = rng.uniform(*scale_range, size=2)
    return Calibration(random_rotation(rng), rng.uniform(-translation_mm, translation_mm, 3), (ax, ay))


def random_segment(rng: np.random.Generator, min_length_px=60.0, size=IMAGE_SIZE) -> np.ndarray:
    """End points (2, 2) of a random segment inside the image, at least ``min_length_px`` long."""
    w, h = size
    while True:
        s = rng.uniform([0, 0], [w - 1, h - 1], size=(2, 2))
        if np.linalg.norm(s[1] - s[0]) >= min_length_px:
            return s


def plane_through_segment(rng: np.random.Generator, cal: Calibration, segment: np.ndarray) -> np.ndarray:
    """A plane (4,) of random orientation containing the 3D line of an image segment."""
    X = cal.image_to_marker(segment)
    D = X[1] - X[0]
    D /= np.linalg.norm(D)
    n = rng.normal(size=3)
    n -= D * (n @ D)
    n /= np.linalg.norm(n)
    return np.append(n, -n @ X[0])


def random_instance(rng: np.random.Generator, n: int = 4, noise_px: float = 0.0, cal: Calibration | None = None) -> Instance:
    """``n`` measurements of random planes through random segments (one per frame)."""
    cal = random_calibration(rng) if cal is None else cal
    segs = np.array([random_segment(rng) for _ in range(n)])
    planes = np.array([plane_through_segment(rng, cal, s) for s in segs])
    if noise_px > 0:
        segs = segs + rng.normal(scale=noise_px, size=segs.shape)
    return Instance(planes, segs, cal, np.arange(n), np.ones(n, bool))


def realistic_calibration() -> Calibration:
    """A plausible probe calibration: image origin ~ 60 mm below the marker, ~0.2 mm/px."""
    R = rotvec_to_matrix(np.radians([178.0, 3.0, -2.0]))
    return Calibration(R, np.array([-64.0, 12.0, -55.0]), (0.21, 0.27))


def realistic_instance(
    rng: np.random.Generator,
    n_frames: int = 30,
    noise_px: float = 0.0,
    outlier_fraction: float = 0.0,
    cal: Calibration | None = None,
    size=IMAGE_SIZE,
    max_tilt_deg: float = 30.0,
    wrong_candidates: int | None = None,
    missing_true: int | None = None,
) -> Instance:
    """A probe imaging the floor plane ``z = 0`` of a station frame from varied poses.

    Each frame tilts the scan plane about all three axes (up to ``max_tilt_deg``), moves
    over a 200 x 200 mm region, and puts the floor line at a random place in the image.
    With ``outlier_fraction > 0`` that fraction of frames get a wrong line: half as an extra
    candidate in a frame that also has the true line (as reverberations and tank walls
    produce), half replacing the true line. Alternatively ``wrong_candidates`` sets the
    number of wrong candidates and ``missing_true`` how many frames lack the true line;
    wrong candidates go first to those frames, then one more per frame.
    """
    cal = realistic_calibration() if cal is None else cal
    floor = np.array([0.0, 0.0, 1.0, 0.0])
    marker_from_probe = cal.marker_from_probe
    planes, segs, frames, inl = [], [], [], []
    if wrong_candidates is None:
        n_out = int(round(outlier_fraction * n_frames))
        n_replace = n_out // 2
        n_extra = n_out - n_replace
    else:
        n_replace = int(missing_true or 0)
        n_extra = int(wrong_candidates) - n_replace
        if n_extra < 0 or n_extra + n_replace > n_frames:
            raise ValueError("realistic_instance: need missing_true <= wrong_candidates <= n_frames")
    f = 0
    while f < n_frames:
        # probe looking down: probe x -> station X, probe y (depth) -> station -Z
        base = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]).T
        tilt = rotvec_to_matrix(np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg, 3)))
        R_sp = base @ tilt  # station_from_probe rotation
        target = rng.uniform([0.1 * size[0], 0.3 * size[1]], [0.9 * size[0], 0.9 * size[1]])
        Xp = np.array([cal.scale[0] * target[0], cal.scale[1] * target[1], 0.0])
        xy = rng.uniform(-100, 100, 2)
        t_sp = np.array([xy[0], xy[1], 0.0]) - R_sp @ Xp
        t_sp[2] = -(R_sp @ Xp)[2]  # the target pixel lies on the floor
        station_from_probe = make_transform(R_sp, t_sp)
        station_from_marker = station_from_probe @ invert_rigid(marker_from_probe)
        plane_m = transform_planes(invert_rigid(station_from_marker), floor)
        line = cal.plane_to_image_line(plane_m)
        seg = clip_line_to_image(line, size, margin=2.0)
        if seg is None or np.linalg.norm(seg[1] - seg[0]) < 0.25 * size[0]:
            continue
        # a detector rarely sees the whole chord: keep a random 60-100 % of it
        a, b = np.sort(rng.uniform(0, 0.2, 2)) * [1, 1]
        seg = np.array([seg[0] + a * (seg[1] - seg[0]), seg[1] - b * (seg[1] - seg[0])])
        kind = "true"
        if f < n_replace:
            kind = "replace"
        elif f < n_replace + n_extra:
            kind = "extra"
        if kind in ("true", "extra"):
            planes.append(plane_m)
            segs.append(seg + (rng.normal(scale=noise_px, size=(2, 2)) if noise_px else 0))
            frames.append(f)
            inl.append(True)
        if kind in ("extra", "replace"):
            wrong = wrong_line(rng, line, size)
            planes.append(plane_m)
            segs.append(wrong)
            frames.append(f)
            inl.append(False)
        f += 1
    order = rng.permutation(len(planes))
    return Instance(
        np.array(planes)[order], np.array(segs)[order], cal, np.array(frames)[order], np.array(inl)[order]
    )


def wrong_line(rng, true_line, size):
    """A spurious segment: a parallel-ish line well away from the true one, or a random one."""
    for _ in range(100):
        if rng.random() < 0.5:
            ang = np.radians(rng.uniform(-10, 10))
            ca, sa = np.cos(ang), np.sin(ang)
            a, b = ca * true_line[0] - sa * true_line[1], sa * true_line[0] + ca * true_line[1]
            c = true_line[2] + rng.choice([-1, 1]) * rng.uniform(25, 150)
            seg = clip_line_to_image(np.array([a, b, c]), size, margin=2.0)
        else:
            seg = random_segment(rng, min_length_px=0.2 * size[0], size=size)
        if seg is not None and np.linalg.norm(seg[1] - seg[0]) > 0.15 * size[0]:
            return seg
    raise RuntimeError("could not draw a spurious segment")


MOTIONS = ("freehand", "about_normal", "translation", "one_axis")


def unknown_plane_session(
    rng: np.random.Generator,
    n_frames: int = 40,
    *,
    motion: str = "freehand",
    noise_px: float = 0.3,
    outlier_fraction: float = 0.0,
    points_per_line: int = 24,
    max_tilt_deg: float = 25.0,
    cal: Calibration | None = None,
    size=IMAGE_SIZE,
):
    """Tracked frames of one plane whose pose is to be estimated, with the truth.

    The plane is the floor ``z = 0`` of a station frame placed at a random pose in the
    tracker's reference frame. ``motion`` (see ``docs/unknown_plane.md``):

    - ``"freehand"``: tilts about all three probe axes up to ``max_tilt_deg``, slides over
      200 x 200 mm and varied heights (the floor line anywhere in the image);
    - ``"about_normal"``: one fixed tilt, turned only about the plane normal, any slide;
    - ``"translation"``: one fixed orientation, translations only;
    - ``"one_axis"``: tilted about the probe's elevation axis only (line tilt), any slide.

    Each frame has the true line (``points_per_line`` echo points with ``noise_px`` normal
    noise, orthogonal to the line) and, in ``outlier_fraction`` of the frames, one extra
    spurious candidate ranked first or second at random.

    Returns
    -------
    frames : list of planecal.unknown_plane.PoseFrame
    truth : Calibration
    plane : ndarray (4,)
        The plane in the reference frame.
    """
    from planecal.unknown_plane.model import PoseFrame, unit_plane

    if motion not in MOTIONS:
        raise ValueError(f"unknown_plane_session: motion must be one of {MOTIONS}, got {motion!r}")
    cal = realistic_calibration() if cal is None else cal
    ref_from_station = make_transform(random_rotation(rng), rng.uniform(-300, 300, 3))
    plane_ref = unit_plane(transform_planes(ref_from_station, np.array([0.0, 0.0, 1.0, 0.0])))
    base = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]).T
    fixed = rotvec_to_matrix(np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg, 3)))
    frames = []
    f = 0
    while len(frames) < n_frames:
        if motion == "freehand":
            tilt = rotvec_to_matrix(np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg, 3)))
            R_sp = base @ tilt
        elif motion == "about_normal":
            R_sp = rotvec_to_matrix([0, 0, np.radians(rng.uniform(-60, 60))]) @ base @ fixed
        elif motion == "translation":
            R_sp = base @ fixed
        else:
            R_sp = base @ fixed @ rotvec_to_matrix([0, 0, np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg))])
        target = rng.uniform([0.1 * size[0], 0.3 * size[1]], [0.9 * size[0], 0.9 * size[1]])
        Xp = np.array([cal.scale[0] * target[0], cal.scale[1] * target[1], 0.0])
        xy = rng.uniform(-100, 100, 2)
        t_sp = np.array([xy[0], xy[1], -(R_sp @ Xp)[2]]) - np.array([(R_sp @ Xp)[0], (R_sp @ Xp)[1], 0.0])
        station_from_marker = make_transform(R_sp, t_sp) @ invert_rigid(cal.marker_from_probe)
        plane_m = transform_planes(invert_rigid(station_from_marker), np.array([0.0, 0.0, 1.0, 0.0]))
        line = cal.plane_to_image_line(plane_m)
        seg = clip_line_to_image(line, size, margin=2.0)
        if seg is None or np.linalg.norm(seg[1] - seg[0]) < 0.25 * size[0]:
            continue
        s = np.linspace(0.05, 0.95, points_per_line)[:, None]
        pts = seg[0] + s * (seg[1] - seg[0])
        nrm = line[:2] / np.hypot(line[0], line[1])
        pts = pts + rng.normal(scale=noise_px, size=(len(pts), 1)) * nrm if noise_px else pts
        segs, plist = [pts[[0, -1]]], [pts]
        if rng.random() < outlier_fraction:
            wrong = wrong_line(rng, line, size)
            wp = wrong[0] + s * (wrong[1] - wrong[0])
            if rng.random() < 0.5:
                segs, plist = [wrong] + segs, [wp] + plist
            else:
                segs, plist = segs + [wrong], plist + [wp]
        frames.append(PoseFrame(f, ref_from_station @ station_from_marker, np.asarray(segs), plist))
        f += 1
    return frames, cal, plane_ref
