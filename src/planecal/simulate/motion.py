"""Freehand-like probe poses, the degenerate motions of the paper's section 4.3, and the
frames that get a spurious structure (distractor events)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from planecal.geometry import make_transform, rotvec_to_matrix
from planecal.simulate.scene import Setup, rot

__all__ = ["ProbePose", "calibration_poses", "validation_poses", "board_visible", "distractor_schedule",
           "face_in_water", "pointing_down", "pose_from"]


@dataclass
class ProbePose:
    """``tank_from_probe`` (4, 4) and the distractor event of the frame (or None)."""

    tank_from_probe: np.ndarray
    event: str | None = None
    event_param: float = 0.0


def pointing_down(heading: float) -> np.ndarray:
    """Probe pointing straight down (y = -Z), lateral axis x along ``heading``."""
    x = np.array([np.cos(heading), np.sin(heading), 0.0])
    y = np.array([0.0, 0.0, -1.0])
    return np.column_stack([x, y, np.cross(x, y)])


_base = pointing_down  # the former name


def pose_from(target, h: float, R: np.ndarray, radius: float) -> np.ndarray:
    """``tank_from_probe`` whose central beam reaches ``target`` after ``h`` mm from the face."""
    b = R[:, 1]
    return make_transform(R, np.asarray(target, float) - (radius + h) * b)


def board_visible(setup: Setup, camera_from_marker: np.ndarray, board, max_obliquity_deg: float, border_px=15.0) -> bool:
    """The whole board (with its margin) is in the image, in front, not seen too obliquely."""
    m = setup.margin + 1.0
    s = board.square_mm
    corners = np.array([[-m * s, -m * s, 0], [(board.columns - 1 + m) * s, -m * s, 0],
                        [(board.columns - 1 + m) * s, (board.rows - 1 + m) * s, 0], [-m * s, (board.rows - 1 + m) * s, 0]])
    R, t = camera_from_marker[:3, :3], camera_from_marker[:3, 3]
    P = corners @ R.T + t
    if np.any(P[:, 2] < 50):
        return False
    # visible face looks along -z_marker; the camera must be in front of it
    centre = P.mean(0)
    view = -centre / np.linalg.norm(centre)
    cosang = float(view @ (-R[:, 2]))
    if cosang < np.cos(np.radians(max_obliquity_deg)):
        return False
    uv, _ = cv2.projectPoints(corners, cv2.Rodrigues(R)[0], t, setup.K, setup.dist)
    uv = uv.reshape(-1, 2)
    w, h = setup.image_size
    return bool(np.all((uv > border_px) & (uv < np.array([w, h]) - border_px)))


def face_in_water(setup: Setup, scene, T: np.ndarray) -> bool:
    """Probe face under water and above the floor (water scenes)."""
    if scene.contact:
        return True
    R = setup.cfg["probe"]["radius_mm"]
    half = np.radians(setup.cfg["probe"]["fan_angle_deg"]) / 2
    phi = np.linspace(-half, half, 9)
    face = np.stack([R * np.sin(phi), R * np.cos(phi), np.zeros_like(phi)], 1) @ T[:3, :3].T + T[:3, 3]
    hx, hy, water = scene.walls_box
    if np.any(face[:, 2] > water - 4.0):
        return False
    if np.any(np.abs(face[:, 0]) > hx - 10) or np.any(np.abs(face[:, 1]) > hy - 10):
        return False
    return bool(np.all(face[:, 2] > scene.height(face[:, 0], face[:, 1]) + 8.0))


def _accept(setup: Setup, scene, T: np.ndarray) -> bool:
    cam_from_marker = setup.camera_from_tank @ T @ np.linalg.inv(setup.marker_from_probe)
    mo = setup.cfg["motion"]["max_board_obliquity_deg"]
    return face_in_water(setup, scene, T) and board_visible(setup, cam_from_marker, setup.boards["probe"], mo)


def distractor_schedule(n: int, rng: np.random.Generator, cfg: dict, kinds: list[str]) -> list[str | None]:
    """Exactly ``round(fraction * n)`` frames, chosen at random, get an event; kinds cycle."""
    k = int(round(cfg["distractors"]["fraction"] * n))
    events: list[str | None] = [None] * n
    if not kinds:
        return events
    for j, idx in enumerate(sorted(rng.permutation(n)[:k])):
        events[idx] = kinds[j % len(kinds)]
    return events


def calibration_poses(setup: Setup, scene_name: str, n: int, rng: np.random.Generator, mode: str | None = None,
                      max_tries: int = 4000) -> list[ProbePose]:
    """Probe poses of one calibration sequence.

    Parameters
    ----------
    mode : {"freehand", "translation", "parallel_axis", "point_rotation"}, optional
        Default ``cfg["motion"]["mode"]``. ``translation``: one orientation, many positions
        (all image lines parallel). ``parallel_axis``: rotations about axes parallel to one
        direction in the plane (plane normals co-planar in the marker frame).
        ``point_rotation``: rotations about one point of the plane (all plane triples meet at
        one marker-frame point). Degenerate modes get no distractor events.
    """
    cfg = setup.cfg
    mo, di = cfg["motion"], cfg["distractors"]
    mode = mode or mo["mode"]
    scene = setup.scenes[scene_name]
    R_probe = float(cfg["probe"]["radius_mm"])
    d2r = np.radians
    if scene_name == "single_plane":
        centre = np.array([0.0, 0.0])
        kinds = list(di["kinds"])
    else:
        centre = np.array(cfg["phantoms"]["wedge_center_mm"], float)
        kinds = [k if k != "plate_edge" else "bubble_ringdown" for k in di["kinds"]]
    events = distractor_schedule(n, rng, cfg, kinds) if mode == "freehand" else [None] * n

    def target(region):
        xy = centre + rng.uniform(-1, 1, 2) * np.asarray(region, float)
        return np.array([xy[0], xy[1], float(scene.height(np.array(xy[0]), np.array(xy[1])))])

    def freehand_R(scale=1.0):
        return (pointing_down(d2r(rng.uniform(-1, 1) * mo["heading_deg"]))
                @ rot("z", d2r(rng.uniform(-1, 1) * mo["inplane_tilt_deg"] * scale))
                @ rot("x", d2r(rng.uniform(-1, 1) * mo["elevation_tilt_deg"] * scale)))

    fixed_R = None
    pivot = None
    axis = np.array([np.cos(d2r(mo["degenerate_axis_deg"])), np.sin(d2r(mo["degenerate_axis_deg"])), 0.0])
    for _ in range(max_tries):
        fixed_R = freehand_R(0.6)
        T0 = pose_from(target(np.asarray(mo["region_mm"]) * 0.5), np.mean(mo["height_mm"]), fixed_R, R_probe)
        if _accept(setup, scene, T0):
            pivot = (T0, T0[:3, 3] + (R_probe + np.mean(mo["height_mm"])) * fixed_R[:, 1])
            break
    poses: list[ProbePose] = []
    for i in range(n):
        ev = events[i]
        for _ in range(max_tries):
            h = rng.uniform(*mo["height_mm"])
            param = 0.0
            if mode == "translation":
                T = pose_from(target(mo["region_mm"]), h, fixed_R, R_probe)
            elif mode == "parallel_axis":
                R = rotvec_to_matrix(axis * d2r(rng.uniform(-25, 25))) @ fixed_R
                T = pose_from(target(mo["region_mm"]), h, R, R_probe)
            elif mode == "point_rotation":
                T0, P = pivot
                Q = rotvec_to_matrix(rng.normal(size=3) / np.sqrt(3) * d2r(15.0))
                T = make_transform(Q, P - Q @ P) @ T0
            elif ev == "reverberation":
                h = rng.uniform(*di["reverberation_height_mm"])
                R = (pointing_down(d2r(rng.uniform(-1, 1) * mo["heading_deg"])) @ rot("z", d2r(rng.uniform(-2.5, 2.5)))
                     @ rot("x", d2r(rng.uniform(-2.5, 2.5))))
                T = pose_from(target(mo["region_mm"]), h, R, R_probe)
            elif ev == "plate_edge":
                px, py = (np.asarray(cfg["phantoms"]["floor_plate_mm"], float) / 2)
                side = rng.choice([-1.0, 1.0])
                # put the central beam beyond the edge so that the plate fills only a share of
                # the fan's width at that depth; the (brighter) glass floor fills the rest
                half_width = (R_probe + h) * np.tan(np.radians(cfg["probe"]["fan_angle_deg"]) / 2)
                over = half_width * (1.0 - 2.0 * rng.uniform(*di["plate_edge_share"]))
                xy = np.array([side * (px + over), rng.uniform(-1, 1) * mo["region_mm"][1]])
                R = (pointing_down(d2r(rng.uniform(-10, 10))) @ rot("z", d2r(rng.uniform(-8, 8)))
                     @ rot("x", d2r(rng.uniform(-8, 8))))
                T = pose_from([xy[0], xy[1], 0.0], h, R, R_probe)
            else:
                T = pose_from(target(mo["region_mm"]), h, freehand_R(), R_probe)
                if ev == "bubble_ringdown":
                    param = rng.uniform(-0.6, 0.6)  # bubble position, fraction of the half fan
            if _accept(setup, scene, T):
                poses.append(ProbePose(T, ev, param))
                break
        else:
            raise RuntimeError(f"simulate: could not find an acceptable probe pose for {scene_name} frame {i}; "
                               "loosen motion.* or camera.* parameters")
    return poses


def validation_poses(setup: Setup, n: int, rng: np.random.Generator, max_tries: int = 4000) -> list[ProbePose]:
    """Probe on the wire phantom's top surface, scan plane roughly across the wires."""
    cfg = setup.cfg
    v = cfg["validation"]
    scene = setup.scenes["validation"]
    R_probe = float(cfg["probe"]["radius_mm"])
    top = cfg["phantoms"]["wires_box_mm"][2]
    c = np.array(cfg["phantoms"]["wires_center_mm"], float)
    poses = []
    for i in range(n):
        for _ in range(max_tries):
            t = np.radians(v["tilt_deg"])
            R = pointing_down(rng.uniform(-t, t)) @ rot("z", rng.uniform(-t, t)) @ rot("x", rng.uniform(-t, t))
            contact = np.array([c[0] + rng.uniform(-1, 1) * v["offset_mm"][0],
                                c[1] + rng.uniform(-1, 1) * v["offset_mm"][1], top])
            # the face touches the gel at its lowest point (the face is convex)
            T = make_transform(R, contact - R_probe * R[:, 1])
            low = T[:3, 3] + R_probe * R[:, 1]
            T[:3, 3] += np.array([0, 0, top - low[2]])
            if _accept(setup, scene, T):
                poses.append(ProbePose(T))
                break
        else:
            raise RuntimeError("simulate: could not find an acceptable validation pose")
    return poses
