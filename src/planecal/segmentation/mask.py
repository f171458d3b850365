"""The imaged region (fan) of a B-mode frame."""

from __future__ import annotations

import numpy as np


def estimate_fan_mask(image: np.ndarray, *, threshold: int = 0, min_fraction: float = 0.2) -> np.ndarray:
    """Estimate the fan (imaged region) of a B-mode frame from its non-black pixels.

    The fan is taken as the convex hull of the pixels brighter than ``threshold`` (isolated
    specks of fewer than ~0.005 % of the image are ignored). A hull never leaves out a
    bright structure, whatever lies between them: anechoic water above the plane, or a black
    acoustic shadow below it, stay inside. If the hull covers less than ``min_fraction`` of the
    image (e.g. an anechoic tank where only the echo is visible), the fan is taken to be the
    whole image.

    Parameters
    ----------
    image : ndarray, shape (H, W), uint8
    threshold : int
        Grey level above which a pixel counts as imaged.
    min_fraction : float
        Smallest plausible fan area, as a fraction of the image.

    Returns
    -------
    ndarray, shape (H, W), bool
    """
    import cv2

    img = np.asarray(image)
    H, W = img.shape
    lit = (img > threshold).astype(np.uint8)
    # Grana's block-based labelling: the components (and labels) of the default algorithm, in half the time
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(lit, 8, cv2.CV_32S, cv2.CCL_GRANA)
    if n <= 1:
        return np.ones((H, W), dtype=bool)
    min_area = max(4, int(5e-5 * H * W))
    big = np.nonzero(stats[1:, cv2.CC_STAT_AREA] >= min_area)[0] + 1
    if big.size == 0:
        return np.ones((H, W), dtype=bool)
    lut = np.zeros(n, np.uint8)
    lut[big] = 1
    keep = lut[labels]  # np.isin(labels, big), as a lookup
    contours, _ = cv2.findContours(keep, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    hull = cv2.convexHull(np.concatenate(contours, axis=0))
    fan = np.zeros((H, W), np.uint8)
    cv2.fillConvexPoly(fan, hull, 1)
    fan = fan.astype(bool) | (keep > 0)
    if fan.mean() < min_fraction:
        return np.ones((H, W), dtype=bool)
    return fan


def as_mask(mask, shape) -> np.ndarray:
    """Validate a user fan mask: (H, W) bool/uint8, nonzero inside -> bool (H, W)."""
    m = np.asarray(mask)
    if m.shape != tuple(shape):
        raise ValueError(f"mask has shape {m.shape}, expected the image's {tuple(shape)}")
    return m != 0
