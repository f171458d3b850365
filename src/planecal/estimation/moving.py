"""The all-frame calibration of a dataset sequence acquired while moving (a PLUS source): with
the scan lines' firing times when ``plus.lag_document`` gives them, else with the check that
the frames' motion during a sweep does not bias the calibration beyond its uncertainty.

The marker's velocity at each frame comes from the tracker samples the frames' poses were
interpolated from (:func:`planecal.measurements.moving_frames.moving_inputs`). Sequences with
frames listed one by one have no time stamps: they are calibrated as before, with no record.
"""

from __future__ import annotations

import logging

from planecal.estimation.procedure import calibrate_sequence
from planecal.imaging.model import imaging_model_for
from planecal.measurements.line_timing import calibrate_with_line_timing, corrected_sequence
from planecal.measurements.moving_frames import applied_record, moving_inputs, unmodelled_motion_check, worst_case_timing
from planecal.trust.verdict import with_warning

log = logging.getLogger("planecal.estimation")

__all__ = ["calibrate_moving_sequence"]


def calibrate_moving_sequence(meas, ds, tracking, name: str, *, options, declared=None):
    """Calibrate sequence ``name`` of a dataset from all its frames, modelling the scan lines'
    firing times when the dataset gives them (``plus.lag_document``).

    Parameters
    ----------
    meas : SequenceMeasurements
    ds, tracking
        The dataset and its tracking (the PLUS source, the lag applied).
    options : CalibrationOptions
    declared : optional
        For :func:`~planecal.estimation.procedure.calibrate_sequence`.

    Returns
    -------
    outcome : CalibrationOutcome
        With a warning when frames moved during a worst-case sweep that is not modelled by
        more than the calibration's uncertainty can absorb
        (:func:`~planecal.measurements.moving_frames.unmodelled_motion_check`).
    record : dict or None
        The calibration document's ``line_timing`` entry (None for frames without time stamps).
    """
    imaging = imaging_model_for(meas, options.imaging.kind)
    if imaging is not None:  # the firing-time correction works in the display the calibration is for
        meas = meas.displayed_for(imaging)

    def final(m):
        return calibrate_sequence(m, options=options, declared=declared)

    inputs = moving_inputs(ds, tracking, name)
    if inputs is None:
        return final(meas), None
    quick_options = options.replace(diagnostics={"uncertainty": False}, competing={"enabled": False})

    def quick(m):
        return calibrate_sequence(m, options=quick_options)

    lag = inputs.lag
    if lag is not None and lag.timing is not None:
        out, report = calibrate_with_line_timing(meas, inputs.twists, lag.timing, quick, final=final)
        log.info("%s: scan-line timing applied (%s): %d of %d frames moved more than %.2g mm during their sweep",
                 name, lag.path.name, report["frames_over_tolerance"], report["frames"], report["tolerance_mm"])
        return out, applied_record(lag, inputs.lag_s, report, lag_source=inputs.lag_source)
    out = final(meas)
    rec = applied_record(lag, inputs.lag_s, None, lag_source=inputs.lag_source)
    if not inputs.twists:
        rec["unmodelled_motion"] = None
        return out, rec
    timing, sweep = worst_case_timing(inputs.frame_times, inputs.images)
    pe = (out.uncertainty or {}).get("point_error_mm") or {}

    def recalibrate(t):
        return quick(corrected_sequence(meas, inputs.twists, out.calibration, t)).calibration

    image_size = meas.image_size or (inputs.images.shape[2], inputs.images.shape[1])
    warning, check = unmodelled_motion_check(meas, inputs.twists, out.calibration, timing, sweep, recalibrate,
                                             uncertainty_mm=pe.get("p50"), image_size=image_size, lag=lag)
    rec["unmodelled_motion"] = check
    return (with_warning(out, warning) if warning else out), rec
