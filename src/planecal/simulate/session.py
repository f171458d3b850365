"""A whole simulated acquisition session, written in the drop-in dataset format."""

from __future__ import annotations

import multiprocessing as mp
import time
from pathlib import Path

import numpy as np

from planecal import __version__
from planecal.geometry import invert_rigid, make_transform, rotvec_to_matrix, transform_planes
from planecal.simulate.camera_render import CameraRenderer
from planecal.simulate.config import load_config
from planecal.simulate.motion import board_visible, calibration_poses, validation_poses
from planecal.simulate.probe import ProbeModel, display_spacing, fit_calibration
from planecal.simulate.scene import Setup, build_setup
from planecal.simulate.truth import plane_truth, wire_truth
from planecal.simulate.ultrasound import UltrasoundSimulator
from planecal.simulate.writer import atomic_dir, dump_yaml, write_png

__all__ = ["simulate_session", "main_simulate", "Session"]

# state shared with forked workers (built once in the parent, inherited copy-on-write)
_STATE: dict = {}


class Session:
    """The deterministic part of a session: geometry, models and all poses (no images).

    Parameters
    ----------
    seed : int
    config : dict, path or None
        Overrides of ``defaults.yaml``.
    pose_config : dict, path or None
        The configuration whose setup draws the probe poses (default: ``config``). With the
        same seed, a session whose camera or boards differ but whose ``pose_config`` is the
        other's has the same probe motion and ultrasound images: only the tracking changes.
    """

    def __init__(self, seed: int = 0, config=None, pose_config=None):
        self.seed = int(seed)
        self.cfg = load_config(config)
        self.setup: Setup = build_setup(self.cfg)
        pose_setup = self.setup if pose_config is None else build_setup(load_config(pose_config))
        self.model = ProbeModel.from_config(self.cfg)
        sos = self.cfg["speed_of_sound"]
        self.c_water = float(sos["water"])
        self.c_gel = self.c_water * float(sos["gel_factor"])
        mfp = self.setup.marker_from_probe
        self.fit_water = fit_calibration(self.model, mfp, self.c_water)
        self.fit_nominal = fit_calibration(self.model, mfp, self.model.c0)
        self.fit_gel = fit_calibration(self.model, mfp, self.c_gel)
        # Every random stream is keyed by what it draws (not by its position in a list), so a
        # sequence's poses and images do not change when another part of the session is resized
        # or when the work is split over another number of processes.
        ent = np.random.SeedSequence(self.seed).entropy
        self._entropy = ent
        stream = lambda *key: np.random.default_rng(np.random.SeedSequence(ent, spawn_key=key))
        ses = self.cfg["session"]
        self.intrinsics_poses = self._intrinsics_poses(ses["n_intrinsics_images"], stream(0, 0))
        self.poses = {
            "single_plane": calibration_poses(pose_setup, "single_plane", ses["n_single_plane"], stream(0, 1)),
            "multi_plane": calibration_poses(pose_setup, "multi_plane", ses["n_multi_plane"], stream(0, 2)),
            "validation": validation_poses(pose_setup, ses["n_validation"], stream(0, 3)),
        }
        self.background_seed = np.random.SeedSequence(ent, spawn_key=(1,))
        self.jobs = [("intrinsics", i) for i in range(len(self.intrinsics_poses))]
        self.jobs += [("pose_image", name) for name in ("floor", "wedge", "wires")]
        for seq in ("single_plane", "multi_plane", "validation"):
            self.jobs += [(seq, i) for i in range(len(self.poses[seq]))]

    # ------------------------------------------------------------------ poses
    def _intrinsics_poses(self, n: int, rng: np.random.Generator) -> list[np.ndarray]:
        """``camera_from_board`` for a hand-held board covering the image at varied tilts."""
        s = self.setup
        board = s.boards["intrinsics"]
        w, h = s.image_size
        Kinv = np.linalg.inv(s.K)
        size = np.array([(board.columns - 1) * board.square_mm, (board.rows - 1) * board.square_mm])
        out = []
        # spread the board centres over a jittered grid so corners of the image are covered
        gx, gy = 5, 4
        cells = [(i, j) for j in range(gy) for i in range(gx)]
        k = 0
        while len(out) < n:
            i, j = cells[k % len(cells)] if k < 4 * n else (rng.integers(gx), rng.integers(gy))
            k += 1
            if k > 400 * n:
                raise RuntimeError("simulate: could not place the intrinsics board; check camera/boards")
            u = (i + rng.uniform(0.2, 0.8)) / gx * w
            v = (j + rng.uniform(0.2, 0.8)) / gy * h
            Z = rng.uniform(480, 900)
            centre = Z * (Kinv @ np.array([u, v, 1.0]))
            tilt = rng.uniform(-1, 1, 2) * np.radians(42)
            roll = rng.uniform(-np.pi, np.pi)
            R = rotvec_to_matrix(np.array([tilt[0], tilt[1], 0.0])) @ rotvec_to_matrix(np.array([0, 0, roll]))
            t = centre - R @ np.array([size[0] / 2, size[1] / 2, 0.0])
            T = make_transform(R, t)
            if board_visible(s, T, board, 55.0, border_px=8.0):
                out.append(T)
        return out

    _GROUPS = {"intrinsics": 0, "pose_image": 1, "single_plane": 2, "multi_plane": 3, "validation": 4}
    _PHANTOMS = {"floor": 0, "wedge": 1, "wires": 2}

    def job_rngs(self, kind: str, key) -> tuple[np.random.Generator, np.random.Generator]:
        """The (camera, ultrasound) generators of one rendered item."""
        k = self._PHANTOMS[key] if kind == "pose_image" else int(key)
        base = (2, self._GROUPS[kind], k)
        mk = lambda j: np.random.default_rng(np.random.SeedSequence(self._entropy, spawn_key=base + (j,)))
        return mk(0), mk(1)

    def ultrasound_frame(self, us: UltrasoundSimulator, seq: str, i: int):
        """Re-form exactly the ultrasound frame ``i`` of ``seq`` that the dataset holds."""
        pose = self.poses[seq][i]
        return us.simulate(self.setup.scenes[seq], pose.tank_from_probe, self.job_rngs(seq, i)[1], pose.event, pose.event_param)

    def camera_from_marker(self, seq: str, i: int) -> np.ndarray:
        return self.setup.camera_from_tank @ self.poses[seq][i].tank_from_probe @ invert_rigid(self.setup.marker_from_probe)

    def camera_from_phantom(self, name: str) -> np.ndarray:
        return self.setup.camera_from_tank @ self.setup.tank_from_marker[name]


# ---------------------------------------------------------------------- rendering jobs
def _probe_handle(session: Session, camera_from_probe: np.ndarray) -> np.ndarray:
    """Corners (8, 3), camera frame, of the probe's handle (drawn as a dark occluder)."""
    R = session.model.radius
    xs, ys, zs = (-24, 24), (-175, R - 8), (-16, 16)
    P = np.array([[x, y, z] for x in xs for y in ys for z in zs], float)
    return P @ camera_from_probe[:3, :3].T + camera_from_probe[:3, 3]


def _render_job(idx: int):
    """Render job ``idx`` into the temporary dataset folder; return its ground-truth extras."""
    st = _STATE
    session: Session = st["session"]
    cam: CameraRenderer = st["camera"]
    us: UltrasoundSimulator = st["us"]
    tmp: Path = st["tmp"]
    kind, key = session.jobs[idx]
    rng, rng_us = session.job_rngs(kind, key)
    s = session.setup
    if kind == "intrinsics":
        T = session.intrinsics_poses[key]
        write_png(tmp / f"camera/intrinsics/{key:03d}.png", cam.render([(s.boards["intrinsics"], T)], rng), noisy=True)
        return idx, {}
    if kind == "pose_image":
        T = session.camera_from_phantom(key)
        write_png(tmp / f"camera/{key}_marker.png", cam.render([(s.boards[key], T)], rng), noisy=True)
        return idx, {}
    pose = session.poses[kind][key]
    cm = session.camera_from_marker(kind, key)
    cp = s.camera_from_tank @ pose.tank_from_probe
    img = cam.render([(s.boards["probe"], cm)], rng, occluders=[(_probe_handle(session, cp), 0.12)])
    write_png(tmp / f"camera/{kind}/{key:04d}.png", img, noisy=True)
    fr = session.ultrasound_frame(us, kind, key)
    write_png(tmp / f"us/{kind}/{key:04d}.png", fr.bmode)
    return idx, {"structures": fr.structures}


def _init_state(session: Session, tmp: Path):
    s = session.setup
    _STATE.clear()
    _STATE.update(
        session=session, tmp=tmp,
        camera=CameraRenderer(s.K, s.dist, s.image_size, session.cfg["camera"], s.margin,
                              np.random.default_rng(session.background_seed)),
        us=UltrasoundSimulator(session.model, session.cfg),
    )


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group: the parent handles it (and terminates the pool);
    # workers that also raised KeyboardInterrupt would each print a traceback.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_jobs(session: Session, tmp: Path, workers: int, progress=None) -> list[dict]:
    _init_state(session, tmp)
    n = len(session.jobs)
    results: list[dict] = [None] * n  # type: ignore[list-item]
    if workers <= 1 or "fork" not in mp.get_all_start_methods():
        for i in range(n):
            results[i] = _render_job(i)[1]
            if progress is not None:
                progress(i + 1, n, "rendering camera and ultrasound images")
    else:
        with mp.get_context("fork").Pool(workers, initializer=_ignore_sigint) as pool:
            for k, (i, extra) in enumerate(pool.imap_unordered(_render_job, range(n), chunksize=2)):
                results[i] = extra
                if progress is not None:
                    progress(k + 1, n, "rendering camera and ultrasound images")
    _STATE.clear()
    return results


# ---------------------------------------------------------------------- documents
#: The head of a simulated dataset.yaml: what it declares is what a user would type.
DATASET_HEADER = ("# Simulated by planecal.simulate; format: docs/dataset_format.md\n"
                  "# The boards' square_mm are the nominal printed sizes and the planes as designed, not declared as "
                  "measured (measured: add square_tolerance_mm, plane_tolerance)\n")


def _dataset_doc(session: Session, name: str) -> dict:
    s, cfg, m = session.setup, session.cfg, session.model
    b = lambda k: {"rows": s.boards[k].rows, "columns": s.boards[k].columns, "square_mm": s.boards[k].square_mm}

    def frames(seq):
        return [{"id": i, "ultrasound": f"us/{seq}/{i:04d}.png", "camera": f"camera/{seq}/{i:04d}.png"}
                for i in range(len(session.poses[seq]))]

    return {
        "format_version": 1,
        "name": name,
        "description": (f"Simulated freehand 3D ultrasound calibration session (planecal {__version__}, "
                        f"seed {session.seed}): camera-tracked curvilinear probe in a water tank, floor plane, "
                        "multi-plane phantom and 403 GS LE-like wire phantom. See docs/simulation.md."),
        "tracking": "camera",
        "camera": {
            "image_size": list(s.image_size),
            "calibration": {"board": b("intrinsics"),
                            "images": [f"camera/intrinsics/{i:03d}.png" for i in range(len(session.intrinsics_poses))]},
        },
        "markers": {k: b(k) for k in ("probe", "floor", "wedge", "wires")},
        "ultrasound": {
            "image_size": list(m.image_size),
            "nominal_spacing_mm": [display_spacing(cfg)] * 2,
            "depth_mm": m.depth,
            "mask": "us_mask.png",
        },
        "speed_of_sound_m_s": {"scanner": m.c0, "calibration_medium": session.c_water,
                               "validation_medium": session.c_gel},
        "phantoms": {
            "floor": {"marker": "floor", "pose_image": "camera/floor_marker.png",
                      "planes": s.phantom_planes["floor"]},
            "wedge": {"marker": "wedge", "pose_image": "camera/wedge_marker.png",
                      "planes": s.phantom_planes["wedge"]},
            "wires": {"marker": "wires", "pose_image": "camera/wires_marker.png",
                      "wires": [{"id": w["id"], "point": w["point"], "direction": w["direction"]} for w in s.wires_marker]},
        },
        "sequences": {
            "single_plane": {"phantom": "floor", "frames": frames("single_plane")},
            "multi_plane": {"phantom": "wedge", "frames": frames("multi_plane")},
        },
        "validation": {"phantom": "wires", "frames": frames("validation")},
    }


def _ground_truth_doc(session: Session, extras: list[dict]) -> dict:
    s, cfg, m = session.setup, session.cfg, session.model
    cal = session.fit_water.calibration
    by_job = {job: ex for job, ex in zip(session.jobs, extras)}
    seqs = {}
    for seq, phantom in (("single_plane", "floor"), ("multi_plane", "wedge")):
        fr = []
        for i, pose in enumerate(session.poses[seq]):
            # the phantom's planes in the probe marker's frame of this frame
            marker_from_phantom = s.marker_from_probe @ invert_rigid(pose.tank_from_probe) @ s.tank_from_marker[phantom]
            planes = transform_planes(marker_from_phantom, s.phantom_planes[phantom])
            lines, echoes = plane_truth(m, s.scenes[seq], pose.tank_from_probe, planes, s.marker_from_probe, cal)
            fr.append({
                "id": i,
                "camera_from_marker": session.camera_from_marker(seq, i),
                "lines": lines,
                "echo": [None if e is None else np.round(np.asarray(e), 3) for e in echoes],
                "event": pose.event,
                "distractors": by_job[(seq, i)].get("structures", []),
            })
        seqs[seq] = {"motion": cfg["motion"]["mode"], "frames": fr}
    val = []
    for i, pose in enumerate(session.poses["validation"]):
        val.append({"id": i, "camera_from_marker": session.camera_from_marker("validation", i),
                    "wires": wire_truth(m, s.scenes["validation"], pose.tank_from_probe, s.camera_from_tank)})
    fit = lambda f: {**f.calibration.to_dict(), "fit_rms_mm": f.rms_mm, "fit_max_mm": f.max_mm}
    bm = cfg["beam"]
    return {
        "format_version": 1,
        "seed": session.seed,
        "generator": f"planecal.simulate {__version__}",
        "calibration": fit(session.fit_water),
        "calibration_nominal": fit(session.fit_nominal),
        "calibration_validation": fit(session.fit_gel),
        # what a user loads for a patient: the imaging medium, by default the scanner's own speed
        "calibration_imaging": {**fit(session.fit_nominal), "speed_m_s": float(m.c0)},
        "marker_from_probe": s.marker_from_probe,
        "ultrasound_model": {
            **m.to_dict(),
            "center_mhz": cfg["probe"]["center_mhz"],
            "lateral_fwhm_rad": bm["lateral_fwhm_rad"],
            "axial_fwhm_mm": [bm["axial_fwhm_near_mm"], bm["axial_fwhm_far_mm"]],
            "elevation_fwhm_focus_mm": bm["elevation_fwhm_focus_mm"],
            "elevation_focus_mm": bm["elevation_focus_mm"],
            "elevation_divergence": bm["elevation_divergence"],
            "speed_calibration_medium_m_s": session.c_water,
            "speed_validation_medium_m_s": session.c_gel,
        },
        "camera": {"matrix": s.K, "distortion": s.dist, "image_size": list(s.image_size)},
        "intrinsics": {"camera_from_board": session.intrinsics_poses},
        "phantoms": {k: {"camera_from_phantom": session.camera_from_phantom(k)} for k in ("floor", "wedge", "wires")},
        "sequences": seqs,
        "validation": {"frames": val},
        # the parameters that define the session (the worker count does not)
        "simulation_config": {**cfg, "session": {k: v for k, v in cfg["session"].items() if k != "workers"}},
    }


def simulate_session(out, seed: int = 0, config=None, force: bool = False, workers: int | None = None,
                     pose_config=None, progress=None) -> Path:
    """Simulate a complete session into the dataset folder ``out``.

    Parameters
    ----------
    out : str or Path
        Output folder (``data/<name>``). Written atomically: a temporary sibling folder is
        renamed at the end, so an interrupted run leaves nothing half-written.
    seed : int
        Same seed and config -> byte-identical files.
    config : dict, str, Path or None
        Overrides of ``planecal/simulate/defaults.yaml`` (unknown keys are refused).
    force : bool
        Replace an existing ``out``.
    workers : int, optional
        Rendering processes (default ``session.workers``); does not change the result.
    pose_config : dict, str, Path or None
        Draw the probe poses with this configuration's setup (see :class:`Session`).
    progress : callable(done, total, message), optional
        Called after each rendered frame (e.g. a :class:`planecal.pipeline.jobs.Progress`).

    Returns
    -------
    Path
        ``out``.
    """

    out = Path(out)
    session = Session(seed, config, pose_config)
    name = session.cfg["session"]["name"] or out.name
    workers = int(session.cfg["session"]["workers"] if workers is None else workers)
    with atomic_dir(out, force) as tmp:
        write_png(tmp / "us_mask.png", session.model.fan_mask())
        extras = _run_jobs(session, tmp, workers, progress)
        dump_yaml(_dataset_doc(session, name), tmp / "dataset.yaml",
                  header=DATASET_HEADER)
        dump_yaml(_ground_truth_doc(session, extras), tmp / "ground_truth.yaml",
                  header="# Ground truth of the simulated session: for evaluation only, never for estimation.\n")
    return out


def main_simulate(seed: int = 0, out="data/sim_default", config=None, force: bool = False) -> int:
    """CLI entry: ``planecal simulate --seed S --out DIR [--config FILE] [--force]``."""
    t0 = time.perf_counter()
    path = simulate_session(out, seed=seed, config=config, force=force)
    dt = time.perf_counter() - t0
    print(f"planecal simulate: wrote {path} (seed {seed}) in {dt:.1f} s")
    return 0
