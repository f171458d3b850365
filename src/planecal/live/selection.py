"""Which streamed frames add information: near-duplicates of a kept frame are dropped.

A probe held still streams the same pose again and again; those frames repeat a constraint the
calibration already has (and would let a static stretch outweigh the rest of the motion). A
frame is a near-duplicate when the image moved less than ``min_motion_mm`` from some kept frame:
measured at the four corners of the image mapped to the reference frame by the current
calibration estimate when there is one, else bounded by ``|dt| + lever_mm * |dtheta|`` for
points within ``lever_mm`` of the marker (an image is typically 100-200 mm from its marker).
"""

from __future__ import annotations

import numpy as np

from planecal.live.defaults import LEVER_MM, MIN_MOTION_MM

__all__ = ["FrameSelector", "MIN_MOTION_MM", "LEVER_MM"]


class FrameSelector:
    """Remembers the kept poses and tells whether a new one adds information."""

    def __init__(self, min_motion_mm: float = MIN_MOTION_MM, lever_mm: float = LEVER_MM):
        self.min_motion_mm = float(min_motion_mm)
        self.lever_mm = float(lever_mm)
        self.poses: list[np.ndarray] = []

    def duplicate_of(self, pose, calibration=None, image_size=None) -> tuple[int, float] | None:
        """``(kept index, motion mm)`` of the nearest kept frame when it is within the minimum
        motion, else None."""
        if not self.poses or self.min_motion_mm <= 0:
            return None
        P = np.asarray(self.poses)
        T = np.asarray(pose, float)
        if calibration is not None and image_size is not None:
            w, h = image_size
            corners = calibration.image_to_marker(np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], float))
            X = corners @ T[:3, :3].T + T[:3, 3]
            Xk = np.einsum("kij,cj->kci", P[:, :3, :3], corners) + P[:, None, :3, 3]
            d = np.linalg.norm(Xk - X[None], axis=2).max(axis=1)
        else:
            from scipy.spatial.transform import Rotation

            dR = Rotation.from_matrix(np.einsum("kji,jl->kil", P[:, :3, :3], T[:3, :3]))
            d = np.linalg.norm(P[:, :3, 3] - T[:3, 3], axis=1) + self.lever_mm * dR.magnitude()
        k = int(np.argmin(d))
        return (k, float(d[k])) if d[k] < self.min_motion_mm else None

    def keep(self, pose) -> None:
        self.poses.append(np.asarray(pose, float))
