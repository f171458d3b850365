"""Baselines side by side with the paper's method, on the same trials (beyond the paper).

Every trial of the study (its N frames, drawn by :mod:`planecal.study.trials`) is
calibrated by each method from the same candidates of the same frames, with the same
RANSAC seed where there is a RANSAC:

``minimal_ransac``      the paper's method: 4-frame minimal solver in RANSAC, then LM (the
                        trial itself, as the trials rule computed it);
``known_scale_ransac``  Algorithm 1 with the scanner's nominal spacing, 3-frame samples, in
                        the same RANSAC (same scoring, local optimisation and final LM);
``linear_all``          the non-minimal linear closed form on every candidate, no outlier
                        rejection (:func:`planecal.estimation.baselines.linear_calibration`);
``lm_all``              LM (:func:`planecal.refine.refine`) from ``linear_all`` on every
                        candidate: the older single-plane practice;
``linear_oracle``,      the same two on the true candidates only (simulated datasets: the
``lm_oracle``           candidates on the true plane echo, which the evaluation code reads off
                        the ground truth and passes in; estimators never see it).

:func:`estimate_methods` computes the calibrations (with times); :func:`method_rows`
evaluates them against ground truth and on the wire phantom.
"""

from __future__ import annotations

import logging
import time
from collections import Counter

import numpy as np

from planecal.calibration import PARAM_NAMES
from planecal.errors import PlanecalError

METHODS = ("minimal_ransac", "known_scale_ransac", "linear_all", "lm_all", "linear_oracle", "lm_oracle")
METHOD_COLUMNS = ("method", "N", "trial", "rotation_error_deg", "translation_error_mm", "pra_mm", "time_ms")
# What the estimation step writes per (method, trial): the calibration and its cost.
ESTIMATE_COLUMNS = ("method", "N", "trial", "status", "reason", "time_ms") + PARAM_NAMES

log = logging.getLogger("planecal.study")


def true_candidates(meas, ground_truth_sequence: dict | None, tol_px: float | None = None) -> dict:
    """Which (candidate, plane) pairs of a sequence lie on the true plane echo.

    Parameters
    ----------
    meas : SequenceMeasurements
    ground_truth_sequence : dict or None
        The sequence's entry of ``ground_truth.yaml`` (``frames`` with ``id`` and ``echo``,
        one (K, 2) pixel list or None per plane).
    tol_px : float, optional
        Largest RMS distance of the true echo to the candidate's line (default: the
        measurement-quality tolerance, 2 px).

    Returns
    -------
    dict
        ``{(frame id, candidate index, plane index): bool}``; empty without ground truth.
    """
    from planecal.evaluation.quality import LINE_TOL_PX, segment_rms_to_echo

    tol = LINE_TOL_PX if tol_px is None else float(tol_px)
    if not ground_truth_sequence:
        return {}
    echoes = {int(f["id"]): f.get("echo") or [] for f in ground_truth_sequence.get("frames", [])}
    out = {}
    for f in meas.frames:
        ech = echoes.get(f.id, [])
        for c, seg in enumerate(f.segments):
            for p in range(len(f.planes)):
                e = ech[p] if p < len(ech) else None
                out[(f.id, c, p)] = e is not None and len(e) >= 2 and segment_rms_to_echo(seg, e)[0] <= tol
    return out


def _timed(fn, *args, **kwargs):
    """``(fn(*args, **kwargs).calibration or None, wall time in ms, failure reason)``."""
    t0 = time.perf_counter()
    try:
        cal = fn(*args, **kwargs).calibration
        reason = ""
    except PlanecalError as exc:
        cal, reason = None, str(exc)
    return cal, 1e3 * (time.perf_counter() - t0), reason


def _points(arr, keep, refine_points):
    if refine_points == "endpoints":
        return [arr.segments[k] for k in keep]
    return [arr.points[k] if len(arr.points[k]) >= 2 else arr.segments[k] for k in keep]


def estimate_methods(meas, trial_rows: list[dict], *, oracle: dict | None = None, options=None,
                     times: dict | None = None) -> list[dict]:
    """The calibrations of every method on the given trials of one sequence.

    Parameters
    ----------
    meas : SequenceMeasurements
    trial_rows : list of dict
        The sequence's trial rows (:data:`planecal.study.trials.TRIAL_COLUMNS`): ``frames``
        gives each trial's frames; an ``ok`` row's parameters are ``minimal_ransac``'s
        result (not recomputed).
    oracle : dict, optional
        :func:`true_candidates` of the sequence; without it (no ground truth) the oracle
        methods are left out.
    options : planecal.estimation.options.CalibrationOptions, optional
        As the trials had them (trial k's RANSAC seed is ``options.ransac.seed + k``; the LM
        steps fit ``options.refine.points``). ``known_scale_ransac`` keeps the competing-model
        check: its second search uses the same known-scale solver, so it compares known-scale
        hypotheses with known-scale ones. Its known scale is ``meas.nominal_spacing_mm``.
    times : dict, optional
        ``{trial: ms}`` of ``minimal_ransac`` as the trials measured it.
    Returns
    -------
    list of dict
        Rows of :data:`ESTIMATE_COLUMNS`; ``status`` is ``ok`` or ``failed`` (with the reason).
    """
    from planecal.estimation.baselines import known_scale_solver, linear_calibration
    from planecal.estimation.options import CalibrationOptions
    from planecal.estimation.procedure import calibrate_sequence
    from planecal.estimation.refine import refine
    from planecal.imaging.model import imaging_model_for
    from planecal.study.evaluate import calibration_from_row
    from planecal.study.trials import trial_options

    options = options if options is not None else CalibrationOptions()
    imaging = imaging_model_for(meas, options.imaging.kind)
    if imaging is not None:  # every method sees the measurements the trials' calibrations saw
        meas = meas.displayed_for(imaging)
    refine_points = options.refine.points
    solver = known_scale_solver(meas.nominal_spacing_mm)
    out = []
    for r in trial_rows:
        if r.get("status") not in ("ok", "failed", "refused"):
            continue  # a skipped N or degenerate draw: no trial
        k = int(r["trial"])
        frames = [int(x) for x in str(r["frames"]).split()]
        n = int(r["n_frames"])
        arr = meas.arrays(frames)
        base = {"N": n, "trial": k}
        results = []  # (method, calibration or None, ms, reason)
        ms = float((times or {}).get(k, float("nan")))
        if r["status"] == "ok":
            results.append(("minimal_ransac", calibration_from_row(r), ms, ""))
        else:
            results.append(("minimal_ransac", None, ms, r.get("reason", "")))
        results.append(("known_scale_ransac", *_timed(
            calibrate_sequence, meas, frames, options=trial_options(options, k), solver=solver, sample_size=3)))
        selections = [("all", np.ones(len(arr.planes), bool))]
        if oracle:
            sel = np.array([bool(oracle.get((int(f), int(c), int(p)), False))
                            for f, c, p in zip(arr.frames, arr.line_ids, arr.plane_ids)], bool)
            selections.append(("oracle", sel))
        for name, sel in selections:
            keep = np.flatnonzero(sel)
            lin, ms_lin, why = _timed(linear_calibration, arr.planes[keep], arr.segments[keep])
            results.append((f"linear_{name}", lin, ms_lin, why))
            if lin is None:
                results.append((f"lm_{name}", None, ms_lin, why))
                continue
            cal, ms_lm, why = _timed(refine, lin, arr.planes[keep], _points(arr, keep, refine_points))
            results.append((f"lm_{name}", cal, ms_lin + ms_lm, why))  # the time from the start of linear
        for method, cal, ms, reason in results:
            row = {**base, "method": method, "time_ms": ms, "status": "ok" if cal is not None else "failed", "reason": reason}
            if cal is not None:
                row.update(dict(zip(PARAM_NAMES, cal.params().tolist())))
            out.append(row)
    return out


def method_rows(estimates: list[dict], pts, correction, truth, image_size=(640, 480)) -> list[dict]:
    """Rows of :data:`METHOD_COLUMNS`: errors against the ground-truth calibration
    (``truth``; empty without), mean PRA over the validation points ``pts`` (empty
    without), and the time. A failed estimate has all three errors empty."""
    from planecal.evaluation import calibration_error, pra
    from planecal.study.evaluate import calibration_from_row

    out = []
    for e in estimates:
        row = {k: e[k] for k in ("method", "N", "trial")}
        row.update(rotation_error_deg="", translation_error_mm="", pra_mm="", time_ms=float(e["time_ms"]),
                   failed=e["status"] != "ok")  # "failed" is not a column of methods.csv
        if e["status"] == "ok":
            cal = calibration_from_row(e)
            if truth is not None:
                err = calibration_error(cal, truth, image_size)
                row.update(rotation_error_deg=err.rotation_deg, translation_error_mm=err.translation_mm)
            if len(pts):
                we = pra(cal, pts.station_from_marker, pts.uv, pts.wire_point, pts.wire_direction, correction)
                row["pra_mm"] = float(np.mean(we.pra_mm))
        out.append(row)
    return out


def _median(rows, method, n, column):
    from planecal.study.tables import as_float

    v = np.array([as_float(r[column]) for r in rows if r["method"] == method and int(r["N"]) == n])
    v = v[np.isfinite(v)]
    return (float(np.median(v)) if len(v) else float("nan")), len(v)


def summary_lines(rows: list[dict]) -> list[str]:
    """One line per (method, N): medians of the errors and the time, and the trials counted."""
    out = []
    ns = sorted({int(r["N"]) for r in rows})
    for m in [m for m in METHODS if any(r["method"] == m for r in rows)]:
        for n in ns:
            (rot, k), (tr, _), (p, _), (ms, total) = (_median(rows, m, n, c) for c in
                                                     ("rotation_error_deg", "translation_error_mm", "pra_mm", "time_ms"))
            out.append(f"{m:>18s} N={n:<3d} median rotation {rot:.3f} deg, translation {tr:.3f} mm, PRA {p:.3f} mm, "
                       f"time {ms:.1f} ms ({k} of {total} trials with an error against truth)")
    return out


def dataset_methods(meas: dict, trial_rows: list[dict], time_rows: list[dict], ground_truth: dict | None, *,
                    options=None) -> list[dict]:
    """Every method on the primary sequence's trials of one N (the ``methods`` rule), logged.

    Parameters
    ----------
    meas : dict of str to SequenceMeasurements
        The dataset's measurements by sequence.
    trial_rows, time_rows : list of dict
        The trials of this N (``results/<dataset>/trials/N<n>.csv``) and their times.
    ground_truth : dict or None
        ``ground_truth.yaml`` (simulated datasets): only tells the oracle methods which
        candidates are true.
    options : CalibrationOptions, optional

    Returns
    -------
    list of dict
        :data:`ESTIMATE_COLUMNS` rows.
    """
    from planecal.estimation.procedure import primary_sequence

    primary = primary_sequence(meas)
    rows = [r for r in trial_rows if r["sequence"] == primary]
    times = {int(r["trial"]): float(r["time_ms"]) for r in time_rows if r["sequence"] == primary}
    oracle = true_candidates(meas[primary], ground_truth.get("sequences", {}).get(primary)) if ground_truth else None
    if oracle is not None:
        log.info("%s: %d of %d candidate-plane pairs on the true echo", primary, sum(oracle.values()), len(oracle))
    est = estimate_methods(meas[primary], rows, oracle=oracle, options=options, times=times)
    failed = Counter(e["method"] for e in est if e["status"] != "ok")
    for m, k in sorted(failed.items()):  # a result of the comparison, not a fault of the data: INFO
        log.info("%s N=%s: %d trials gave no calibration (counted in the figure's legend), e.g. %s", m,
                 rows[0]["n_frames"] if rows else "?", k,
                 next(e["reason"] for e in est if e["method"] == m and e["status"] != "ok"))
    return est


def dataset_method_rows(ds, tracking, wires: dict, estimates: list[dict], ground_truth: dict | None,
                        evaluation=None, imaging_kind: str = "scan_geometry") -> list[dict]:
    """:func:`method_rows` of a dataset's estimates (the ``methods_report`` rule), summary logged.

    ``evaluation``: :class:`~planecal.evaluation.options.EvaluationOptions` (the
    speed-of-sound correction; default the schema's). ``imaging_kind``: the imaging model the
    estimates were made with (config ``imaging_model.kind``): which speed of sound they are for.
    """
    from planecal.dataset.truth import truth_for_speed
    from planecal.imaging.model import dataset_estimate_speed
    from planecal.study.evaluate import sound_speed_correction, validation_points

    c_e = dataset_estimate_speed(ds, imaging_kind)
    truth = truth_for_speed(ground_truth, c_e) if ground_truth else None
    correction = sound_speed_correction(ds, evaluation, c_e)
    pts = validation_points(ds, tracking, wires, ground_truth, geometry=correction.geometry)
    rows = method_rows(estimates, pts, correction, truth, tuple(ds.ultrasound.image_size))
    for line in summary_lines(rows):
        log.info("%s", line)
    return rows
