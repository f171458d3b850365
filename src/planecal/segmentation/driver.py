"""Dataset-level steps of the pipeline that are not tracking: line segmentation of the
calibration frames and wire detection on the validation frames. Each returns a JSON-ready
dict; the Snakemake scripts and ``planecal calibrate`` call these."""

from __future__ import annotations

import logging

import numpy as np

from planecal.dataset.frames import frame_count, ultrasound_frames, ultrasound_mask
from planecal.dataset.model import Dataset
from planecal.pipeline.jobs import Progress

log = logging.getLogger(__name__)


def candidate_records(cands) -> list[dict]:
    """The JSON-ready records of a frame's candidates, as the segment stage writes them
    (end points and echo points rounded to 1e-4 px): ``segment``, ``line``, ``score``,
    ``rms_px``, ``contrast``, ``points``. ``planecal live`` builds its measurements from these,
    so that a recording it saved calibrates offline to the same result."""
    return [
        {
            "segment": np.round(c.segment, 4).tolist(),
            "line": c.line.tolist(),
            "score": float(c.score),
            "rms_px": float(c.rms_px),
            "contrast": float(c.contrast),
            "points": np.round(c.points, 4).tolist(),
        }
        for c in cands
    ]


def segment_dataset(ds: Dataset, params: dict | None = None) -> dict:
    """Candidate segments on every frame of every calibration sequence.

    Returns
    -------
    dict
        ``{"format_version": 1, "params": {...}, "sequences": {name: {str(frame id):
        [{"segment", "line", "score", "points", "rms_px", "contrast"}...]}}}``, best first.
    """
    from dataclasses import asdict

    from planecal.segmentation import SegmentationOptions, detect_segments

    p = SegmentationOptions.from_config(params)
    mask = ultrasound_mask(ds)
    out = {"format_version": 1, "params": asdict(p), "sequences": {}}
    for name in ds.sequences:
        prog = Progress(frame_count(ds, name), f"segment {ds.name}/{name}")
        frames = {}
        for fid, img in ultrasound_frames(ds, name):
            frames[str(fid)] = candidate_records(detect_segments(img, mask, params=p))
            prog()
        n = [len(v) for v in frames.values()]
        log.info("%s/%s: %d frames, %d candidates (%.2f per frame), %d frames without any",
                 ds.name, name, len(n), sum(n), np.mean(n) if n else 0, sum(k == 0 for k in n))
        out["sequences"][name] = frames
    return out
