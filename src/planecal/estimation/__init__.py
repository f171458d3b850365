"""Estimation: from plane-line measurements to a calibration.

- :mod:`~planecal.estimation.ransac`: RANSAC over all line candidates (public entry point
  :func:`planecal.robust.ransac`);
- :mod:`~planecal.estimation.refine`: Levenberg-Marquardt refinement with the covariance (public
  entry point :func:`planecal.refine.refine`), on the damping loop of :mod:`~planecal.estimation.lm`;
- :mod:`~planecal.estimation.competing`: the search for a second consistent model;
- :mod:`~planecal.estimation.procedure`: one sequence's calibration (RANSAC, competing model,
  LM, diagnostics): :func:`calibrate_sequence`;
- :mod:`~planecal.estimation.baselines`: the estimators the study compares with;
- :mod:`~planecal.estimation.options`: the options objects of one calibration;
- :mod:`~planecal.estimation.outcome`: its result, :class:`CalibrationOutcome`, and its JSON form.
"""

from planecal import lazy_exports

_EXPORTS = {
    "CalibrationOptions": "planecal.estimation.options",
    "CompetingOptions": "planecal.estimation.options",
    "RansacOptions": "planecal.estimation.options",
    "RefineOptions": "planecal.estimation.options",
    "CalibrationOutcome": "planecal.estimation.outcome",
    "calibrate_sequence": "planecal.estimation.procedure",
    "primary_sequence": "planecal.estimation.procedure",
}


# re-exports are imported on first use (planecal.lazy_exports)
__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = sorted(_EXPORTS)
