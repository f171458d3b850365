"""The repeatability study (paper section 6.1): trials of N frames drawn at random.

For each N and each trial, N of the sequence's tracked frames are drawn without
replacement by a generator seeded from ``(seed, dataset, sequence, N, trial)`` (CRC32 of the
names, so the draw does not depend on the process or on which other trials run), and the
calibration procedure runs on all their candidates.
"""

from __future__ import annotations

import logging
import time
import zlib

import numpy as np

from planecal.calibration import PARAM_NAMES
from planecal.errors import DegenerateConfigurationError, PlanecalError, PoorlyDeterminedError
from planecal.estimation.options import CalibrationOptions
from planecal.estimation.procedure import calibrate_sequence
from planecal.measurements.plane_lines import SequenceMeasurements
from planecal.study.options import TrialsOptions
from planecal.study.rows import TRIAL_COLUMNS, read_rows, write_rows  # noqa: F401 (re-exported)

log = logging.getLogger("planecal.study")




def _triu_text(C) -> str:
    C = np.asarray(C, float)
    return " ".join(repr(float(x)) for x in C[np.triu_indices(8)])


def uncertainty_columns(out) -> dict:
    """The trial-row columns of an outcome's diagnostics and uncertainty."""
    d = out.diagnostics or {}
    row = {"confident": int(bool(d.get("confident", False))),
           "gof_ratio": (d.get("goodness_of_fit") or {}).get("ratio", ""),
           "n_warnings": len(out.warnings)}
    u = out.uncertainty
    if u is not None:
        row["unc_trustworthy"] = int(bool(u.get("trustworthy", False)))
        row.update({f"unc_std_{k}": float(u["std"][k]) for k in PARAM_NAMES})
        row["unc_point_p50_mm"] = float(u["point_error_mm"]["p50"])
        row["unc_point_p95_mm"] = float(u["point_error_mm"]["p95"])
        row["unc_cov_local"] = _triu_text(u["cov_local"])
    from planecal.trust.metric import to_local

    row["noise_cov_local"] = _triu_text(to_local(out.calibration, out.covariance))
    return row


# The trials' timings, written beside the (deterministic) trial rows.
TIME_COLUMNS = ("sequence", "n_frames", "trial", "time_ms")


def trial_seed(seed: int, dataset: str, sequence: str, n: int, trial: int) -> np.random.SeedSequence:
    """The seed sequence of one trial (stable across processes and Python versions)."""
    return np.random.SeedSequence([int(seed), zlib.crc32(dataset.encode()), zlib.crc32(sequence.encode()), int(n), int(trial)])


def draw_frames(available, n: int, ss: np.random.SeedSequence) -> list[int]:
    """``n`` distinct frame ids from ``available``, sorted."""
    avail = np.asarray(sorted(available), int)
    rng = np.random.default_rng(ss)
    return sorted(rng.choice(avail, size=n, replace=False).tolist())


def trial_options(options, k: int):
    """The options of trial ``k``: RANSAC seeded ``options.ransac.seed + k``."""
    return options.replace(ransac={"seed": int(options.ransac.seed) + int(k)})


def run_trials(
    meas: SequenceMeasurements,
    dataset: str,
    n: int,
    count: int,
    study_seed: int,
    *,
    options=None,
    progress=None,
) -> list[dict]:
    """``count`` calibrations from ``n`` random frames each; one row per trial.

    A trial whose calibration fails (too few usable frames among the drawn ones, no
    consistent hypothesis) gives a row with ``status = "failed"`` and the reason, so the
    study reports failures instead of hiding them; a draw whose motion does not determine the
    calibration exactly (:class:`DegenerateConfigurationError`: RANSAC's samples all
    degenerate, a singular information matrix) gives ``status = "skipped"`` and the reason
    ("degenerate draw: ..."); one the diagnostics refuse because a direction's noise-only std
    exceeds ``tolerance_mm`` (:class:`~planecal.errors.PoorlyDeterminedError`) gives
    ``status = "refused"`` and the reason ("refused: ..."). N larger than the number
    of tracked frames gives one row with ``status = "skipped"`` and the reason. ``study_seed`` seeds the frame draws (with the names,
    N and the trial index); trial k's RANSAC uses ``options.ransac.seed + k``. ``options``
    (:class:`~planecal.estimation.options.CalibrationOptions`, default the schema's) go to
    :func:`planecal.estimation.procedure.calibrate_sequence`. Each row also carries
    ``time_ms``, the calibration's wall time (not in :data:`TRIAL_COLUMNS`: it varies from
    run to run; see :data:`TIME_COLUMNS`).
    """
    from planecal.imaging.model import imaging_model_for

    rows = []
    options = options if options is not None else CalibrationOptions()
    imaging = imaging_model_for(meas, options.imaging.kind)
    if imaging is not None:  # once, not in every trial: calibrate_sequence finds them moved
        meas = meas.displayed_for(imaging)
    available = meas.frame_ids
    if n > len(available):
        return [{
            "dataset": dataset, "sequence": meas.name, "kind": meas.kind, "n_frames": n, "trial": "", "status": "skipped",
            "reason": f"N = {n} exceeds the {len(available)} tracked frames of the sequence",
        }]
    for k in range(count):
        ss = trial_seed(study_seed, dataset, meas.name, n, k)
        frames = draw_frames(available, n, ss)
        row = {
            "dataset": dataset,
            "sequence": meas.name,
            "kind": meas.kind,
            "n_frames": n,
            "trial": k,
            "frames": " ".join(map(str, frames)),
        }
        t0 = time.perf_counter()
        try:
            out = calibrate_sequence(meas, frames, options=trial_options(options, k))
        except PoorlyDeterminedError as exc:
            # determined, but not to the tolerance: the method refused this draw (counted, not hidden)
            row.update(status="refused", reason=f"refused: {exc}", time_ms=1e3 * (time.perf_counter() - t0))
            rows.append(row)
            if progress:
                progress()
            continue
        except DegenerateConfigurationError as exc:
            # the draw's motion does not determine the calibration (exactly): not a failure of the method
            row.update(status="skipped", reason=f"degenerate draw: {exc}")
            rows.append(row)
            if progress:
                progress()
            continue
        except PlanecalError as exc:
            row.update(status="failed", reason=str(exc), time_ms=1e3 * (time.perf_counter() - t0))
            rows.append(row)
            if progress:
                progress()
            continue
        row.update(
            time_ms=1e3 * (time.perf_counter() - t0),
            status="ok",
            reason="",
            n_measurements=out.n_measurements,
            n_inlier_frames=len(out.inlier_frames),
            ransac_iterations=out.iterations,
            ransac_confident=int(out.confident),
            rms_px=out.rms_px,
        )
        row.update(dict(zip(PARAM_NAMES, out.calibration.params().tolist())))
        if out.initial is not None:
            row.update({f"init_{k}": v for k, v in zip(PARAM_NAMES, out.initial.params().tolist())})
        row.update(uncertainty_columns(out))
        rows.append(row)
        if progress:
            progress()
    return rows


def dataset_trials(meas: dict, dataset: str, n: int, trials: TrialsOptions | None = None, *, options=None,
                   progress=None) -> list[dict]:
    """The trials of N frames on every sequence of a dataset (the ``trials`` rule), logged.

    Parameters
    ----------
    meas : dict of str to SequenceMeasurements
        The dataset's measurements by sequence.
    dataset : str
    n : int
        Frames per trial.
    trials : TrialsOptions, optional
        How many trials and the seed of the draws (default the schema's).
    options : CalibrationOptions, optional
        As for :func:`run_trials`.
    progress : callable, optional
        ``progress(total, label)`` gives the callback of one sequence's trials (e.g.
        :class:`planecal.pipeline.jobs.Progress`).

    Returns
    -------
    list of dict
        :func:`run_trials` rows of every sequence, in the order of ``meas``.
    """
    trials = TrialsOptions() if trials is None else trials
    rows = []
    for name, m in meas.items():
        rows += run_trials(m, dataset, n, int(trials.count), int(trials.seed), options=options,
                           progress=progress(int(trials.count), f"trials {name} N={n}") if progress else None)
    failed = [r for r in rows if r["status"] == "failed"]
    for r in rows:
        if r["status"] in ("skipped", "refused"):
            log.warning("%s N=%s #%s %s: %s", r["sequence"], n, r["trial"], r["status"], r["reason"])
    for r in failed:
        log.warning("trial %s N=%s #%s failed: %s", r["sequence"], n, r["trial"], r["reason"])
    log.info("%d trials, %d failed, %d refused", len(rows), len(failed), sum(r["status"] == "refused" for r in rows))
    return rows


