"""Timing and detection of the plane-echo detector (section ``segmentation`` of ``python -m planecal.bench``).

CPU milliseconds per frame of :func:`planecal.segmentation.detect_segments` (default options, no
mask, as ``planecal calibrate RECORDING.mha`` runs it) on the held-out simulated freehand sweep
(640 x 480, :mod:`planecal.bench.unknown_plane`) and on the vendored PLUS recordings, and the
detection on PLUS's own baseline: the frames of the water-tank video buffer whose first
candidate lies within 5 px and 3 degrees of the line of PLUS's ``LineSegmentationResultsBaseline.xml``
(PlusLibData's test data: its ``vtkLineSegmentationAlgoTest``; the distance is that of the
baseline's line origin to the candidate's line, the angle between the two directions).
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np

#: PLUS's baseline of its line segmentation on the water-tank video buffer (vendored test data).
PLUS_BASELINE = Path("tests/data/plus/LineSegmentationResultsBaseline.xml")
WATER_TANK = Path("data/plus-water-tank/WaterTankBottomTranslationVideoBuffer.igs.mha")
SINGLE_WALL = Path("data/plus-single-wall/SingleWallCalibrationTest.mha")

_FRAME = re.compile(r'<Frame Index="(\d+)" SegmentationStatus="(\w+)" LineOriginPointPx="([^"]+)" '
                    r'LineDirectionVectorPx="([^"]+)"')


def read_plus_baseline(path) -> dict:
    """``{frame index: (origin (2,), unit direction (2,))}`` of the frames PLUS segmented (status OK)."""
    out = {}
    for idx, status, origin, direction in _FRAME.findall(Path(path).read_text()):
        if status == "OK":
            d = np.array(direction.split(), float)
            out[int(idx)] = (np.array(origin.split(), float), d / np.linalg.norm(d))
    return out


def agrees_with_plus(candidate, origin, direction, *, max_px: float = 5.0, max_deg: float = 3.0) -> bool:
    """Whether a candidate's line passes within ``max_px`` of PLUS's line origin and runs within
    ``max_deg`` of its direction."""
    a, b, c = candidate.line
    dist = abs(a * origin[0] + b * origin[1] + c)
    cosang = abs(-b * direction[0] + a * direction[1])
    return bool(dist <= max_px and np.degrees(np.arccos(min(1.0, cosang))) <= max_deg)


def time_detection(images) -> tuple[np.ndarray, list]:
    """CPU seconds (N,) and candidates of :func:`detect_segments` on each image (N, H, W)."""
    from planecal.segmentation import detect_segments

    detect_segments(images[0])  # nothing loaded inside the timed frames
    times, cands = [], []
    for img in images:
        t0 = time.process_time()
        cands.append(detect_segments(img))
        times.append(time.process_time() - t0)
    return np.array(times), cands


def plus_baseline_agreement(cands, baseline: dict) -> tuple[int, int, list]:
    """``(first candidate agrees, some candidate agrees, frames whose first does not)`` over the
    baseline's frames (``cands`` indexed by frame)."""
    first, any_, missed = 0, 0, []
    for i, (o, d) in sorted(baseline.items()):
        ok = [agrees_with_plus(c, o, d) for c in cands[i]]
        first += bool(ok and ok[0])
        any_ += any(ok)
        if not (ok and ok[0]):
            missed.append(i)
    return first, any_, missed


def print_segmentation(a) -> None:
    from planecal.bench.unknown_plane import held_out_sweep
    from planecal.io.plus import read_sequence

    rows = []
    sweep = held_out_sweep(a.sweep_cache, a.sweep_seed)
    for name, path in ((f"held-out freehand sweep (seed {a.sweep_seed})", sweep.plain), ("PLUS water tank", WATER_TANK),
                       ("PLUS single wall", SINGLE_WALL)):
        if not Path(path).exists():
            print(f"{name}: {path} not found (run from the repository's root)")
            continue
        seq = read_sequence(path)
        t, cands = time_detection(seq.images)
        rows.append((name, seq, t, cands))
        print(f"{name}: {len(t)} frames of {seq.images.shape[2]} x {seq.images.shape[1]} px: median {1e3 * np.median(t):.1f} "
              f"ms CPU per frame, mean {1e3 * t.mean():.1f}, p90 {1e3 * np.percentile(t, 90):.1f}; "
              f"{np.mean([len(c) for c in cands]):.2f} candidates per frame")
        if name == "PLUS water tank" and PLUS_BASELINE.exists():
            base = read_plus_baseline(PLUS_BASELINE)
            first, any_, missed = plus_baseline_agreement(cands, base)
            print(f"  against PLUS's LineSegmentationResultsBaseline.xml (5 px / 3 deg): first candidate {first} of "
                  f"{len(base)} frames, some candidate {any_}; first candidate off in frames {missed}")
