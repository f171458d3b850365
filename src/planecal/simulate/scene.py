"""The physical set-up: camera, tank, markers, phantoms, and the probe's marker mount.

Frames: ``tank`` (origin at the centre of the tank floor, z up, mm) is the simulator's world;
the dataset only ever sees ``camera``. Every checkerboard lies face up (or faces the camera)
with the marker-frame convention of docs/dataset_format.md: origin at the first inner
corner, x along the first row, y along the first column, z = x cross y pointing *into* the
board (away from the camera that sees it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planecal.dataset import Board
from planecal.geometry import invert_rigid, make_transform, rotvec_to_matrix, transform_planes

__all__ = ["Surface", "Scene", "Setup", "build_setup", "look_at", "rot"]


def rot(axis: str, angle: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle`` rad about the x, y or z axis."""
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def look_at(position, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``camera_from_world`` (4, 4) for an OpenCV camera (x right, y down, z forward)."""
    p, t, up = (np.asarray(a, float) for a in (position, target, up))
    z = t - p
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    world_from_camera = make_transform(np.column_stack([x, y, z]), p)
    return invert_rigid(world_from_camera)


def face_up_marker(origin_xy, heading: float, z: float) -> np.ndarray:
    """``tank_from_marker`` of a board lying face up at height ``z``: x along ``heading``."""
    x = np.array([np.cos(heading), np.sin(heading), 0.0])
    y = np.array([np.sin(heading), -np.cos(heading), 0.0])  # so that z = x cross y = -Z (into the board)
    return make_transform(np.column_stack([x, y, np.cross(x, y)]), [origin_xy[0], origin_xy[1], z])


@dataclass
class Surface:
    """A reflecting plane, in the tank frame, valid where it is the floor's visible surface.

    ``plane`` (4,) has its normal towards the water. ``kind`` is ``"plane"`` (a calibration
    plane, ``index`` into its phantom's planes), ``"glass_floor"``, ``"tank_wall"`` or
    ``"box_floor"``. ``specular`` / ``lobe`` (rad) / ``diffuse`` give the echo amplitude
    ``specular * exp(-theta^2 / 2 lobe^2) + diffuse * cos(theta) * N_c(0, 1)`` at incidence
    ``theta``. ``second`` = (thickness mm, speed m/s, amplitude) of a parallel back face.
    """

    kind: str
    plane: np.ndarray
    specular: float
    lobe: float
    diffuse: float
    index: int | None = None
    second: tuple[float, float, float] | None = None
    behind_scatter: float = 0.0
    behind_attenuation: float = 0.0  # dB/cm/MHz


@dataclass
class Scene:
    """What the ultrasound sees in one sequence.

    ``height`` maps tank (x, y) arrays to the visible floor height (the graph the downward
    beams hit first); ``surfaces`` are its planes plus the walls; ``wires`` (W, 2, 3) are
    wire (point, unit direction) in the tank frame; ``speed`` is the medium's (m/s).
    """

    name: str
    medium: str
    speed: float
    surfaces: list[Surface]
    height: callable
    walls_box: tuple[float, float, float]  # half-length x, half-width y, water level
    wires: np.ndarray | None = None
    wire_ids: list[str] = field(default_factory=list)
    contact: bool = False  # probe face in contact with the medium (gel): no water path


@dataclass
class Setup:
    """The whole session's geometry (all transforms 4x4, mm)."""

    cfg: dict
    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]
    camera_from_tank: np.ndarray
    boards: dict[str, Board]
    margin: float
    marker_from_probe: np.ndarray
    tank_from_marker: dict[str, np.ndarray]  # phantom markers (floor, wedge, wires)
    phantom_planes: dict[str, np.ndarray]     # in each phantom's marker frame, (P, 4)
    wires_marker: list[dict]                  # wire phantom: id, point, direction (marker frame)
    wire_layout: list[tuple[float, float]]    # (lateral offset, depth below the top), mm
    scenes: dict[str, Scene]


def _rect(x, y, cx, cy, hx, hy):
    return (np.abs(x - cx) <= hx) & (np.abs(y - cy) <= hy)


def build_setup(cfg: dict) -> Setup:
    """Deterministic geometry from the configuration (no randomness)."""
    cam = cfg["camera"]
    w, h = cam["image_size"]
    f = cam["focal_mm"] / (cam["pixel_um"] * 1e-3)
    cx = (w - 1) / 2 + cam["principal_offset_px"][0]
    cy = (h - 1) / 2 + cam["principal_offset_px"][1]
    K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
    dist = np.array(cam["distortion"], float)
    camera_from_tank = look_at(cam["position_mm"], cam["look_at_mm"])

    boards = {k: Board(int(v["rows"]), int(v["columns"]), float(v["square_mm"]))
              for k, v in cfg["boards"].items() if k != "margin_squares"}
    margin = float(cfg["boards"]["margin_squares"])

    # probe marker: board on a bracket on the handle, tilted towards the camera
    p = cfg["probe"]
    tilt = np.radians(p["marker_tilt_deg"])
    # z_m (into the board) = cos(t) y_p + sin(t) z_p: the visible face looks up and towards -z_p
    xm = np.array([1.0, 0.0, 0.0])
    zm = np.array([0.0, np.cos(tilt), np.sin(tilt)])
    ym = np.cross(zm, xm)
    R_pm = np.column_stack([xm, ym, zm]) @ rotvec_to_matrix(np.radians(p["marker_mount_error_deg"]))
    probe_from_marker = make_transform(R_pm, p["marker_offset_mm"])
    marker_from_probe = invert_rigid(probe_from_marker)

    ph, su, md, tk = cfg["phantoms"], cfg["surfaces"], cfg["media"], cfg["tank"]
    hx, hy = tk["size_mm"][0] / 2, tk["size_mm"][1] / 2
    walls_box = (hx, hy, float(tk["water_level_mm"]))
    lobe = lambda k: np.radians(su[k])
    c_water = float(cfg["speed_of_sound"]["water"])
    c_gel = c_water * float(cfg["speed_of_sound"]["gel_factor"])

    def walls():
        out = []
        for n, d in (((1, 0, 0), hx), ((-1, 0, 0), hx), ((0, 1, 0), hy), ((0, -1, 0), hy)):
            out.append(Surface("tank_wall", np.array([*n, d], float), su["wall_specular"], lobe("wall_lobe_deg"), su["wall_diffuse"]))
        return out

    glass = Surface("glass_floor", np.array([0, 0, 1.0, 0.0]), su["glass_specular"] * su["plate_specular"],
                    lobe("wall_lobe_deg"), su["wall_diffuse"])

    # ---- floor phantom: an acrylic plate on the glass floor, its board printed on its top
    pt = float(su["plate_thickness_mm"])
    px, py = ph["floor_plate_mm"][0] / 2, ph["floor_plate_mm"][1] / 2
    tank_from_floor = face_up_marker(ph["floor_marker_at_mm"], 0.0, pt)
    plate_top = np.array([0, 0, 1.0, -pt])
    floor_height = lambda x, y: np.where(_rect(x, y, 0, 0, px, py), pt, 0.0)
    floor_scene = Scene(
        "single_plane", "water", c_water,
        [Surface("plane", plate_top, su["plate_specular"], lobe("plate_lobe_deg"), su["plate_diffuse"], index=0,
                 second=(pt, su["plate_speed"], su["second_surface"]), behind_scatter=md["plate_scatter"],
                 behind_attenuation=md["plate_attenuation_db_cm_mhz"]), glass] + walls(),
        floor_height, walls_box)
    floor_planes = transform_planes(invert_rigid(tank_from_floor), plate_top[None])

    # ---- multi-plane phantom: a frustum with four facets of distinct slopes on a plinth
    wcx, wcy = ph["wedge_center_mm"]
    plx, ply, plt = ph["wedge_plinth_mm"][0] / 2, ph["wedge_plinth_mm"][1] / 2, ph["wedge_plinth_mm"][2]
    H = plt + float(ph["wedge_height_mm"])
    tx, ty = ph["wedge_top_mm"][0] / 2, ph["wedge_top_mm"][1] / 2
    slopes = np.radians(ph["wedge_slopes_deg"])
    # facet k: z = H - tan(a_k) (s_k . (p - c) - e_k), outward direction s_k, top edge e_k
    dirs = [(1, 0, tx), (-1, 0, tx), (0, 1, ty), (0, -1, ty)]
    wedge_planes_tank = [np.array([0, 0, 1.0, -plt]), np.array([0, 0, 1.0, -H])]
    for (sx, sy, e), a in zip(dirs, slopes):
        ta = np.tan(a)
        n = np.array([ta * sx, ta * sy, 1.0])
        # n.(x, y, z) + d = 0 through the top edge point c + e s at height H
        q = np.array([wcx + e * sx, wcy + e * sy, H])
        pl = np.append(n, -n @ q)
        wedge_planes_tank.append(pl / np.linalg.norm(n))
    wedge_planes_tank = np.array(wedge_planes_tank)

    def wedge_height(x, y):
        z = np.full(np.shape(x), H)
        for pl in wedge_planes_tank[2:]:
            z = np.minimum(z, -(pl[0] * x + pl[1] * y + pl[3]) / pl[2])
        z = np.maximum(z, plt)
        return np.where(_rect(x, y, wcx, wcy, plx, ply), z, 0.0)

    wedge_surfaces = [Surface("plane", wedge_planes_tank[k], su["plate_specular"], lobe("plate_lobe_deg"),
                              su["plate_diffuse"], index=k, behind_scatter=md["plate_scatter"],
                              behind_attenuation=md["plate_attenuation_db_cm_mhz"]) for k in range(len(wedge_planes_tank))]
    tank_from_wedge = face_up_marker((wcx - plx + 12.0, wcy + ply - 12.0), 0.0, plt)
    wedge_scene = Scene("multi_plane", "water", c_water, wedge_surfaces + [glass] + walls(), wedge_height, walls_box)
    wedge_planes = transform_planes(invert_rigid(tank_from_wedge), wedge_planes_tank)

    # ---- wire phantom (403 GS LE-like): gel box, wires along the box length (tank x)
    bx, by, bz = ph["wires_box_mm"]
    wcx2, wcy2 = ph["wires_center_mm"]
    top = bz
    wires_tank = []
    ids = []
    # a vertical column every 10 mm from 20 to 120 mm, plus lateral groups at 50 and 90 mm;
    # the wires run along tank y, so a probe facing the camera images them in cross-section
    layout = [(0.0, float(d)) for d in range(20, 121, 10)]
    layout += [(-30.0, 50.0), (-20.0, 50.0), (-10.0, 50.0)]
    layout += [(15.0, 90.0), (25.0, 90.0), (40.0, 90.0)]
    for k, (lat, depth) in enumerate(layout):
        wires_tank.append([[wcx2 + lat, wcy2, top - depth], [0.0, 1.0, 0.0]])
        ids.append(f"W{k + 1:02d}")
    wires_tank = np.array(wires_tank)
    tank_from_wires = face_up_marker((wcx2 - bx / 2 + 8.0, wcy2 + by / 2 - 8.0), 0.0, top)
    wires_marker = []
    m_from_t = invert_rigid(tank_from_wires)
    for wid, (pnt, d) in zip(ids, wires_tank):
        wires_marker.append({"id": wid, "point": (m_from_t[:3, :3] @ pnt + m_from_t[:3, 3]),
                             "direction": m_from_t[:3, :3] @ d})
    box_floor = Surface("box_floor", np.array([0, 0, 1.0, 0.0]), su["plate_specular"] * 0.5, lobe("plate_lobe_deg"), su["plate_diffuse"])
    wire_scene = Scene("validation", "gel", c_gel, [box_floor], lambda x, y: np.zeros(np.shape(x)),
                       (bx / 2 + 1e3, by / 2 + 1e3, top), wires=wires_tank, wire_ids=ids, contact=True)

    return Setup(
        cfg=cfg, K=K, dist=dist, image_size=(int(w), int(h)), camera_from_tank=camera_from_tank,
        boards=boards, margin=margin, marker_from_probe=marker_from_probe,
        tank_from_marker={"floor": tank_from_floor, "wedge": tank_from_wedge, "wires": tank_from_wires},
        phantom_planes={"floor": floor_planes, "wedge": wedge_planes},
        wires_marker=wires_marker,
        wire_layout=layout,
        scenes={"single_plane": floor_scene, "multi_plane": wedge_scene, "validation": wire_scene},
    )
