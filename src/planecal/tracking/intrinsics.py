"""Camera intrinsics from checkerboard images (``cv2.calibrateCamera``)."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planecal.errors import DatasetError, InsufficientMeasurementsError
from planecal.tracking.board import find_board

__all__ = ["Intrinsics", "calibrate_intrinsics"]

log = logging.getLogger("planecal.tracking")

# A view whose own reprojection RMS is above both of these is dropped and the camera
# recalibrated without it: a mis-detected or motion-blurred view pulls every parameter.
_VIEW_RMS_FLOOR_PX = 1.0
_VIEW_RMS_FACTOR = 4.0


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole + OpenCV distortion model of the stationary camera.

    Attributes
    ----------
    matrix : ndarray, shape (3, 3)
        ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, px.
    distortion : ndarray, shape (k,)
        OpenCV coefficients ``(k1, k2, p1, p2[, k3, ...])``.
    rms_px : float or None
        Reprojection RMS over all corners of the used views (None for given intrinsics).
    used : list of int
        Indices of the images used.
    dropped : list of (int, str)
        Indices of the images not used and why.
    image_size : (int, int) or None
        (width, height), px.
    std : ndarray, shape (4,), or None
        Standard deviations of (fx, fy, cx, cy) from ``calibrateCameraExtended``, px.
    """

    matrix: np.ndarray
    distortion: np.ndarray
    rms_px: float | None = None
    used: list = field(default_factory=list)
    dropped: list = field(default_factory=list)
    image_size: tuple | None = None
    std: np.ndarray | None = None

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {
            "matrix": np.asarray(self.matrix).tolist(),
            "distortion": np.asarray(self.distortion).ravel().tolist(),
            "rms_px": self.rms_px,
            "used": [int(i) for i in self.used],
            "dropped": [[int(i), str(r)] for i, r in self.dropped],
            "image_size": None if self.image_size is None else [int(x) for x in self.image_size],
            "std": None if self.std is None else np.asarray(self.std).tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Intrinsics:
        """Inverse of :meth:`to_dict`."""
        return cls(
            matrix=np.asarray(d["matrix"], dtype=float),
            distortion=np.asarray(d["distortion"], dtype=float),
            rms_px=d.get("rms_px"),
            used=list(d.get("used", [])),
            dropped=[(int(i), str(r)) for i, r in d.get("dropped", [])],
            image_size=None if d.get("image_size") is None else tuple(d["image_size"]),
            std=None if d.get("std") is None else np.asarray(d["std"], dtype=float),
        )


def _load(item, k: int, expected_size):
    """An image from an array or a path; (image, reason) with reason '' on success."""
    if isinstance(item, (str, Path)):
        from planecal.io.images import read_image

        try:
            return read_image(item, expected_size=expected_size, what=f"calibration image {k}"), ""
        except DatasetError as exc:
            return None, str(exc)
    img = np.asarray(item)
    if expected_size is not None and img.shape[:2] != (expected_size[1], expected_size[0]):
        return None, f"expected {expected_size[0]}x{expected_size[1]} px, got {img.shape[1]}x{img.shape[0]}"
    return img, ""


def calibrate_intrinsics(images, board, *, image_size=None, flags: int = 0, progress=None, workers: int = 1) -> Intrinsics:
    """Calibrate the camera from images of a checkerboard at varied poses.

    Parameters
    ----------
    images : sequence of ndarray (H, W) or of paths
        15-25 views recommended, at least 3 usable.
    board : Board
        The calibration board (``rows``, ``columns``, ``square_mm``).
    image_size : (width, height), optional
        Default: the size of the first readable image; images of another size are dropped.
    flags : int
        ``cv2.calibrateCamera`` flags (default 0: k1, k2, p1, p2, k3 and a free aspect ratio).
    progress : callable(done, total, message), optional
        Called after each image.
    workers : int
        Threads for the board detection (OpenCV releases the GIL).

    Returns
    -------
    Intrinsics
        With ``used`` and ``dropped`` (index, reason) per image. Views whose own reprojection
        RMS exceeds ``max(1 px, 4 x median)`` are dropped and the camera recalibrated.

    Raises
    ------
    InsufficientMeasurementsError
        If fewer than 3 images show the board.
    """
    import cv2

    images = list(images)
    obj = np.asarray(board.object_points(), dtype=np.float32)
    size = None if image_size is None else (int(image_size[0]), int(image_size[1]))
    if size is None:
        for k, item in enumerate(images):
            img, _ = _load(item, k, None)
            if img is not None:
                size = (int(img.shape[1]), int(img.shape[0]))
                break

    def one(k):
        img, reason = _load(images[k], k, size)
        if img is None:
            return None, reason
        return find_board(img, board)

    views: list[tuple[int, np.ndarray]] = []
    dropped: list[tuple[int, str]] = []
    if workers > 1:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=workers) as pool:
            outs = list(pool.map(one, range(len(images))))
    else:
        outs = [one(k) for k in range(len(images))]
    for k, (corners, reason) in enumerate(outs):
        if corners is not None:
            views.append((k, corners))
        else:
            dropped.append((k, reason))
            log.debug("intrinsics: image %d dropped: %s", k, reason)
        if progress is not None:
            progress(k + 1, len(images), "intrinsics: detecting the board")
    if len(views) < 3:
        why = "; ".join(f"#{k}: {r}" for k, r in dropped[:5])
        raise InsufficientMeasurementsError(
            f"camera calibration: the board {board.rows}x{board.columns} was found in {len(views)} of "
            f"{len(images)} images, need >= 3 ({why})"
        )

    def run(vs):
        op = [obj] * len(vs)
        ip = [c.astype(np.float32).reshape(-1, 1, 2) for _, c in vs]
        out = cv2.calibrateCameraExtended(op, ip, size, None, None, flags=flags)
        rms, K, dist, _, _, std_in, _, per_view = out
        return float(rms), K, dist.ravel(), std_in.ravel()[:4], np.asarray(per_view).ravel()

    rms, K, dist, std, per_view = run(views)
    limit = max(_VIEW_RMS_FLOOR_PX, _VIEW_RMS_FACTOR * float(np.median(per_view)))
    bad = per_view > limit
    if bad.any() and (~bad).sum() >= 3:
        for (k, _), e in zip(views, per_view):
            if e > limit:
                dropped.append((k, f"view reprojection RMS {e:.2f} px > {limit:.2f} px"))
        views = [v for v, b in zip(views, bad) if not b]
        rms, K, dist, std, per_view = run(views)
    dropped.sort()
    log.info("intrinsics: %d views, RMS %.3f px, fx %.1f fy %.1f cx %.1f cy %.1f",
             len(views), rms, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    return Intrinsics(K, dist, rms, [k for k, _ in views], dropped, size, std)
