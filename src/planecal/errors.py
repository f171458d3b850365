"""Named errors raised by planecal's higher levels.

The minimal solvers never raise on degenerate or non-finite input: they return no
solution. Estimators built on them (RANSAC, refinement, the dataset and pipeline layers)
raise one of these, with a message that says what was wrong and where.
"""

from __future__ import annotations


class PlanecalError(Exception):
    """Base class of every error planecal raises on purpose."""


class InsufficientMeasurementsError(PlanecalError, ValueError):
    """Fewer usable measurements (or distinct frames) than an estimator needs."""


class DegenerateConfigurationError(PlanecalError, ValueError):
    """The measurements cannot determine the calibration (section 4.3 of the paper)."""


class PoorlyDeterminedError(DegenerateConfigurationError):
    """The measurements determine the calibration, but a direction's noise-only mapped-point
    std exceeds the tolerance (``diagnostics.tolerance_mm``): refused, not exactly degenerate."""


class CalibrationFailedError(PlanecalError, RuntimeError):
    """A robust estimation found no hypothesis consistent with the measurements."""


class DatasetError(PlanecalError, ValueError):
    """A dataset folder or file is invalid; the message names the file and the field."""


class ConfigError(PlanecalError, ValueError):
    """The pipeline's configuration file is invalid; the message names the file and the key."""
