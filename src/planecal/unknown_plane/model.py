"""The unknown-plane model: a calibration and a plane in the tracker's reference frame.

Frame ``i`` has the tracked pose ``reference_from_marker = (R_i, p_i)``. A pixel ``(u, v)``
maps to ``X = R_i (R (ax u, ay v, 0) + t) + p_i`` in the reference frame, and the phantom is
one plane ``n . X + d = 0`` there (``|n| = 1``), fixed but unknown. In the marker frame of
frame ``i`` the plane is

    n_i = R_i^T n,    d_i = n . p_i + d,

and its image line is ``(A, B, C) = (ax n_i.r1, ay n_i.r2, n_i.t + d_i)`` (the known-plane
line of :mod:`planecal.estimation.refine`). The 11 parameters are the 8 of the calibration
``(rotvec, t, ax, ay)`` and the plane's normal (2 degrees of freedom) and offset ``d``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planecal.calibration import Calibration

PARAM_NAMES = ("rx", "ry", "rz", "tx", "ty", "tz", "ax", "ay", "plane_tilt_1", "plane_tilt_2", "plane_d")


@dataclass(frozen=True, eq=False)
class PoseFrame:
    """One frame of an unknown-plane session: its tracked pose and its line candidates.

    Attributes
    ----------
    id : int
        Frame id (for a PLUS file: the frame index).
    reference_from_marker : ndarray, shape (4, 4)
        The probe marker's pose in the tracker's reference frame, mm.
    segments : ndarray, shape (C, 2, 2)
        Candidate segment end points, px, best first (C may be 0).
    points : list of C arrays, shape (k, 2)
        Each candidate's sub-pixel echo points, px.
    """

    id: int
    reference_from_marker: np.ndarray
    segments: np.ndarray
    points: list = field(default_factory=list)


def unit_plane(plane) -> np.ndarray:
    """``(n, d)`` scaled to ``|n| = 1`` with the sign making ``d <= 0`` (a canonical sign)."""
    p = np.asarray(plane, float)
    p = p / np.linalg.norm(p[:3])
    return -p if p[3] > 0 else p


def marker_planes(plane, poses) -> np.ndarray:
    """The reference-frame plane (4,) in each frame's marker frame, (F, 4) with unit normals."""
    plane = unit_plane(plane)
    poses = np.asarray(poses, float).reshape(-1, 4, 4)
    n_m = np.einsum("fji,j->fi", poses[:, :3, :3], plane[:3])
    d_m = poses[:, :3, 3] @ plane[:3] + plane[3]
    return np.column_stack([n_m, d_m])


def image_lines(calibration: Calibration, plane, poses) -> np.ndarray:
    """Image lines ``(a, b, c)`` (F, 3), normalised ``a^2 + b^2 = 1``, of the plane in each frame.

    A frame whose scan plane is parallel to the phantom plane has no line: its row is NaN.
    """
    pm = marker_planes(plane, poses)
    H = calibration.h
    A = pm[:, :3] @ H[:, 0]
    B = pm[:, :3] @ H[:, 1]
    C = pm[:, :3] @ calibration.translation + pm[:, 3]
    g = np.hypot(A, B)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.column_stack([A, B, C]) / g[:, None]
    out[g < 1e-12] = np.nan
    return out


def to_reference(calibration: Calibration, poses, uv) -> np.ndarray:
    """Image points ``uv`` (k, 2) of frames with ``poses`` (k, 4, 4) in the reference frame, (k, 3)."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    Xm = uv @ calibration.h.T + calibration.translation
    poses = np.asarray(poses, float).reshape(-1, 4, 4)
    return np.einsum("kij,kj->ki", poses[:, :3, :3], Xm) + poses[:, :3, 3]


def tangent_basis(n) -> np.ndarray:
    """Two unit vectors (3, 2) orthogonal to ``n`` and to each other (the plane-tilt directions)."""
    from planecal.geometry import cross

    n = np.asarray(n, float) / np.linalg.norm(n)
    a = np.eye(3)[int(np.argmin(np.abs(n)))]
    e1 = cross(n, a)
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e1, cross(n, e1)])
