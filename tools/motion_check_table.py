"""The motion check's bound (planecal.trust.motion) on good and degenerate sessions: the table
of docs/trust.md ("The motion check before RANSAC").

For each case: the lower bound of the mapped-point std (mm, at the configured tracking error
0.15 mm per frame) that the poses allow, and whether the check refuses (above 10 mm).

* known plane: the simulator's own probe poses for every ``motion.mode`` (seeds 1-10, 12 and
  30 frames: the poses and marker-frame planes a session produces, no images rendered); with
  ``--measurements results/<dataset>/measurements.json``, every trial draw of the pipeline's
  study (the configured N and count) of each sequence;
* unknown plane: ``simulate.instances.unknown_plane_session`` (freehand with +-3 to +-25 deg
  tilts, and the degenerate motions), and every PLUS recording given with ``--plus``
  (e.g. data/plus-single-wall/SingleWallCalibrationTest.mha; a recording whose video and
  tracker are separate buffers: ``--plus-buffers VIDEO TRACKER``).

python tools/motion_check_table.py [--measurements results/sim_default/measurements.json]
    [--plus data/plus-single-wall/SingleWallCalibrationTest.mha]
    [--plus-buffers data/plus-water-tank/*VideoBuffer.igs.mha data/plus-water-tank/*TrackerBuffer-trimmed.igs.mha]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from planecal.geometry import invert_rigid, transform_planes
from planecal.trust.motion import MAX_MOTION_STD_MM, known_plane_motion, unknown_plane_motion


def simulator_planes(mode: str, n: int, seed: int):
    """Marker-frame planes (n, 4) of the simulator's probe poses for ``motion.mode``."""
    from planecal.simulate.config import load_config
    from planecal.simulate.motion import calibration_poses
    from planecal.simulate.scene import build_setup

    cfg = load_config({"motion": {"mode": mode}})
    setup = build_setup(cfg)
    poses = calibration_poses(setup, "single_plane", n, np.random.default_rng(seed), mode)
    top = np.array([0.0, 0.0, 1.0, -float(cfg["surfaces"]["plate_thickness_mm"])])
    plane_cam = transform_planes(setup.camera_from_tank, top)
    out = []
    for p in poses:
        cam_from_marker = setup.camera_from_tank @ p.tank_from_probe @ invert_rigid(setup.marker_from_probe)
        out.append(transform_planes(invert_rigid(cam_from_marker), plane_cam))
    return np.array(out)


def row(case: str, bounds) -> str:
    b = np.asarray(bounds, float)
    fin = b[np.isfinite(b)]
    refused = int(np.sum(~(b <= MAX_MOTION_STD_MM)))
    rng = ("unbounded" if not len(fin) else f"{fin.min():.3g} - {fin.max():.3g}"
           + (f" ({len(b) - len(fin)} unbounded)" if len(fin) < len(b) else ""))
    return f"| {case} | {len(b)} | {rng} | {refused} |"


def plus_poses(path):
    from planecal.io.plus import read_sequence
    from planecal.io.plus_transforms import resolve_transform

    poses, valid, _, _ = resolve_transform(read_sequence(path), None)
    return poses[valid]


def buffer_poses(video, tracker):
    """ProbeToReference at the video's timestamps, interpolated from a tracker buffer."""
    from planecal.io.plus import read_sequence
    from planecal.tracking.interpolate import interpolate_poses

    v, t = read_sequence(video), read_sequence(tracker)
    out = {}
    for name in ("ProbeToTracker", "ReferenceToTracker"):
        ok = t.valid[name]
        out[name], good, _ = interpolate_poses(t.timestamps[ok], t.transforms[name][ok], v.timestamps)
    P = np.einsum("fij,fjk->fik", np.linalg.inv(out["ReferenceToTracker"]), out["ProbeToTracker"])
    return P[np.all(np.isfinite(P), axis=(1, 2))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--measurements", type=Path, help="a pipeline results/<dataset>/measurements.json")
    ap.add_argument("--config", type=Path, default=Path("config/config.yaml"), help="for the trials' N, count, seed")
    ap.add_argument("--plus", type=Path, nargs="*", default=[])
    ap.add_argument("--plus-buffers", type=Path, nargs=2, action="append", default=[], metavar=("VIDEO", "TRACKER"))
    args = ap.parse_args(argv)
    L = [f"| case | sessions | bound (mm) | refused (> {MAX_MOTION_STD_MM:g} mm) |", "|---|---|---|---|"]
    for mode in ("freehand", "translation", "parallel_axis", "point_rotation"):
        for n in (12, 30):
            b = [known_plane_motion(P, np.arange(len(P))).std_mm for P in (simulator_planes(mode, n, s) for s in range(1, 11))]
            L.append(row(f"known plane, simulator motion.mode {mode}, {n} frames", b))
            print(L[-1], file=sys.stderr, flush=True)
    if args.measurements:
        import yaml

        from planecal.measurements.plane_lines import load_measurements
        from planecal.study.trials import draw_frames, trial_seed

        cfg = yaml.safe_load(args.config.read_text())["trials"]
        dataset = args.measurements.parent.name
        for name, meas in load_measurements(args.measurements).items():
            for n in [n for n in cfg["n_frames"] if n <= len(meas.frame_ids)]:
                b = []
                for k in range(cfg["count"]):
                    arr = meas.arrays(draw_frames(meas.frame_ids, n, trial_seed(cfg["seed"], dataset, name, n, k)))
                    b.append(known_plane_motion(arr.planes, arr.frames).std_mm)
                L.append(row(f"known plane, {dataset}/{name} trial draws, N = {n}", b))
                print(L[-1], file=sys.stderr, flush=True)
    from planecal.simulate.instances import unknown_plane_session

    for motion, tilt in (("freehand", 25.0), ("freehand", 15.0), ("freehand", 10.0), ("freehand", 5.0),
                         ("freehand", 3.0), ("translation", 25.0), ("about_normal", 25.0), ("one_axis", 25.0)):
        for n in (15, 40):
            b = []
            for seed in range(10):
                frames, _, _ = unknown_plane_session(np.random.default_rng(seed), n, motion=motion, max_tilt_deg=tilt)
                b.append(unknown_plane_motion([f.reference_from_marker for f in frames]).std_mm)
            L.append(row(f"unknown plane, {motion} +-{tilt:g} deg, {n} frames", b))
            print(L[-1], file=sys.stderr, flush=True)
    for p in args.plus:
        a = unknown_plane_motion(plus_poses(p))
        L.append(row(f"unknown plane, {p.name} (spreads {np.round(a.spread_deg, 2).tolist()} deg)", [a.std_mm]))
    for video, tracker in args.plus_buffers:
        a = unknown_plane_motion(buffer_poses(video, tracker))
        L.append(row(f"unknown plane, {video.name} + {tracker.name} (spreads {np.round(a.spread_deg, 2).tolist()} deg)",
                     [a.std_mm]))
    print("\n".join(L))
    return 0


if __name__ == "__main__":
    sys.exit(main())
