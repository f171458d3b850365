"""The trial tables' columns and their CSV files: what the tabulating rules read and write,
without the estimation the trials rule runs (so that their jobs do not import it)."""

from __future__ import annotations

import numpy as np

from planecal.calibration import PARAM_NAMES

TRIAL_COLUMNS = (
    "dataset",
    "sequence",
    "kind",
    "n_frames",
    "trial",
    "status",
    "reason",
    "frames",
    "n_measurements",
    "n_inlier_frames",
    "ransac_iterations",
    "ransac_confident",
    "rms_px",
) + PARAM_NAMES + tuple(f"init_{k}" for k in PARAM_NAMES) + (  # init_*: RANSAC's model before LM
    "confident",
    "gof_ratio",
    "n_warnings",
    "unc_trustworthy",
) + tuple(f"unc_std_{k}" for k in PARAM_NAMES) + ("unc_point_p50_mm", "unc_point_p95_mm", "unc_cov_local", "noise_cov_local")
"""Columns of a trial row. ``unc_*``: the jackknife uncertainty (:mod:`planecal.trust.uncertainty`):
``unc_std_rx..rz`` about the marker axes (rad, the local rotation increment), ``unc_std_tx..ay``;
``unc_point_p50/p95_mm`` of the mapped points' std over the image; ``unc_cov_local`` the 36
upper-triangle entries (row-major) of its covariance over (delta, t, ax, ay), space-separated;
``noise_cov_local`` the same for the noise-only covariance of the refinement."""


def write_rows(path, rows, columns=TRIAL_COLUMNS) -> None:
    """Write rows as CSV atomically; floats in ``repr`` form (exact, deterministic)."""
    import csv
    import io

    from planecal.io.atomic import write_text

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(float(v)) if isinstance(v, (float, np.floating)) else v) for k, v in r.items()})
    write_text(path, buf.getvalue())


def read_rows(path) -> list[dict]:
    import csv

    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))
