"""Motion-level sessions with declared numbers: truth, tracked poses and what the user typed.

The simulator's own set-up (``simulate.scene``: camera, floor phantom and its board, probe
bracket), probe motion (``simulate.motion``) and true calibration (the water fit). The echo
points of each frame are the true plane's image line under the true calibration, with a
segmentation-like scatter and a per-frame whole-line offset (tracking). No image is
rendered (milliseconds per session).

A wrong declared number is made as the tracking stage would make it: a probe board declared
``probe`` times its true square gives PnP translations ``probe`` times the true ones (rotation
unchanged), likewise the floor board (``phantom``); a declared plane replaces the true one.
The marker-frame planes are then computed from those tracked poses and declared planes by
``geometry.transform_planes``, as ``tracking.driver`` does.
"""

from __future__ import annotations

import numpy as np

from planecal.geometry import clip_line_to_image, invert_rigid, transform_planes
from planecal.measurements.plane_lines import FrameMeasurements, SequenceMeasurements
from planecal.trust.declared import DeclaredGeometry

IMAGE = (640, 480)


def declared_session(n: int, seed: int, *, probe: float = 1.0, phantom: float = 1.0, plane=None,
                     point_noise_px: float = 0.5, track_noise_mm: float = 0.1, heading_deg=None, noise_seed=None):
    """(measurements, declared geometry, true calibration) of a single-plane motion-level session.

    Parameters
    ----------
    probe, phantom : float
        Factor on the tracked probe-marker / floor-marker translations (a declared square
        ``factor`` times the printed one).
    plane : array_like (4,), optional
        The declared floor plane in the floor marker's frame (default: the true one).
    heading_deg : float, optional
        The motion's rotation range about the vertical (with the tilts scaled alike): less
        rotation determines the plane worse.
    noise_seed : int, optional
        Draw the noise from this seed instead of the motion's stream (same poses, new noise).
    """
    from planecal.simulate.config import load_config
    from planecal.simulate.motion import calibration_poses
    from planecal.simulate.probe import ProbeModel, fit_calibration
    from planecal.simulate.scene import build_setup

    over = {}
    if heading_deg is not None:
        k = heading_deg / 35.0
        over = {"motion": {"heading_deg": heading_deg, "inplane_tilt_deg": 22.0 * k, "elevation_tilt_deg": 18.0 * k}}
    cfg = load_config(over)
    setup = build_setup(cfg)
    model = ProbeModel.from_config(cfg)
    truth = fit_calibration(model, setup.marker_from_probe, float(cfg["speed_of_sound"]["water"])).calibration
    rng = np.random.default_rng(seed)
    poses = calibration_poses(setup, "single_plane", n, rng, "freehand")
    if noise_seed is not None:
        rng = np.random.default_rng([seed, noise_seed])
    cam_from_floor = setup.camera_from_tank @ setup.tank_from_marker["floor"]
    true_plane = setup.phantom_planes["floor"][0]
    declared_plane = true_plane if plane is None else np.asarray(plane, float) / np.linalg.norm(np.asarray(plane, float)[:3])
    tracked_floor = cam_from_floor.copy()
    tracked_floor[:3, 3] *= phantom
    frames, station_from_marker = [], {}
    for i, p in enumerate(poses):
        cam_from_marker = setup.camera_from_tank @ p.tank_from_probe @ invert_rigid(setup.marker_from_probe)
        plane_m_true = transform_planes(invert_rigid(cam_from_marker) @ cam_from_floor, true_plane)
        tracked = cam_from_marker.copy()
        tracked[:3, 3] *= probe
        plane_m = transform_planes(invert_rigid(tracked) @ tracked_floor, declared_plane)
        line = truth.plane_to_image_line(plane_m_true)
        seg = clip_line_to_image(line, IMAGE, margin=5.0)
        if seg is None:
            continue
        t = np.linspace(0, 1, 200)[:, None]
        pts = seg[0] + t * (seg[1] - seg[0])
        nrm = line[:2] / np.linalg.norm(line[:2])
        pts = pts + nrm * (rng.normal(scale=track_noise_mm / truth.scale.mean())
                           + rng.normal(scale=point_noise_px, size=(len(pts), 1)))
        frames.append(FrameMeasurements(id=i, planes=plane_m[None], segments=seg[None], scores=np.ones(1), points=[pts]))
        station_from_marker[i] = tracked
    meas = SequenceMeasurements(name="single_plane", kind="single_plane", frames=frames, image_size=IMAGE,
                                nominal_spacing_mm=(0.30, 0.30))
    decl = DeclaredGeometry(
        sequence="single_plane", phantom="floor", planes=declared_plane[None], station_from_phantom=tracked_floor,
        station_from_marker=station_from_marker, probe_marker="probe", probe_square_mm=10.0, phantom_marker="floor", camera=True,
        phantom_square_mm=12.0, probe_squares_across=7, phantom_squares_across=9,
        speeds_m_s={"scanner": 1540.0, "calibration_medium": 1482.0, "validation_medium": None},
        nominal_spacing_mm=(0.30, 0.30))
    return meas, decl, truth


def mapped_rms_mm(a, b, image=IMAGE) -> float:
    """RMS distance (mm) over a 9 x 9 grid of the image between two calibrations' mapped points."""
    from planecal.trust.metric import image_grid

    g = image_grid(image)
    return float(np.sqrt(np.mean(np.sum((a.image_to_marker(g) - b.image_to_marker(g)) ** 2, axis=1))))


def inlier_measurements(out, meas):
    """Frame ids, plane ids, marker-frame planes and points of an outcome's inliers."""
    fr = {f.id: f for f in meas.frames}
    frames = np.array([f for f, _, _ in out.inliers])
    plane_ids = np.array([p for _, _, p in out.inliers])
    planes = np.array([fr[f].planes[p] for f, _, p in out.inliers])
    points = [fr[f].points[c] for f, c, _ in out.inliers]
    return frames, plane_ids, planes, points
