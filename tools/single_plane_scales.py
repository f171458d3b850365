"""Why the single-plane scales are covered less well than the points at large N: the all-frame
calibration's scale errors against the truth, in its stated standard deviations, with the
session's tracking as estimated and switched off (docs/trust.md, "Misfit-aware uncertainty").

The dataset (default: the pipeline's ``data/sim_default``) is tracked and segmented as the
pipeline does; its single-plane sequence is calibrated from all its frames (the trial at
N = 30 of a 30-frame sequence) with the repository configuration's options, and judged against
the truth for the speed the calibration is for. ``tracking``: the probe's and the phantom's
true poses replace the estimated ones (each frame's marker-frame planes recomputed, as
``tools/multi_plane_coverage.py --switch-off tracking`` does); ``phantom_pose``: the phantom's
only; ``tracking+lines``: the true poses and, instead of each frame's detected candidates, the
simulated echo itself (``ground_truth.yaml``: the echo points where the simulated scanner shows
the surface, and their line). What stays then is the imaging model and the fit.

python tools/single_plane_scales.py [--dataset data/sim_default]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def true_echo_candidates(gt: dict, sequence: str = "single_plane") -> dict:
    """``{frame id: [one candidate]}``: each frame's simulated echo (points and line) as the
    segmentation's candidate records give a detection; frames without an echo get none."""
    out = {}
    for f in gt["sequences"][sequence]["frames"]:
        pts = [p for run in (f.get("echo") or []) for p in run]
        lines = f.get("lines") or []
        if len(pts) < 2 or not lines:
            out[str(f["id"])] = []
            continue
        out[str(f["id"])] = [{"segment": [pts[0], pts[-1]], "line": list(lines[0]), "score": 1.0, "rms_px": 0.0,
                              "contrast": 1.0, "points": pts}]
    return out


def scale_errors(root: Path, switches=("none", "phantom_pose", "tracking", "tracking+lines")) -> list[dict]:
    """Per switch: the scales, the truth's, the relative errors (%) and the errors in stated sigmas."""
    import multi_plane_coverage as mpc

    from planecal.calibration import PARAM_NAMES, Calibration
    from planecal.dataset import load, load_ground_truth
    from planecal.dataset.truth import truth_for_speed
    from planecal.evaluation.accuracy import calibration_error
    from planecal.imaging.model import dataset_estimate_speed
    from planecal.measurements import dataset_measurements
    from planecal.segmentation.driver import segment_dataset
    from planecal.study.coverage import cov_from_row
    from planecal.study.options import TrialsOptions
    from planecal.study.trials import dataset_trials
    from planecal.tracking import track_dataset
    from planecal.trust.uncertainty import local_difference

    options = mpc._options()
    ds, gt = load(root), load_ground_truth(root)
    truth = truth_for_speed(gt, float(dataset_estimate_speed(ds, options.imaging.kind)))
    tracked, seg = track_dataset(ds), segment_dataset(ds)["sequences"]
    n = len(ds.sequences["single_plane"].frames)
    out = []
    for what in switches:
        tracking = tracked if what == "none" else mpc._with_truth(ds, gt, tracked, what.split("+")[0])
        segments = {**seg, "single_plane": true_echo_candidates(gt)} if what.endswith("+lines") else seg
        meas = {"single_plane": dataset_measurements(ds, tracking, segments)["single_plane"]}
        row = dataset_trials(meas, root.name, n, TrialsOptions.from_config({"count": 1, "seed": 1}), options=options)[0]
        cal = Calibration.from_params([float(row[k]) for k in PARAM_NAMES])
        e, sd = local_difference(cal, truth), np.sqrt(np.diag(cov_from_row(row)))
        out.append({"switch_off": what, "frames": n, "scale": cal.scale, "truth": truth.scale,
                    "error_pct": calibration_error(cal, truth).scale_pct, "sigmas": e[6:8] / sd[6:8]})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="The all-frame single-plane calibration's scale errors, tracking as "
                                            "estimated and switched off (docs/trust.md).")
    p.add_argument("--dataset", type=Path, default=Path("data/sim_default"))
    a = p.parse_args(argv)
    for r in scale_errors(a.dataset):
        print(f"switch-off {r['switch_off']:14s} ({r['frames']} frames): ax {r['scale'][0]:.5f}, ay {r['scale'][1]:.5f} "
              f"mm/px against {r['truth'][0]:.5f}, {r['truth'][1]:.5f}: {r['error_pct'][0]:+.3f} %, "
              f"{r['error_pct'][1]:+.3f} %; {r['sigmas'][0]:+.2f} and {r['sigmas'][1]:+.2f} stated sigmas")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
