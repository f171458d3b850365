"""The all-frame calibration of every sequence of a dataset (the pipeline's ``calibrate_all``).

Each sequence of a known-plane dataset is calibrated from all its frames with
:func:`~planecal.estimation.procedure.calibrate_sequence`; the primary one
(:func:`~planecal.estimation.procedure.primary_sequence`) is *the* calibration of the dataset.
"""

from __future__ import annotations

import logging

from planecal.errors import PlanecalError
from planecal.estimation.moving import calibrate_moving_sequence
from planecal.estimation.options import CalibrationOptions
from planecal.estimation.procedure import primary_sequence
from planecal.trust.declared import declared_geometry

__all__ = ["calibrate_all_sequences"]

log = logging.getLogger("planecal.estimation")


def calibrate_all_sequences(meas: dict, ds, tracking, *, options=None):
    """Calibrate every sequence from all its frames, with the checks of the numbers declared in
    ``dataset.yaml`` (sensitivity, consistency), logging each result and its warnings. A
    calibration inconsistent with its data is returned (written for inspection, shown at the top
    of diagnostics.md), not refused.

    Parameters
    ----------
    meas : dict of str to SequenceMeasurements
        The dataset's measurements by sequence.
    ds : planecal.dataset.Dataset
        The dataset (its name in a refusal's message; its declared boards and planes).
    tracking : planecal.tracking.TrackingResult
        Its tracking (the declared planes' poses).
    options : CalibrationOptions, optional

    Returns
    -------
    document : dict
        ``{"format_version": 1, "primary": name, "sequences": {name: {"kind", **outcome}}}``, with
        ``line_timing`` for a sequence from a PLUS recording (:mod:`planecal.estimation.moving`)
        (``results/<dataset>/calibration_all.json``).
    outcomes : dict of str to CalibrationOutcome
    primary : str

    Raises
    ------
    PlanecalError
        A sequence's calibration refused (the message names the dataset and the sequence).
    """
    options = CalibrationOptions() if options is None else options
    results, outcomes = {}, {}
    for name, m in meas.items():
        try:
            out, timing = calibrate_moving_sequence(m, ds, tracking, name, options=options,
                                                    declared=declared_geometry(ds, tracking, name))
        except PlanecalError as exc:  # a refusal fails the job, naming dataset and sequence
            raise type(exc)(f"dataset {ds.name}: {exc}") from exc
        log.info("%s: %s; rms %.3f px; %d/%d frames inliers", name, out.calibration, out.rms_px, len(out.inlier_frames),
                 len(out.frames_used))
        for w in out.warnings:
            log.warning("%s: %s", name, w)
        if out.diagnostics.get("consistent") is False:
            log.warning("%s: INCONSISTENT with its data (%s): written for inspection; planecal calibrate would exit 3",
                        name, "; ".join(out.diagnostics.get("inconsistencies") or []))
        results[name] = {"kind": m.kind, **out.to_dict(), **({} if timing is None else {"line_timing": timing})}
        outcomes[name] = out
    primary = primary_sequence(meas)
    return {"format_version": 1, "primary": primary, "sequences": results}, outcomes, primary
