"""Error of a calibration against a reference or ground-truth calibration, and summary
statistics of the study."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration
from planecal.geometry import matrix_to_rotvec, rotation_angle_deg


@dataclass(frozen=True)
class CalibrationError:
    """Difference of a calibration from a reference.

    ``rotation_deg`` is the angle of ``R_ref^T R``; ``translation_mm`` the distance of the
    image origins; ``scale_pct`` (2,) the relative scale errors in %; ``rotation_xyz_deg``
    and ``translation_xyz_mm`` the same decomposed along the reference probe axes (x along
    image columns, y along rows, z normal to the scan plane), as in the paper's Fig. 9.
    """

    rotation_deg: float
    translation_mm: float
    scale_pct: np.ndarray
    rotation_xyz_deg: np.ndarray
    translation_xyz_mm: np.ndarray
    mapping_rms_mm: float


def calibration_error(cal: Calibration, ref: Calibration, image_size=(640, 480)) -> CalibrationError:
    """Errors of ``cal`` against ``ref``, including the RMS distance over the image of
    the points each maps a pixel to (``mapping_rms_mm``, on a 9 x 9 grid)."""
    dR = ref.rotation.T @ cal.rotation
    w = np.degrees(matrix_to_rotvec(dR))
    dt = ref.rotation.T @ (cal.translation - ref.translation)
    u = np.linspace(0, image_size[0] - 1, 9)
    v = np.linspace(0, image_size[1] - 1, 9)
    grid = np.stack(np.meshgrid(u, v), -1).reshape(-1, 2)
    rms = float(np.sqrt(np.mean(np.sum((cal.image_to_marker(grid) - ref.image_to_marker(grid)) ** 2, axis=1))))
    return CalibrationError(
        rotation_deg=float(rotation_angle_deg(ref.rotation, cal.rotation)),
        translation_mm=float(np.linalg.norm(cal.translation - ref.translation)),
        scale_pct=100.0 * (cal.scale / ref.scale - 1.0),
        rotation_xyz_deg=w,
        translation_xyz_mm=dt,
        mapping_rms_mm=rms,
    )


def mean_std(x) -> tuple[float, float, int]:
    """Mean, sample standard deviation and count of the finite values of ``x``."""
    a = np.asarray(x, float)
    a = a[np.isfinite(a)]
    if len(a) == 0:
        return float("nan"), float("nan"), 0
    return float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else 0.0, len(a)
