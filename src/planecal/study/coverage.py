"""How well the stated (jackknife) uncertainty predicts the error against ground truth.

For every ok trial with an uncertainty (columns ``unc_*`` of :data:`planecal.study.trials.TRIAL_COLUMNS`)
and a ground-truth calibration:

* per parameter, the error ``e`` in the local parameters (rotation increment about the marker
  axes, t, ax, ay; :func:`planecal.trust.uncertainty.local_difference`) against the stated 95 %
  interval ``|e| <= 1.96 sigma``: a calibrated Gaussian uncertainty covers 95 %;
* per pixel of a 9 x 9 grid over the image, the true mapped-point error ``|X - X_true|`` (mm)
  against the bound ``2 sigma_g`` with ``sigma_g = sqrt(trace C_g)`` the stated RMS std of
  that point: for a Gaussian error this covers 95.4 % (all the error along one direction) to
  99.3 % (isotropic);
* the ratio of the true RMS mapping error over the grid to the stated one (1 when calibrated,
  > 1 when the uncertainty is too small).
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import PARAM_NAMES, Calibration

COVERAGE_COLUMNS = ("sequence", "n_frames", "n_trials", "n_skipped", "n_refused", "n_failed", "param_coverage_95",
                    "rotation_coverage_95", "translation_coverage_95", "scale_coverage_95", "point_coverage_2sigma",
                    "ratio_true_to_stated_median", "ratio_true_to_stated_p90", "stated_point_p95_mm_median",
                    "true_mapping_rms_mm_median", "ratio_true_to_noise_only_median", "trustworthy_share",
                    "confident_share", "true_mapping_rms_mm_confident", "true_mapping_rms_mm_not_confident")


def cov_from_row(row: dict, column: str = "unc_cov_local") -> np.ndarray:
    """The (8, 8) covariance of a trial row (``unc_cov_local`` or ``noise_cov_local``, upper triangle)."""
    vals = np.array([float(x) for x in str(row[column]).split()])
    C = np.zeros((8, 8))
    C[np.triu_indices(8)] = vals
    return C + np.triu(C, 1).T


def trial_coverage(row: dict, truth: Calibration, grid) -> dict | None:
    """Coverage quantities of one trial row, or None when it has no uncertainty."""
    from planecal.trust.metric import point_std_mm
    from planecal.trust.uncertainty import local_difference

    if row.get("status") != "ok" or not str(row.get("unc_cov_local", "")).strip():
        return None
    cal = Calibration.from_params([float(row[k]) for k in PARAM_NAMES])
    C = cov_from_row(row)
    e = local_difference(cal, truth)
    sd = np.sqrt(np.clip(np.diag(C), 1e-300, None))
    inside = np.abs(e) <= 1.96 * sd
    true_pt = np.linalg.norm(cal.image_to_marker(grid) - truth.image_to_marker(grid), axis=1)
    stated = point_std_mm(cal, C, grid)
    noise = float("nan")
    if str(row.get("noise_cov_local", "")).strip():
        s_no = point_std_mm(cal, cov_from_row(row, "noise_cov_local"), grid)
        noise = float(np.sqrt(np.mean(true_pt ** 2)) / max(np.sqrt(np.mean(s_no ** 2)), 1e-300))
    return {
        "ratio_noise": noise,
        "confident": str(row.get("confident", "")) in ("1", "True", "true"),
        "inside": inside,
        "point_inside": float(np.mean(true_pt <= 2.0 * stated)),
        "ratio": float(np.sqrt(np.mean(true_pt ** 2)) / max(np.sqrt(np.mean(stated ** 2)), 1e-300)),
        "stated_p95": float(np.percentile(stated, 95)),
        "true_rms": float(np.sqrt(np.mean(true_pt ** 2))),
        "trustworthy": str(row.get("unc_trustworthy", "")) in ("1", "True", "true"),
    }


def coverage_table(rows, truth: Calibration, image_size=(640, 480)) -> list[dict]:
    """One row per (sequence, N): the coverage figures of :mod:`planecal.study.coverage`."""
    from planecal.trust.metric import image_grid

    grid = image_grid(image_size)
    out = []
    keys = sorted({(r["sequence"], int(r["n_frames"])) for r in rows}, key=lambda k: (k[0], k[1]))
    for seq, n in keys:
        sel = [r for r in rows if r["sequence"] == seq and int(r["n_frames"]) == n]
        cov = [c for c in (trial_coverage(r, truth, grid) for r in sel) if c is not None]
        row = {"sequence": seq, "n_frames": n, "n_trials": len(cov),
               "n_skipped": sum(r["status"] == "skipped" for r in sel),
               "n_refused": sum(r["status"] == "refused" for r in sel),
               "n_failed": sum(r["status"] == "failed" for r in sel)}
        if cov:
            ins = np.array([c["inside"] for c in cov])
            ratio = np.array([c["ratio"] for c in cov])
            row.update(
                param_coverage_95=float(ins.mean()),
                rotation_coverage_95=float(ins[:, 0:3].mean()),
                translation_coverage_95=float(ins[:, 3:6].mean()),
                scale_coverage_95=float(ins[:, 6:8].mean()),
                point_coverage_2sigma=float(np.mean([c["point_inside"] for c in cov])),
                ratio_true_to_stated_median=float(np.median(ratio)),
                ratio_true_to_stated_p90=float(np.percentile(ratio, 90)),
                stated_point_p95_mm_median=float(np.median([c["stated_p95"] for c in cov])),
                true_mapping_rms_mm_median=float(np.median([c["true_rms"] for c in cov])),
                trustworthy_share=float(np.mean([c["trustworthy"] for c in cov])),
                ratio_true_to_noise_only_median=float(np.nanmedian([c["ratio_noise"] for c in cov])),
                confident_share=float(np.mean([c["confident"] for c in cov])),
            )
            for flag, key in ((True, "true_mapping_rms_mm_confident"), (False, "true_mapping_rms_mm_not_confident")):
                v = [c["true_rms"] for c in cov if c["confident"] == flag]
                row[key] = float(np.median(v)) if v else float("nan")
        out.append(row)
    return out


def coverage_markdown(table: list[dict], dataset: str) -> str:
    """The coverage table as Markdown, with what the columns mean and the nominal values."""
    L = [f"# Uncertainty coverage: {dataset}", "",
         "How well the stated misfit-aware uncertainty (jackknife over frames, `uncertainty` in "
         "calibration.json) predicts the error against the simulator's ground truth, over the trials of "
         "the repeatability study. Nominal values for a calibrated Gaussian uncertainty: parameter "
         "coverage 0.95 (|error| <= 1.96 sigma); point coverage 0.954-0.993 (mapped-point error <= "
         "2 x its stated RMS std, on a 9 x 9 grid over the image); true / stated RMS ratio 1 (> 1: "
         "the stated uncertainty is too small). For comparison, the median true / stated ratio of the "
         "noise-only covariance (`covariance`). Last columns: the share of trials that call themselves "
         "`confident`, and the median true mapping error of the confident and the other trials.", "",
         "| sequence | N | trials | skipped | refused | failed | parameters | rotation | translation | scales | points (2 sigma) "
         "| true/stated median | p90 | noise-only true/stated | stated p95 (mm) | true RMS (mm) | trustworthy "
         "| confident | true RMS confident (mm) | true RMS not confident (mm) |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def f(x, fmt="{:.2f}"):
        return "" if x is None or (isinstance(x, float) and not np.isfinite(x)) else fmt.format(x)

    for r in table:
        L.append(f"| {r['sequence']} | {r['n_frames']} | {r['n_trials']} | {r['n_skipped']} | {r.get('n_refused', 0)} | {r['n_failed']} | "
                 f"{f(r.get('param_coverage_95'))} | {f(r.get('rotation_coverage_95'))} | "
                 f"{f(r.get('translation_coverage_95'))} | {f(r.get('scale_coverage_95'))} | "
                 f"{f(r.get('point_coverage_2sigma'))} | {f(r.get('ratio_true_to_stated_median'))} | "
                 f"{f(r.get('ratio_true_to_stated_p90'))} | {f(r.get('ratio_true_to_noise_only_median'), '{:.1f}')} | "
                 f"{f(r.get('stated_point_p95_mm_median'), '{:.3f}')} | "
                 f"{f(r.get('true_mapping_rms_mm_median'), '{:.3f}')} | {f(r.get('trustworthy_share'))} | "
                 f"{f(r.get('confident_share'))} | {f(r.get('true_mapping_rms_mm_confident'), '{:.3f}')} | "
                 f"{f(r.get('true_mapping_rms_mm_not_confident'), '{:.3f}')} |")
    return "\n".join(L) + "\n"


def dataset_coverage(rows: list[dict], ds, ground_truth: dict | None,
                     estimate_speed: float | None = None) -> tuple[list[dict], str]:
    """The coverage table of a dataset's trials and its Markdown (the ``uncertainty_coverage``
    rule); without ground truth an empty table and a note saying so. ``estimate_speed``: the
    speed of sound the trials' calibrations are for (default the calibration medium's): they
    are judged against the truth for that medium."""
    from planecal.dataset.truth import truth_for_speed

    if ground_truth is None:
        return [], (f"# Uncertainty coverage: {ds.name}\n\nNo ground truth for this dataset: coverage is measured on "
                    "simulated datasets only.\n")
    c_e = float(ds.speed_of_sound.calibration_medium if estimate_speed is None else estimate_speed)
    table = coverage_table(rows, truth_for_speed(ground_truth, c_e), tuple(ds.ultrasound.image_size))
    return table, coverage_markdown(table, ds.name)
