"""planecal: single-plane spatial calibration of freehand 3D ultrasound.

The public API (docs/conventions.md)::

    from planecal import Calibration
    from planecal.solvers import solve_minimal, solve_known_scale, solve_minimal_batch
    from planecal.robust import ransac
    from planecal.refine import refine
    from planecal.segmentation import detect_segments
    from planecal.io.plus import read_sequence
"""

from planecal.calibration import Calibration
from planecal.errors import (
    CalibrationFailedError,
    DatasetError,
    DegenerateConfigurationError,
    InsufficientMeasurementsError,
    PlanecalError,
    PoorlyDeterminedError,
)

__version__ = "0.1.0"

__all__ = [
    "Calibration",
    "CalibrationFailedError",
    "DatasetError",
    "DegenerateConfigurationError",
    "InsufficientMeasurementsError",
    "PlanecalError",
    "PoorlyDeterminedError",
    "__version__",
]
