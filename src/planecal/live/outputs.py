"""What ``planecal live --out DIR`` writes, all atomically:

- ``DIR/recording.igs.mha``: the kept frames as a PLUS sequence file (images, the pose each was
  paired with under the transform's name, the image time stamps);
- ``DIR/dataset.yaml``: a drop-in dataset of that recording (``tracking: tracker``, the plane
  ``pose: unknown``, or the known phantom with its pose, planes, ultrasound spec and fan mask),
  so that ``planecal calibrate DIR`` and the pipeline take it as they take any dataset;
- ``DIR/calibration.json`` and ``DIR/calibration_plus.xml`` (and what else
  :func:`planecal.io.calibration_document.write_calibration` writes): the calibration of the kept
  frames, as ``planecal calibrate`` writes it (only when the frames determine one);
- ``DIR/live.json``: the session: frames received, kept and dropped (with reasons), per-frame
  latency, every recalibration with its determinacy and advice, why it stopped.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np

from planecal.io.atomic import atomic_path, write_json, write_text

__all__ = ["write_recording", "write_dataset", "write_live_calibration", "RECORDING", "CALIBRATION"]

RECORDING = "recording.igs.mha"
CALIBRATION = "calibration.json"


def dataset_name(out_dir) -> str:
    """A plain dataset name from the output folder's name."""
    name = re.sub(r"[^A-Za-z0-9._-]", "_", Path(out_dir).resolve().name).strip(".") or "live"
    return name


def write_recording(path, records, transform: str) -> Path:
    """The kept frames (FrameRecord list, with images) as a PLUS sequence file."""
    from planecal.io.plus import write_sequence

    images = np.stack([r.image for r in records])
    poses = np.stack([r.pose for r in records])
    ts = np.asarray([r.timestamp for r in records], float)
    with atomic_path(path, suffix=".igs.mha") as tmp:
        write_sequence(tmp, images, {transform: poses}, timestamps=ts)
    return Path(path)


def write_dataset(out_dir, mode, *, transform: str, description: str, final=None) -> Path:
    """``DIR/dataset.yaml`` for the recording (and the known phantom's fan mask beside it)."""
    import yaml

    out = Path(out_dir)
    name = dataset_name(out)
    if mode.plane_unknown:
        nominal = mode.nominal_spacing_mm
        if nominal is None:
            # the loader needs a nominal spacing; it feeds the scale plausibility check only, which
            # the live calibration had nothing to check against: record the estimated scales (a
            # ratio of 1, no warning), so that the offline calibration reaches the same verdict
            scale = final.calibration.scale if final is not None and final.calibration is not None else (1.0, 1.0)
            nominal = [float(x) for x in scale]
        w, h = (int(x) for x in mode.image_size)
        doc = {"format_version": 1, "name": name, "description": description, "tracking": "tracker",
               "ultrasound": {"image_size": [w, h], "nominal_spacing_mm": [float(x) for x in nominal],
                              "depth_mm": round(float(nominal[1]) * (h - 1), 3)},
               "speed_of_sound_m_s": {"scanner": 1540, "calibration_medium": 1540},
               "phantoms": {"plane": {"pose": "unknown"}},
               "sequences": {"live": {"phantom": "plane", "plus": {"file": RECORDING, "transform": transform,
                                                                    "frames": "all"}}}}
    else:
        ds = mode.dataset
        raw = ds.raw
        ph = dict(raw["phantoms"][mode.phantom_name])
        ph = {k: v for k, v in ph.items() if k in ("pose", "planes")}
        us = dict(raw["ultrasound"])
        if ds.ultrasound.mask is not None:
            mask_name = "us_mask" + Path(ds.ultrasound.mask).suffix
            with atomic_path(out / mask_name) as tmp:
                shutil.copyfile(ds.ultrasound.mask, tmp)
            us["mask"] = mask_name
        doc = {"format_version": 1, "name": name, "description": description, "tracking": "tracker",
               "ultrasound": us, "speed_of_sound_m_s": dict(raw["speed_of_sound_m_s"]),
               "phantoms": {mode.phantom_name: ph},
               "sequences": {mode.sequence: {"phantom": mode.phantom_name,
                                             "plus": {"file": RECORDING, "transform": transform, "frames": "all"}}}}
        doc["speed_of_sound_m_s"].pop("validation_medium", None)
    path = out / "dataset.yaml"
    write_text(path, "# Recorded by planecal live; format: docs/dataset_format.md\n"
               + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    return path


def write_live_calibration(out_dir, final, mode, *, transform: str, source: str) -> Path | None:
    """The calibration document (and its PLUS XML) of the final recalibration, or None when the
    frames did not determine a calibration."""
    from planecal.io.calibration_document import write_calibration

    if final is None or final.outcome is None:
        return None
    target = Path(out_dir) / CALIBRATION
    name = dataset_name(out_dir)
    if mode.plane_unknown:
        up = final.plane_outcome
        extra = up.extra()
        extra["frame_residuals"] = up.frame_residuals
        extra["source"] = {"file": RECORDING, "transform": transform, "frames": final.n_frames, "stream": source}
        write_calibration(target, up.outcome, dataset=name, sequence="live", kind="unknown_plane", extra=extra,
                          dropped=up.dropped)
    else:
        write_calibration(target, final.outcome, dataset=name, sequence=mode.sequence, kind="single_plane",
                          extra={"source": {"file": RECORDING, "transform": transform, "frames": final.n_frames,
                                            "stream": source}})
    return target


def write_session_log(out_dir, summary: dict) -> Path:
    path = Path(out_dir) / "live.json"
    write_json(path, summary)
    return path
