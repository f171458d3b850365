"""Unknown-plane frames from a PLUS recording: drops with reasons, line detection.

The poses come from :func:`planecal.io.plus_transforms.resolve_transform` (stored or composed).
"""

from __future__ import annotations

import logging

import numpy as np

from planecal.errors import DatasetError
from planecal.io.plus_transforms import resolve_transform
from planecal.unknown_plane.model import PoseFrame

log = logging.getLogger(__name__)


def frames_from_plus(seq, transform: str | None = None, *, segmentation: dict | None = None, progress=None):
    """PoseFrames (plane unknown) of every usable frame of a PLUS recording.

    ``transform`` names the probe pose (default ``ProbeToReference``, composed from
    ``ProbeToTracker`` and ``ReferenceToTracker`` when only those are recorded).
    Frames with an invalid pose or image status are dropped with the reason; every other
    frame is segmented with :func:`planecal.segmentation.detect_segments` (a frame without a
    candidate is kept: the calibration reports it as "no line found").

    Returns
    -------
    frames : list of PoseFrame
    dropped : list of (frame index, reason)
    description : str
        The transform used, e.g. ``"ProbeToReference"`` or
        ``"inv(ReferenceToTracker) @ ProbeToTracker"`` (see
        :func:`planecal.io.plus_transforms.resolve_transform`).
    """
    from planecal.segmentation import SegmentationOptions, detect_segments

    poses, valid, desc, reasons = resolve_transform(seq, transform)
    if seq.images.size == 0 or seq.images.shape[1] == 0:
        raise DatasetError(f"{seq.path}: the file has no images (a tracker-only buffer?): nothing to calibrate from")
    params = SegmentationOptions.from_config(segmentation)
    frames, dropped = [], []
    for i in range(seq.n_frames):
        if not valid[i]:
            dropped.append((i, f"INVALID transform: {reasons.get(i, 'invalid')}"))
        elif not seq.image_valid[i]:
            dropped.append((i, "INVALID image status"))
        else:
            cands = detect_segments(seq.images[i], None, params=params)
            frames.append(PoseFrame(i, np.asarray(poses[i], float),
                                    np.asarray([c.segment for c in cands], float).reshape(-1, 2, 2),
                                    [np.asarray(c.points, float) for c in cands]))
        if progress is not None:
            progress()
    if not frames:
        raise DatasetError(f"{seq.path}: no frame has a valid {desc} and image (first: {dropped[0][1]})")
    return frames, dropped, desc
