"""Ground truth per frame: true image lines, the exact echo centre line, wire crossings."""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration
from planecal.geometry import invert_rigid, transform_planes
from planecal.simulate.probe import ProbeModel
from planecal.simulate.scene import Scene

__all__ = ["plane_truth", "wire_truth"]


def plane_truth(model: ProbeModel, scene: Scene, tank_from_probe: np.ndarray, planes_marker: np.ndarray,
                marker_from_probe: np.ndarray, cal: Calibration, step_mm: float = 2.0):
    """For each phantom plane: its image line under ``cal`` and the exact echo centre line.

    The echo centre line is where the plane, *where it is the visible surface*, crosses the
    scan plane (elevation 0) inside the fan, mapped to pixels with the exact speed-of-sound
    model. A plane that does not show in the fan gets ``None`` for both.

    Returns
    -------
    lines : list of (3,) lists or None
    echoes : list of (K, 2) lists or None
    """
    probe_from_marker = invert_rigid(marker_from_probe)
    planes_probe = transform_planes(probe_from_marker, planes_marker)
    lines, echoes = [], []
    c = scene.speed
    rho_max = model.true_range(model.radius + model.depth, c)
    for k, pl in enumerate(planes_probe):
        n, d = pl[:3], pl[3]
        nxy = np.hypot(n[0], n[1])
        if nxy < 1e-9:
            lines.append(None), echoes.append(None)
            continue
        # the line n_x x + n_y y + d = 0 in the scan plane, sampled densely
        p0 = -d * np.array([n[0], n[1]]) / nxy**2
        t = np.array([-n[1], n[0]]) / nxy
        s = np.arange(-2 * rho_max, 2 * rho_max, step_mm)
        X = np.zeros((len(s), 3))
        X[:, :2] = p0 + s[:, None] * t
        rho, phi = np.hypot(X[:, 0], X[:, 1]), np.arctan2(X[:, 0], X[:, 1])
        inside = (rho >= model.radius) & (rho <= rho_max) & (np.abs(phi) <= model.half_angle)
        Xt = X @ tank_from_probe[:3, :3].T + tank_from_probe[:3, 3]
        visible = np.abs(Xt[:, 2] - scene.height(Xt[:, 0], Xt[:, 1])) < 1e-6
        keep = inside & visible
        if keep.sum() < 2:
            lines.append(None), echoes.append(None)
            continue
        uv = model.probe_to_pixel(X[keep], c)
        lines.append(cal.plane_to_image_line(planes_marker[k]).tolist())
        echoes.append(uv.tolist())
    return lines, echoes


def wire_truth(model: ProbeModel, scene: Scene, tank_from_probe: np.ndarray, camera_from_tank: np.ndarray):
    """Every wire crossing the scan plane inside the fan: id, pixel (exact model), camera xyz."""
    probe_from_tank = invert_rigid(tank_from_probe)
    out = []
    for wid, (pnt, dvec) in zip(scene.wire_ids, scene.wires):
        p = probe_from_tank[:3, :3] @ pnt + probe_from_tank[:3, 3]
        dv = probe_from_tank[:3, :3] @ dvec
        if abs(dv[2]) < 1e-9:
            continue
        X = p - p[2] / dv[2] * dv
        rho, phi = np.hypot(X[0], X[1]), np.arctan2(X[0], X[1])
        rho_d = model.display_range(rho, scene.speed)
        if not model.in_fan_polar(rho_d, phi):
            continue
        uv = model.probe_to_pixel(X, scene.speed)
        Xt = tank_from_probe[:3, :3] @ X + tank_from_probe[:3, 3]
        Xc = camera_from_tank[:3, :3] @ Xt + camera_from_tank[:3, 3]
        out.append({"id": wid, "uv": uv.tolist(), "camera_xyz": Xc.tolist()})
    return out
