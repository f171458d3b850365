"""Unknown-plane frames from a PLUS recording: pose selection, drops with reasons, line detection."""

from __future__ import annotations

import logging
import re

import numpy as np

from planecal.errors import DatasetError
from planecal.unknown_plane.model import PoseFrame

log = logging.getLogger(__name__)

DEFAULT_TRANSFORM = "ProbeToReference"
_NAME = re.compile(r"^(\w+?)To(\w+)$")


def select_transform(seq, name: str = DEFAULT_TRANSFORM):
    """The per-frame ``name`` poses of a :class:`planecal.io.plus.PlusSequence`.

    ``name`` is used when the file has it; otherwise ``AToB`` is composed as
    ``inv(BToC) @ AToC`` from two transforms to a common frame ``C`` (the usual PLUS layout
    has ``ProbeToTracker`` and ``ReferenceToTracker``: ``ProbeToReference =
    inv(ReferenceToTracker) @ ProbeToTracker``).

    Returns
    -------
    poses : ndarray (F, 4, 4)
    valid : ndarray (F,), bool
    reasons : dict of frame index -> reason
    description : str
        Which transform was used, e.g. ``"ProbeToReference (in the file)"``.

    Raises
    ------
    DatasetError
        If ``name`` is neither in the file nor composable from it.
    """
    if name in seq.transforms:
        reasons = {i: f"{name} {r}" for i, r in seq.dropped(name)}
        return seq.transforms[name], seq.valid[name], reasons, f"{name} (in the file)"
    m = _NAME.match(name)
    if m:
        a, b = m.groups()
        for key in sorted(seq.transforms):
            mk = _NAME.match(key)
            if not mk or mk.group(1) != a:
                continue
            c = mk.group(2)
            other = f"{b}To{c}"
            if other in seq.transforms:
                A, B = seq.transforms[key], seq.transforms[other]
                with np.errstate(invalid="ignore"):
                    poses = np.einsum("fij,fjk->fik", np.linalg.inv(np.where(np.isfinite(B), B, np.eye(4))), A)
                valid = seq.valid[key] & seq.valid[other]
                reasons = {}
                for i, r in seq.dropped(key):
                    reasons[i] = f"{key} {r}"
                for i, r in seq.dropped(other):
                    reasons[i] = (reasons[i] + "; " if i in reasons else "") + f"{other} {r}"
                poses[~valid] = np.nan
                return poses, valid, reasons, f"{name} = inv({other}) @ {key} (composed)"
    raise DatasetError(
        f"{seq.path}: no transform {name!r} in the file and none to compose it from "
        f"(available: {', '.join(sorted(seq.transforms)) or 'none'}); pass --transform with one of them")


def frames_from_plus(seq, transform: str = DEFAULT_TRANSFORM, *, segmentation: dict | None = None, progress=None):
    """PoseFrames (plane unknown) of every usable frame of a PLUS recording.

    Frames with an invalid pose or image status are dropped with the reason; every other
    frame is segmented with :func:`planecal.segmentation.detect_segments` (a frame without a
    candidate is kept: the calibration reports it as "no line found").

    Returns
    -------
    frames : list of PoseFrame
    dropped : list of (frame index, reason)
    description : str
        The transform used (see :func:`select_transform`).
    """
    from planecal.segmentation import SegmentationParams, detect_segments

    poses, valid, reasons, desc = select_transform(seq, transform)
    if seq.images.size == 0 or seq.images.shape[1] == 0:
        raise DatasetError(f"{seq.path}: the file has no images (a tracker-only buffer?): nothing to calibrate from")
    params = SegmentationParams(**(segmentation or {}))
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
