"""The ultrasound images of a dataset's sequences, wherever they are stored."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from planecal.dataset.model import Dataset
from planecal.errors import DatasetError
from planecal.io.images import read_image


def ultrasound_mask(ds: Dataset) -> np.ndarray | None:
    """The dataset's fan mask (H, W) bool, or None if it has none."""
    if ds.ultrasound.mask is None:
        return None
    return read_image(ds.ultrasound.mask, expected_size=tuple(ds.ultrasound.image_size), what="ultrasound.mask") > 0


def ultrasound_frames(ds: Dataset, sequence: str) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(frame id, image (H, W) uint8)`` for a calibration sequence or ``"validation"``.

    Image files are read one at a time; a PLUS source is read once and its frames (all, or
    the listed indices) are yielded with their index in the file as id. A frame the loader
    found unusable (:attr:`Frame.problem`) is skipped: the tracking stage drops it with its
    reason. A missing or corrupt image raises :class:`~planecal.errors.DatasetError` naming the file and the frame.
    """
    size = tuple(ds.ultrasound.image_size)
    if sequence == "validation":
        if ds.validation is None:
            return
        frames, plus = ds.validation.frames, None
    else:
        if sequence not in ds.sequences:
            raise DatasetError(f"{ds.file}: no sequence {sequence!r} (have: {', '.join(ds.sequences)})")
        seq = ds.sequences[sequence]
        frames, plus = seq.frames, seq.plus
    if plus is not None:
        from planecal.io.plus import read_sequence

        rec = read_sequence(plus.file)
        idx = range(len(rec.images)) if plus.frames == "all" else plus.frames
        for i in idx:
            if not 0 <= i < len(rec.images):
                raise DatasetError(f"{plus.file}: sequence {sequence}: frame index {i} out of range 0..{len(rec.images) - 1}")
            yield int(i), rec.images[i]
        return
    for f in frames:
        if f.problem:  # dropped by the tracking stage, with this reason
            continue
        yield f.id, read_image(f.ultrasound, expected_size=size, what=f"sequence {sequence} frame {f.id} ultrasound image")


def frame_count(ds, name: str) -> int:
    """Frames of sequence ``name`` (or ``"validation"``) that :func:`ultrasound_frames` yields:
    those listed in ``dataset.yaml`` without a loader problem, or
    for a PLUS source its listed indices or the frame count its header states (0 when the
    header does not say; used for progress totals only)."""
    if name == "validation":
        return sum(not f.problem for f in ds.validation.frames) if ds.validation else 0
    seq = ds.sequences[name]
    if seq.plus is None:
        return sum(not f.problem for f in seq.frames)  # as ultrasound_frames yields them
    return len(seq.plus.frames) if seq.plus.frames != "all" else plus_header_frame_count(seq.plus.file)


def plus_header_frame_count(path, max_header_bytes: int = 1 << 24) -> int:
    """The frame count a PLUS file's header states (MetaImage ``DimSize``, NRRD ``sizes``: the
    last number), read without the pixel block; 0 when it cannot tell."""
    try:
        with open(path, "rb") as fh:
            nrrd = fh.read(4) == b"NRRD"
            fh.seek(0)
            read = 0
            for line in fh:
                read += len(line)
                text = line.decode("utf-8", "replace").strip()
                key = text.split(":" if nrrd else "=", 1)[0].strip().lower()
                if (nrrd and key == "sizes") or (not nrrd and key == "dimsize"):
                    dims = text.split(":" if nrrd else "=", 1)[1].split()
                    return int(dims[-1]) if len(dims) >= 3 else 1
                if (nrrd and not text) or key == "elementdatafile" or read > max_header_bytes:
                    return 0
    except (OSError, ValueError):
        return 0
    return 0
