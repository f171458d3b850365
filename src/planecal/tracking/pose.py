"""Pose of a planar checkerboard from its detected corners."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.geometry import make_transform

__all__ = ["Pose", "estimate_pose", "reprojection_residuals"]

_LM_CRITERIA = (3, 100, 1e-12)  # cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS


@dataclass(frozen=True)
class Pose:
    """A board pose seen by the camera.

    Attributes
    ----------
    camera_from_marker : ndarray, shape (4, 4)
        Maps board (marker-frame) coordinates, mm, to camera coordinates, mm.
    rms_px : float
        Root mean square over the corners of the reprojection distance, px.
    n_points : int
        Number of corners used.
    """

    camera_from_marker: np.ndarray
    rms_px: float
    n_points: int


def _k_dist(intrinsics) -> tuple[np.ndarray, np.ndarray]:
    K = np.asarray(intrinsics.matrix, dtype=np.float64)
    d = intrinsics.distortion
    d = np.zeros(5) if d is None else np.asarray(d, dtype=np.float64).ravel()
    return K, d


def reprojection_residuals(camera_from_marker, object_points, corners, intrinsics) -> np.ndarray:
    """Image residuals ``projected - observed``, shape (N, 2), px.

    Parameters
    ----------
    camera_from_marker : ndarray, shape (4, 4)
    object_points : ndarray, shape (N, 3)
        Marker-frame points, mm.
    corners : ndarray, shape (N, 2)
        Observed (u, v), px.
    intrinsics : object with ``matrix`` (3, 3) and ``distortion`` (k,) or None
    """
    import cv2

    K, d = _k_dist(intrinsics)
    T = np.asarray(camera_from_marker, dtype=np.float64)
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    proj, _ = cv2.projectPoints(np.asarray(object_points, np.float64), rvec, T[:3, 3].copy(), K, d)
    return proj.reshape(-1, 2) - np.asarray(corners, dtype=float).reshape(-1, 2)


def estimate_pose(corners, board, intrinsics) -> Pose:
    """Board pose from its canonical-order corners.

    IPPE (the planar-target PnP, both of its solutions tried) initialises a Levenberg-Marquardt
    refinement of the reprojection error (``cv2.solvePnPRefineLM``).

    Parameters
    ----------
    corners : ndarray, shape (rows*columns, 2)
        Corners (u, v), px, as returned by :func:`~planecal.tracking.detect_board`.
    board : Board
        Gives the object points ``board.object_points()``, (rows*columns, 3), mm.
    intrinsics : Intrinsics or object with ``matrix`` (3, 3) and ``distortion`` (k,)

    Returns
    -------
    Pose
        ``camera_from_marker`` (4, 4), reprojection ``rms_px``, ``n_points``.

    Raises
    ------
    ValueError
        If the number of corners does not match the board or the PnP fails.
    """
    import cv2

    obj = np.asarray(board.object_points(), dtype=np.float64)
    img = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    if img.shape[0] != obj.shape[0]:
        raise ValueError(f"estimate_pose: {img.shape[0]} corners for a board of {obj.shape[0]}")
    if not np.all(np.isfinite(img)):
        raise ValueError("estimate_pose: non-finite corners")
    K, d = _k_dist(intrinsics)
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, K, d, flags=cv2.SOLVEPNP_IPPE)
    if n < 1:
        raise ValueError("estimate_pose: IPPE found no pose")
    best = None
    for rvec, tvec in zip(rvecs, tvecs):
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, d, rvec.copy(), tvec.copy(), _LM_CRITERIA)
        R, _ = cv2.Rodrigues(rvec)
        T = make_transform(R, tvec.ravel())
        r = reprojection_residuals(T, obj, img, intrinsics)
        rms = float(np.sqrt(np.mean(np.sum(r**2, axis=1))))
        if T[2, 3] > 0 and (best is None or rms < best.rms_px):
            best = Pose(T, rms, int(obj.shape[0]))
    if best is None:
        raise ValueError("estimate_pose: no pose with the board in front of the camera")
    return best
