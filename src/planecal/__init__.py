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


def lazy_exports(package: str, exports: dict):
    """A package's module ``__getattr__`` that imports each re-exported name on first use.

    ``exports`` maps a name to the module defining it. Importing one submodule of the package
    then imports none of the others (nor the packages they import: no cycle through the
    package's ``__init__``). Use as ``__getattr__ = lazy_exports(__name__, _EXPORTS)``.
    """

    def __getattr__(name: str):
        if name in exports:
            from importlib import import_module

            return getattr(import_module(exports[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__

__all__ = [
    "Calibration",
    "CalibrationFailedError",
    "DatasetError",
    "DegenerateConfigurationError",
    "InsufficientMeasurementsError",
    "PlanecalError",
    "PoorlyDeterminedError",
    "__version__",
    "lazy_exports",
]
