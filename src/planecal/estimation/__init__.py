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
from planecal.estimation.procedure import CalibrationOutcome, calibrate_sequence, primary_sequence

__all__ = ["CalibrationOptions", "CalibrationOutcome", "CompetingOptions", "RansacOptions", "RefineOptions",
           "calibrate_sequence", "primary_sequence"]
