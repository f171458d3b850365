"""What the LM refinement does to the trials' mapping error, per N (docs/study.md, the accuracy
limit): the RMS over the trials of the mapped-point RMS against the truth, before LM (RANSAC's
locally optimised model, the trial rows' ``init_*``) and after, the medians, the trials LM moved
most, and the RMS without the trial worst after LM.

python tools/lm_effect.py [--dataset sim_default] [--sequence single_plane] (after a pipeline run:
reports/<dataset>/trials.csv and data/<dataset>/ground_truth.yaml)
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np


def lm_effect(dataset: str = "sim_default", sequence: str = "single_plane", root: Path = Path(".")) -> list[dict]:
    """Per N: ``rms_refined``, ``rms_before_lm``, the medians, ``largest`` [(trial, before, after)]
    and the RMS of both without the trial worst after LM."""
    import yaml

    from planecal.calibration import PARAM_NAMES, Calibration
    from planecal.dataset import load, load_ground_truth
    from planecal.dataset.truth import truth_for_speed
    from planecal.estimation.options import CalibrationOptions
    from planecal.evaluation.accuracy import calibration_error
    from planecal.imaging.model import dataset_estimate_speed

    ds = load(root / "data" / dataset)
    kind = CalibrationOptions.from_config(yaml.safe_load((root / "config" / "config.yaml").read_text())).imaging.kind
    truth = truth_for_speed(load_ground_truth(root / "data" / dataset), float(dataset_estimate_speed(ds, kind)))
    size = tuple(ds.ultrasound.image_size)

    def rms_mm(params):  # the trial rows' gt_mapping_mm, for any parameters
        return calibration_error(Calibration.from_params([float(p) for p in params]), truth, size).mapping_rms_mm

    rows = [r for r in csv.DictReader(open(root / "reports" / dataset / "trials.csv"))
            if r["sequence"] == sequence and r["status"] == "ok"]
    out = []
    for n in sorted({int(r["n_frames"]) for r in rows}):
        rr = [r for r in rows if int(r["n_frames"]) == n]
        after = np.array([rms_mm([r[k] for k in PARAM_NAMES]) for r in rr])
        before = np.array([rms_mm([r["init_" + k] for k in PARAM_NAMES]) for r in rr])
        keep = np.arange(len(rr)) != int(np.argmax(after))
        q = lambda x: float(np.sqrt(np.mean(x ** 2)))  # noqa: E731
        top = np.argsort(after - before)[::-1][:3]
        out.append({"n": n, "rms_refined": q(after), "rms_before_lm": q(before), "median_refined": float(np.median(after)),
                    "median_before_lm": float(np.median(before)),
                    "largest": [(int(rr[k]["trial"]), float(before[k]), float(after[k])) for k in top],
                    "without_worst": (q(after[keep]), q(before[keep]))})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="The LM refinement's effect on the trials' mapping error (docs/study.md).")
    p.add_argument("--dataset", default="sim_default")
    p.add_argument("--sequence", default="single_plane")
    a = p.parse_args(argv)
    for r in lm_effect(a.dataset, a.sequence):
        moved = ", ".join(f"trial {t} {b:.2f} -> {f:.2f}" for t, b, f in r["largest"])
        print(f"N = {r['n']:2d}: RMS {r['rms_before_lm']:.3f} -> {r['rms_refined']:.3f} mm (median {r['median_before_lm']:.3f} -> "
              f"{r['median_refined']:.3f}); without the worst after LM {r['without_worst'][1]:.3f} -> {r['without_worst'][0]:.3f}; "
              f"moved most: {moved}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
