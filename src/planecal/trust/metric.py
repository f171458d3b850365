"""The metric of mapped points: how far a parameter change moves the image in the marker frame.

A parameter change ``p`` over ``(delta, t, ax, ay)`` (``delta`` the left rotation increment of
:mod:`planecal.estimation.refine`) moves the marker-frame point of pixel ``g`` by ``G_g p``;
over a grid of the image ``p^T M p`` with ``M = mean_g G_g^T G_g`` is its mean square
displacement (mm^2). Every judgement of a calibration's uncertainty in planecal is in this
metric: millimetres of mapped points, not radians or mm/px.
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration
from planecal.geometry import left_jacobian_inverse, matrix_to_rotvec, skew


def image_grid(extent, n: int = 9) -> np.ndarray:
    """``n x n`` pixels (n*n, 2) spanning ``[0, w-1] x [0, h-1]``, ``extent = (w, h)``."""
    w, h = (float(x) for x in extent)
    u, v = np.linspace(0, w - 1, n), np.linspace(0, h - 1, n)
    return np.stack(np.meshgrid(u, v), -1).reshape(-1, 2)


def mapping_jacobian(cal: Calibration, grid) -> np.ndarray:
    """d X_marker / d (delta, t, ax, ay) of each grid pixel, shape (G, 3, 8).

    ``delta`` is the left rotation increment of :mod:`planecal.estimation.refine`
    (``R <- exp([delta]x) R``).
    """
    grid = np.asarray(grid, float)
    R, (ax, ay) = cal.rotation, cal.scale
    local = np.stack([ax * grid[:, 0], ay * grid[:, 1], np.zeros(len(grid))], 1) @ R.T
    G = np.zeros((len(grid), 3, 8))
    G[:, :, 0:3] = -skew(local)
    G[:, :, 3:6] = np.eye(3)
    G[:, :, 6] = R[:, 0] * grid[:, :1]
    G[:, :, 7] = R[:, 1] * grid[:, 1:2]
    return G


def mapping_metric(cal: Calibration, grid) -> np.ndarray:
    """``M`` (8, 8): ``p^T M p`` is the mean square mapped-point displacement (mm^2) of ``p``."""
    G = mapping_jacobian(cal, grid)
    return np.einsum("gki,gkj->ij", G, G) / len(G)


def point_std_mm(cal: Calibration, cov_local: np.ndarray, grid) -> np.ndarray:
    """RMS (sqrt of the trace) standard deviation of each grid pixel's mapped point, (G,) mm."""
    G = mapping_jacobian(cal, grid)
    return np.sqrt(np.clip(np.einsum("gki,ij,gkj->g", G, cov_local, G), 0, None))


def to_local(cal: Calibration, cov_params: np.ndarray) -> np.ndarray:
    """A covariance over ``(rotvec, t, ax, ay)`` mapped to ``(delta, t, ax, ay)``."""

    T = np.eye(8)
    T[:3, :3] = np.linalg.inv(left_jacobian_inverse(matrix_to_rotvec(cal.rotation)))
    return T @ cov_params @ T.T
