"""Estimation: from plane-line measurements to a calibration.

- :mod:`~planecal.estimation.ransac`: RANSAC over all line candidates (public entry point
  :func:`planecal.robust.ransac`);
- :mod:`~planecal.estimation.refine`: Levenberg-Marquardt refinement with the covariance (public
  entry point :func:`planecal.refine.refine`), on the damping loop of :mod:`~planecal.estimation.lm`;
- :mod:`~planecal.estimation.competing`: the search for a second consistent model;
- :mod:`~planecal.estimation.procedure`: one sequence's calibration (RANSAC, competing model,
  LM, diagnostics): :func:`calibrate_sequence`;
- :mod:`~planecal.estimation.baselines`: the estimators the study compares with;
- :mod:`~planecal.estimation.options`: the options objects of one calibration.
"""

_EXPORTS = {
    "CalibrationOptions": "planecal.estimation.options",
    "CompetingOptions": "planecal.estimation.options",
    "RansacOptions": "planecal.estimation.options",
    "RefineOptions": "planecal.estimation.options",
    "CalibrationOutcome": "planecal.estimation.procedure",
    "calibrate_sequence": "planecal.estimation.procedure",
    "primary_sequence": "planecal.estimation.procedure",
}


def __getattr__(name: str):
    # re-exports are imported on first use, so that importing one submodule of this package
    # does not import the others (and the packages they import: no cycle through __init__)
    if name in _EXPORTS:
        from importlib import import_module

        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = sorted(_EXPORTS)
