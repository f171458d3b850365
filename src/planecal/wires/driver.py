"""Wire detection on every validation frame of a dataset (a pipeline step)."""

from __future__ import annotations

import logging

import numpy as np

from planecal.dataset.frames import frame_count, ultrasound_frames, ultrasound_mask
from planecal.dataset.model import Dataset
from planecal.pipeline.jobs import Progress

log = logging.getLogger(__name__)


def detect_wires_dataset(ds: Dataset) -> dict:
    """Wire blobs on every validation frame, assigned to the phantom's wires by pattern.

    Returns
    -------
    dict
        ``{"format_version": 1, "phantom": name, "frames": {str(frame id): {"blobs": [[u, v,
        strength, sigma]...], "matches": [{"wire": id, "uv": [u, v]}...], "dropped": [[blob
        index, reason]...]}}}``; no frames when the dataset has no validation.
    """
    from planecal.wires import detect_blobs, register_wires

    out = {"format_version": 1, "phantom": None, "frames": {}}
    if ds.validation is None:
        return out
    wires = ds.phantoms[ds.validation.phantom].wires
    out["phantom"] = ds.validation.phantom
    mask = ultrasound_mask(ds)
    spacing = np.asarray(ds.ultrasound.nominal_spacing_mm, float)
    prog = Progress(frame_count(ds, "validation"), f"wires {ds.name}")
    for fid, img in ultrasound_frames(ds, "validation"):
        blobs = detect_blobs(img, mask)
        reg = register_wires(blobs, wires, spacing)
        out["frames"][str(fid)] = {
            "blobs": np.column_stack([blobs.uv, blobs.strength, blobs.sigma]).round(4).tolist(),
            "matches": [{"wire": str(w), "uv": np.round(uv, 4).tolist()} for w, uv in reg.matches],
            "dropped": [[int(i), str(r)] for i, r in reg.dropped],
        }
        prog()
    n = [len(f["matches"]) for f in out["frames"].values()]
    log.info("%s: %d validation frames, %d wire points matched", ds.name, len(n), sum(n))
    return out
