"""Plane-line measurements: tracked planes joined with line candidates, and the physics prior.

:mod:`planecal.measurements.plane_lines` builds, saves and loads them;
:mod:`planecal.measurements.prior` demotes candidates that lie behind another echo.
"""

from planecal.measurements.plane_lines import (
    FrameMeasurements,
    MeasurementArrays,
    SequenceMeasurements,
    build_measurements,
    dataset_measurements,
    load_measurements,
    save_measurements,
)
from planecal.measurements.prior import PriorOptions, sequence_geometry, shadowing

__all__ = [
    "FrameMeasurements",
    "MeasurementArrays",
    "PriorOptions",
    "SequenceMeasurements",
    "build_measurements",
    "dataset_measurements",
    "load_measurements",
    "save_measurements",
    "sequence_geometry",
    "shadowing",
]
