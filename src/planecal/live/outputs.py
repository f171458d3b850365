"""What ``planecal live --out DIR`` writes, all atomically, per segment of the stream (one
geometry of the images; see :mod:`planecal.live.client`): in ``DIR`` itself when the stream had
one segment, else in ``DIR/segment-1``, ``DIR/segment-2``, ... (:func:`segment_dir`), each:

- ``recording.igs.mha``: the kept frames as a PLUS sequence file (images, the pose each was
  paired with under the transform's name, the image time stamps);
- ``dataset.yaml``: a drop-in dataset of that recording (``tracking: tracker``, the plane
  ``pose: unknown``, or the known phantom with its pose, planes, ultrasound spec and fan mask),
  so that ``planecal calibrate DIR`` and the pipeline take it as they take any dataset;
- ``calibration.json`` and ``calibration_plus.xml`` (and what else
  :func:`planecal.io.calibration_document.write_calibration` writes): the calibration of the kept
  frames, as ``planecal calibrate`` writes it (only when the frames determine one);
and ``DIR/live.json``: the session: how it ended (``stop_reason``, :mod:`planecal.live.endings`,
and the exit status), malformed and ignored messages, and per segment the frames received, kept
and dropped (with reasons), the latency, every recalibration with its determinacy and advice, and
where its files are. Each file is written on its own: one that fails is named in ``live.json``'s
``write_errors`` and the others are still written.
"""

from __future__ import annotations

import logging
import re
import shutil
from pathlib import Path

import numpy as np

from planecal.io.atomic import atomic_path, write_json, write_text
from planecal.live.defaults import SCANNER_M_S, WATER_20C_M_S

log = logging.getLogger(__name__)

__all__ = ["write_recording", "write_dataset", "write_live_calibration", "write_all", "segment_dir", "RECORDING",
           "CALIBRATION", "WATER_20C_M_S"]

RECORDING = "recording.igs.mha"
CALIBRATION = "calibration.json"
#: The speed a scanner assumes (m/s), written as the dataset's ``speed_of_sound_m_s.scanner``.


def segment_dir(out_dir, index: int, n_segments: int) -> Path:
    """Where segment ``index`` (1, 2, ...) of ``n_segments`` is written."""
    return Path(out_dir) if n_segments == 1 else Path(out_dir) / f"segment-{index}"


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


#: The spacing recorded when neither a nominal spacing nor a calibration is there (mm/px), marked as such.
PLACEHOLDER_SPACING_MM = (1.0, 1.0)


def _estimated_nominal(mode, final, medium_m_s: float) -> list[float] | None:
    """The nominal spacing recorded when none was given (the loader needs one), or None when no
    calibration was reached either.

    It feeds the checks the live calibration had nothing to check against (the scale
    plausibility, the declared speed of sound): the spacing a scanner set for
    :data:`SCANNER_M_S` shows for the estimated scales in the medium: the lateral scale as
    estimated, the axial one ``x scanner / medium`` (the speed of sound scales depth only), so
    that neither fires and the offline calibration reaches the same verdict."""
    if final is None or final.calibration is None:
        return None
    ax, ay = (float(x) for x in final.calibration.scale)
    return [ax, ay * SCANNER_M_S / float(medium_m_s)]


def _medium(mode, calibration_speed_m_s) -> float:
    """The medium's speed of sound: as given, else water at 20 C (plane unknown) or the dataset's."""
    if calibration_speed_m_s is not None:
        return float(calibration_speed_m_s)
    if not mode.plane_unknown:
        return float(mode.dataset.speed_of_sound.calibration_medium)
    return WATER_20C_M_S


def write_dataset(out_dir, mode, *, transform: str, description: str, final=None,
                  calibration_speed_m_s: float | None = None) -> Path:
    """``DIR/dataset.yaml`` for the recording (and the known phantom's fan mask beside it).

    ``calibration_speed_m_s``: the medium scanned (``speed_of_sound_m_s.calibration_medium``);
    default :data:`WATER_20C_M_S` (plane unknown) or the dataset's (known plane)."""
    import yaml

    out = Path(out_dir)
    name = dataset_name(out)
    placeholder = False
    medium = _medium(mode, calibration_speed_m_s)
    if mode.plane_unknown or getattr(mode, "new_geometry", False):
        nominal = mode.nominal_spacing_mm
        if nominal is None:
            nominal = _estimated_nominal(mode, final, medium)
        if nominal is None:
            nominal, placeholder = PLACEHOLDER_SPACING_MM, True
        w, h = (int(x) for x in mode.image_size)
        us = {"image_size": [w, h], "nominal_spacing_mm": [float(x) for x in nominal],
              "depth_mm": round(float(nominal[1]) * (h - 1), 3)}
    if mode.plane_unknown:
        doc = {"format_version": 1, "name": name, "description": description, "tracking": "tracker",
               "ultrasound": us,
               "speed_of_sound_m_s": {"scanner": SCANNER_M_S, "calibration_medium": medium},
               "phantoms": {"plane": {"pose": "unknown"}},
               "sequences": {"live": {"phantom": "plane", "plus": {"file": RECORDING, "transform": transform,
                                                                    "frames": "all"}}}}
    else:
        ds = mode.dataset
        raw = ds.raw
        ph = dict(raw["phantoms"][mode.phantom_name])
        ph = {k: v for k, v in ph.items() if k in ("pose", "planes")}
        if not getattr(mode, "new_geometry", False):
            us = dict(raw["ultrasound"])
        if ds.ultrasound.mask is not None and not getattr(mode, "new_geometry", False):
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
        if calibration_speed_m_s is not None:
            doc["speed_of_sound_m_s"]["calibration_medium"] = medium
    imaging = (getattr(mode, "speeds", None) or {}).get("imaging_medium")
    if imaging is not None and float(imaging) != float(doc["speed_of_sound_m_s"]["scanner"]):
        doc["speed_of_sound_m_s"]["imaging_medium"] = float(imaging)  # the offline calibration exports for it too
    path = out / "dataset.yaml"
    note = ""
    if placeholder:
        note = ("# No live calibration was reached and no --nominal-spacing given: ultrasound.nominal_spacing_mm and\n"
                "# depth_mm below are placeholders (1 mm/px), not the scanner's. Put the scanner's spacing there\n"
                "# before calibrating this folder offline: the scale plausibility check reads it.\n")
        log.warning("%s: nominal_spacing_mm is a placeholder (no calibration was reached, no --nominal-spacing): "
                    "put the scanner's spacing there before calibrating the folder offline", path)
    write_text(path, "# Recorded by planecal live; format: docs/dataset_format.md\n" + note
               + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    return path


def write_live_calibration(out_dir, final, mode, *, transform: str, source: str) -> list[Path]:
    """The calibration document and the same transform for PLUS and 3D Slicer (all that
    :func:`planecal.io.calibration_document.write_calibration` writes) of the final
    recalibration; the paths written (none when the frames did not determine a calibration)."""
    from planecal.io.calibration_document import plus_xml_path, write_calibration
    from planecal.io.slicer import slicer_path

    if final is None or final.outcome is None:
        return []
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
    return [target, plus_xml_path(target), slicer_path(target)]


def write_session_log(out_dir, summary: dict) -> Path:
    path = Path(out_dir) / "live.json"
    write_json(path, summary)
    return path


def _write_segment(seg, d: Path, n: int, errors: list, *, transform_name, source, calibration_speed_m_s) -> dict:
    """One segment's recording, dataset and calibration in ``d``; ``{what: path(s)}``, and each
    failure appended to ``errors`` (one output failing does not lose the others)."""
    s, final = seg.session, seg.final
    tag = "" if n == 1 else f" (segment {seg.index})"
    out: dict = {}

    def attempt(what, fn):
        try:
            got = fn()
        except Exception as exc:
            errors.append(f"{what}{tag}: {type(exc).__name__}: {exc}")
            return
        if got:
            out[what] = [str(p) for p in got] if isinstance(got, list) else str(got)

    d.mkdir(parents=True, exist_ok=True)
    if s.records and s.records[0].image is not None:
        desc = f"Recorded live by planecal from {source}: the frames kept" + (
            f" (segment {seg.index} of {n}: {seg.why})" if n > 1 else "")
        attempt("recording", lambda: write_recording(d / RECORDING, s.records, transform_name))
        attempt("dataset", lambda: write_dataset(d, s.mode, transform=transform_name, final=final, description=desc,
                                                 calibration_speed_m_s=calibration_speed_m_s))
    attempt("calibration", lambda: write_live_calibration(d, final, s.mode, transform=transform_name, source=source))
    return out


def write_all(out_dir, result, *, transform_name: str, source: str, calibration_speed_m_s=None,
              traceback_text: str | None = None) -> dict:
    """Every output of a live session (see the module docstring); returns ``{what: path}``
    (``what`` is ``recording``, ``dataset``, ``calibration`` with ``-<segment>`` when there are
    several segments, and ``log``)."""
    from planecal.live.endings import EXIT

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    segs, files, errors, seg_logs = result.segments, {}, [], []
    n = len(segs)
    for seg in segs:
        d = segment_dir(out, seg.index, n)
        tag = "" if n == 1 else f"-{seg.index}"
        s, final = seg.session, seg.final
        seg_files = _write_segment(seg, d, n, errors, transform_name=transform_name, source=source,
                                   calibration_speed_m_s=calibration_speed_m_s)
        for k, v in seg_files.items():
            files[k + tag] = v[0] if isinstance(v, list) else v
        summary = s.summary()
        summary.update(segment=seg.index, began=seg.why, first_image=seg.first_image,
                       geometry=None if seg.key is None else {"device": seg.key[0], "image_size": list(seg.key[1:3]),
                                                               "spacing": list(seg.key[3:5])},
                       folder=str(d), files=seg_files,
                       final={"frames": final.n_frames, "confident": final.confident, "error": final.error,
                              "stated": final.stated(), "written": "calibration" in seg_files})
        seg_logs.append(summary)
    e = result.ending
    log_doc = {"source": source, "stop_reason": e.key, "stop": e.text, "error": e.error,
               "exit_status": EXIT[e.key], "images_received": result.frames,
               "malformed_messages": result.malformed, "ignored_messages": result.ignored,
               "calibration_medium_m_s": _medium(segs[0].session.mode, calibration_speed_m_s),
               "segments": seg_logs, "write_errors": errors}
    if traceback_text:
        log_doc["traceback"] = traceback_text
    files["log"] = write_session_log(out, log_doc)
    return files
