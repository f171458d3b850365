"""Motion-level sessions whose echoes follow the scanner's exact image formation (no image rendered).

The simulator's set-up (camera, floor phantom, probe bracket), probe motion and probe model. Each
frame's echo points are the floor's intersection with the scan plane, in the probe frame, shown
where the simulated scanner shows them in the calibration medium (water): range from the apex
``R + (c0 / c)(rho - R)`` along each scan line (:meth:`planecal.simulate.probe.ProbeModel.probe_to_pixel`),
inside the fan; then, optionally, a segmentation-like scatter and a per-frame whole-line offset
(tracking). The measurements carry the speeds of sound and the scan geometry read off the fan
mask, as a dataset's do, so the imaging model (:mod:`planecal.imaging.model`) applies to them.

This isolates the model: with the noise off, what moves a calibration (or the free plane of the
consistency test) from the truth is the model's misfit to the image formation alone
(docs/imaging_model.md, ``tools/imaging_model_study.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.geometry import invert_rigid, transform_planes

__all__ = ["EchoSession", "echo_session"]


@dataclass(frozen=True)
class EchoSession:
    """Measurements, declared geometry and truth of a motion-level session.

    Attributes
    ----------
    meas : SequenceMeasurements
        With ``speeds``, ``geometry`` (from the fan mask), ``image_size`` and ``depth_mm``.
    declared : DeclaredGeometry
        The right numbers (true poses, planes, boards).
    truth_water, truth_scanner : Calibration
        The best 8-DOF fit over the fan in the calibration medium; the exact calibration at the
        scanner's own speed (the display grid).
    model : ProbeModel
    marker_from_probe : ndarray, shape (4, 4)
        The probe frame (apex origin) in the marker frame.
    """

    meas: object
    declared: object
    truth_water: object
    truth_scanner: object
    model: object
    marker_from_probe: np.ndarray


def echo_session(n: int, seed: int, *, point_noise_px: float = 0.0, track_noise_mm: float = 0.0, config=None,
                 step_mm: float = 0.5, plane_offset_mm: float = 0.0) -> EchoSession:
    """A single-plane motion-level session of ``n`` frames with exact echoes.

    Parameters
    ----------
    n : int
        Frames (poses whose line shows in the fan).
    seed : int
        The motion's and the noise's seed.
    point_noise_px, track_noise_mm : float
        Scatter of each echo point across its line (px), and a per-frame offset of the whole line
        (mm at the image), both Gaussian; 0: exact echoes.
    config : dict, optional
        Simulation overrides (``planecal.simulate.config``).
    step_mm : float
        Spacing of the echo points along the line in the probe frame.
    plane_offset_mm : float
        The floor plane declared this far off (its ``d`` plus this, the normal kept): the
        measurements' marker-frame planes and the declared geometry are made from it; the echoes
        from the true plane.
    """
    from planecal.measurements.plane_lines import FrameMeasurements, SequenceMeasurements
    from planecal.scan_geometry import estimate_scan_geometry
    from planecal.simulate.config import load_config
    from planecal.simulate.motion import calibration_poses
    from planecal.simulate.probe import ProbeModel, display_spacing, fit_calibration
    from planecal.simulate.scene import build_setup
    from planecal.trust.declared import DeclaredGeometry

    cfg = load_config(config)
    setup = build_setup(cfg)
    model = ProbeModel.from_config(cfg)
    c_w, c0 = float(cfg["speed_of_sound"]["water"]), float(model.c0)
    mfp = setup.marker_from_probe
    truth_w = fit_calibration(model, mfp, c_w).calibration
    truth_0 = fit_calibration(model, mfp, c0).calibration
    rng = np.random.default_rng(seed)
    poses = calibration_poses(setup, "single_plane", 4 * n, rng, "freehand")
    cam_from_floor = setup.camera_from_tank @ setup.tank_from_marker["floor"]
    plane = setup.phantom_planes["floor"][0]
    declared = np.asarray(plane, float) + np.array([0.0, 0.0, 0.0, plane_offset_mm])
    rho_max = model.true_range(model.radius + model.depth, c_w)
    frames, station_from_marker = [], {}
    for i, p in enumerate(poses):
        if len(frames) == n:
            break
        cam_from_marker = setup.camera_from_tank @ p.tank_from_probe @ invert_rigid(mfp)
        plane_m = transform_planes(invert_rigid(cam_from_marker) @ cam_from_floor, plane)
        pl = transform_planes(invert_rigid(mfp), plane_m)  # in the probe frame (apex origin)
        nxy = np.hypot(pl[0], pl[1])
        if nxy < 1e-6:
            continue
        p0 = -pl[3] * pl[:2] / nxy**2
        t = np.array([-pl[1], pl[0]]) / nxy
        s = np.arange(-2 * rho_max, 2 * rho_max, step_mm)
        X = np.zeros((len(s), 3))
        X[:, :2] = p0 + s[:, None] * t
        rho, phi = np.hypot(X[:, 0], X[:, 1]), np.arctan2(X[:, 0], X[:, 1])
        inside = (rho >= model.radius) & (rho <= rho_max) & (np.abs(phi) <= model.half_angle)
        if inside.sum() < 40:
            continue
        uv = model.probe_to_pixel(X[inside], c_w)
        # across the displayed line (the chord's normal) in px
        d = uv[-1] - uv[0]
        nrm = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        uv = uv + nrm * (rng.normal(scale=track_noise_mm / np.mean(model.spacing)) if track_noise_mm else 0.0)
        if point_noise_px:
            uv = uv + nrm * rng.normal(scale=point_noise_px, size=(len(uv), 1))
        seg = uv[[0, -1]]
        plane_decl = transform_planes(invert_rigid(cam_from_marker) @ cam_from_floor, declared)
        frames.append(FrameMeasurements(id=i, planes=plane_decl[None], segments=seg[None], scores=np.ones(1), points=[uv]))
        station_from_marker[i] = cam_from_marker
    spacing = (display_spacing(cfg),) * 2
    geometry = estimate_scan_geometry(model.fan_mask(), spacing)
    meas = SequenceMeasurements(name="single_plane", kind="single_plane", frames=frames, geometry=geometry,
                                image_size=tuple(model.image_size), nominal_spacing_mm=spacing,
                                speeds={"scanner": c0, "calibration_medium": c_w, "imaging_medium": c0},
                                depth_mm=float(model.depth))
    b = cfg["boards"]
    decl = DeclaredGeometry(
        sequence="single_plane", phantom="floor", planes=declared[None], station_from_phantom=cam_from_floor,
        station_from_marker=station_from_marker, probe_marker="probe", probe_square_mm=float(b["probe"]["square_mm"]),
        phantom_marker="floor", phantom_square_mm=float(b["floor"]["square_mm"]),
        probe_squares_across=int(b["probe"]["columns"]) + 1, phantom_squares_across=int(b["floor"]["columns"]) + 1,
        speeds_m_s={"scanner": c0, "calibration_medium": c_w, "validation_medium": None}, nominal_spacing_mm=spacing)
    return EchoSession(meas, decl, truth_w, truth_0, model, mfp)
