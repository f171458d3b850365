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

from planecal.estimation.options import CalibrationOptions, CompetingOptions, RansacOptions, RefineOptions

__all__ = ["CalibrationOptions", "CalibrationOutcome", "CompetingOptions", "RansacOptions", "RefineOptions",
           "calibrate_sequence", "primary_sequence"]

_PROCEDURE = ("CalibrationOutcome", "calibrate_sequence", "primary_sequence")


def __getattr__(name):
    # Re-exported on first use: the procedure runs planecal.trust's checks, and planecal.trust
    # uses this package's refinement; importing it here would make "import planecal.trust"
    # (before anything else) a circular import.
    if name in _PROCEDURE:
        from planecal.estimation import procedure

        return getattr(procedure, name)
    raise AttributeError(f"module 'planecal.estimation' has no attribute {name!r}")
