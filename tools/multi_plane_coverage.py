"""The stated uncertainty of multi-plane calibrations over sessions, not one: the experiment of
docs/trust.md ("Uncertainty coverage", multi-plane at large N).

The pipeline's coverage table (``reports/sim_default/uncertainty_coverage.md``) measures one
session: at N = 30 every trial is the same calibration, so its true/stated ratio is one draw.
This tool simulates a session per seed (the default configuration, 4 single-plane frames: the
multi-plane sequence does not depend on them), runs the pipeline's stages on it (tracking,
segmentation, measurements), the trials of the multi-plane sequence at N = 10, 20 (10 trials
each) and 30 (all frames) with the pipeline's calibration options, and prints the coverage
figures of :func:`planecal.study.coverage.dataset_coverage` per seed and N.

``--switch-off`` replaces estimated inputs by the simulation's truth before the measurements:
``phantom_pose`` the phantoms' poses (each frame's marker-frame planes recomputed from them),
``tracking`` the probe's poses as well. What stays is the line detection and the imaging model.

python tools/multi_plane_coverage.py --seeds 0-10 [--switch-off tracking] [--sessions DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]


def _options():
    """The repository configuration's calibration options (the schema's defaults where it is silent)."""
    from planecal.estimation.options import CalibrationOptions

    return CalibrationOptions.from_config(yaml.safe_load((REPO / "config" / "config.yaml").read_text()))


def _with_truth(ds, gt: dict, tracking, what: str):
    """``tracking`` with the phantoms' true poses (``what == "phantom_pose"``) or the phantoms' and
    the probe's (``"tracking"``), every frame's marker-frame planes recomputed."""
    from planecal.geometry import invert_rigid, transform_planes

    sequences = dict(tracking.sequences)
    for name, st in tracking.sequences.items():
        phantom = ds.sequences[name].phantom
        camera_from_phantom = np.asarray(gt["phantoms"][phantom]["camera_from_phantom"], float)
        true_pose = {int(f["id"]): np.asarray(f["camera_from_marker"], float) for f in gt["sequences"][name]["frames"]}
        frames = []
        for f in st.frames:
            pose = true_pose[int(f.id)] if what == "tracking" else f.camera_from_marker
            planes = transform_planes(invert_rigid(pose) @ camera_from_phantom, ds.phantoms[phantom].planes)
            frames.append(dataclasses.replace(f, camera_from_marker=pose, planes_marker=planes))
        sequences[name] = dataclasses.replace(st, frames=frames)
    return dataclasses.replace(tracking, sequences=sequences)


def session_coverage(root: Path, seed: int, options, switch_off: str = "none") -> list[dict]:
    """The coverage rows (one per N) of the multi-plane trials of seed ``seed``'s session, simulated
    into ``root`` unless it is there; ``options``: :class:`planecal.estimation.options.CalibrationOptions`."""
    from planecal.dataset import load, load_ground_truth
    from planecal.imaging.model import dataset_estimate_speed
    from planecal.measurements import dataset_measurements
    from planecal.segmentation.driver import segment_dataset
    from planecal.simulate import simulate_session
    from planecal.study.coverage import dataset_coverage
    from planecal.study.options import TrialsOptions
    from planecal.study.trials import dataset_trials
    from planecal.tracking import track_dataset

    if not (root / "dataset.yaml").is_file():
        simulate_session(root, seed=seed, config={"session": {"n_single_plane": 4, "workers": 2}})
    ds, gt = load(root), load_ground_truth(root)
    tracking = track_dataset(ds)
    if switch_off != "none":
        tracking = _with_truth(ds, gt, tracking, switch_off)
    meas = {"multi_plane": dataset_measurements(ds, tracking, segment_dataset(ds)["sequences"])["multi_plane"]}
    rows = []
    for n, count in ((10, 10), (20, 10), (30, 1)):
        rows += dataset_trials(meas, root.name, n, TrialsOptions.from_config({"count": count, "seed": 1}), options=options)
    table, _ = dataset_coverage(rows, ds, gt, dataset_estimate_speed(ds, options.imaging.kind))
    return table


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="The stated uncertainty of multi-plane calibrations over simulated sessions "
                                            "(docs/trust.md, 'Multi-plane at large N, over sessions').")
    p.add_argument("--seeds", type=_seeds, default=_seeds("0-10"), help="e.g. 0-10 or 0,2,3")
    p.add_argument("--switch-off", choices=("none", "phantom_pose", "tracking"), default="none")
    p.add_argument("--sessions", type=Path, default=Path("multi_plane_sessions"),
                   help="folder of the simulated sessions (kept: a second run reuses them)")
    a = p.parse_args(argv)
    options = _options()
    print(f"multi-plane trials, switch-off: {a.switch_off}; per seed and N: median true/stated, "
          "true mapping RMS (mm), points within 2 sigma")
    ratio30 = []
    for seed in a.seeds:
        table = session_coverage(a.sessions / f"s{seed}", seed, options, a.switch_off)
        cells = {r["n_frames"]: r for r in table}
        print(f"seed {seed:3d}: " + " | ".join(
            f"N={n} {cells[n]['ratio_true_to_stated_median']:.2f} {cells[n]['true_mapping_rms_mm_median']:.2f} "
            f"{cells[n]['point_coverage_2sigma']:.2f}" for n in sorted(cells)), flush=True)
        ratio30.append(cells[30]["ratio_true_to_stated_median"])
    r = np.asarray(ratio30)
    print(f"N = 30 over {len(r)} sessions: true/stated median {np.median(r):.2f}, range {r.min():.2f}-{r.max():.2f}, "
          f"above 1.5 in {int(np.sum(r > 1.5))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
