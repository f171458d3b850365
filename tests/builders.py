"""Builders shared by several test files: hand-written datasets, and the tiny pipeline
working folder with its ``snakemake`` runner.

Plain functions (no fixtures, those live in ``conftest.py``); import them with
``from builders import valid_doc, write_dataset``.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- datasets
def png(path: Path, w=24, h=16) -> None:
    """A black ``w`` x ``h`` PNG (parents created)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.zeros((h, w), np.uint8))


def valid_doc() -> dict:
    """A small valid ``dataset.yaml`` document (camera tracking, 4 single-plane, 2 multi-plane
    and 2 validation frames; 24x16 px ultrasound, 64x48 px camera images)."""
    fr = lambda seq, i: {"id": i, "ultrasound": f"us/{seq}/{i:04d}.png", "camera": f"camera/{seq}/{i:04d}.png"}
    return {
        "format_version": 1,
        "name": "mini",
        "description": "a tiny hand-written dataset",
        "tracking": "camera",
        "camera": {
            "image_size": [64, 48],
            "calibration": {"board": {"rows": 7, "columns": 10, "square_mm": 20.0},
                            "images": [f"camera/intrinsics/{k:03d}.png" for k in range(3)]},
        },
        "markers": {
            "probe": {"rows": 5, "columns": 6, "square_mm": 8.0},
            "floor": {"rows": 7, "columns": 8, "square_mm": 15.0},
            "wedge": {"rows": 5, "columns": 8, "square_mm": 12.0},
            "wires": {"rows": 4, "columns": 5, "square_mm": 10.0},
        },
        "ultrasound": {"image_size": [24, 16], "nominal_spacing_mm": [0.25, 0.27], "depth_mm": 130, "mask": "us_mask.png"},
        "speed_of_sound_m_s": {"scanner": 1540, "calibration_medium": 1482, "validation_medium": 1527},
        "phantoms": {
            "floor": {"marker": "floor", "pose_image": "camera/floor_marker.png", "planes": [[0, 0, 2.0, -4.0]]},
            "wedge": {"marker": "wedge", "pose_image": "camera/wedge_marker.png",
                      "planes": [[0, 0, 1, 0], [0.5, 0, 0.866, 1], [-0.5, 0, 0.866, 1]]},
            "wires": {"marker": "wires", "pose_image": "camera/wires_marker.png",
                      "wires": [{"id": "W1", "point": [0, 10, -20], "direction": [2, 0, 0]},
                                {"id": "W2", "point": [0, 10, -30], "direction": [1, 0, 0]}]},
        },
        "sequences": {
            "single_plane": {"phantom": "floor", "frames": [fr("single_plane", i) for i in range(4)]},
            "multi_plane": {"phantom": "wedge", "frames": [fr("multi_plane", i) for i in range(2)]},
        },
        "validation": {"phantom": "wires", "frames": [fr("validation", i) for i in range(2)]},
    }


def referenced_files(doc: dict) -> list[str]:
    """Every image file a dataset document names, relative to its folder."""
    files = list(doc.get("camera", {}).get("calibration", {}).get("images", []))
    files += [doc["ultrasound"]["mask"]] if "mask" in doc["ultrasound"] else []
    files += [p["pose_image"] for p in doc["phantoms"].values() if "pose_image" in p]
    for s in list(doc["sequences"].values()) + [doc["validation"]]:
        for f in s.get("frames", []):
            files += [f[k] for k in ("ultrasound", "camera") if k in f]
    return files


def write_dataset(root: Path, doc: dict, files_from: dict | None = None) -> Path:
    """Write ``doc`` as ``root/dataset.yaml`` with a black PNG for every file that
    ``files_from`` (default ``doc``) names; returns ``root``."""
    root.mkdir(parents=True, exist_ok=True)
    for rel in referenced_files(files_from or doc):
        png(root / rel, *((64, 48) if rel.startswith("camera/") else (24, 16)))
    (root / "dataset.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return root


def tracked_single_plane(src: Path, dst: Path) -> None:
    """A drop-in variant of a simulated session, as a user with a tracker and only a plane
    phantom has it: ``tracking: tracker``, the single-plane sequence's ultrasound images with
    their marker poses (the simulation's true ones, in the camera's frame as the tracker's
    reference) and the floor's pose; no camera images, no validation, no ground truth."""
    d = yaml.safe_load((src / "dataset.yaml").read_text())
    gt = yaml.safe_load((src / "ground_truth.yaml").read_text())
    poses = {f["id"]: f["camera_from_marker"] for f in gt["sequences"]["single_plane"]["frames"]}
    frames = [{"id": f["id"], "ultrasound": f["ultrasound"], "pose": poses[f["id"]]} for f in d["sequences"]["single_plane"]["frames"]]
    doc = {
        "format_version": 1, "name": dst.name, "tracking": "tracker", "ultrasound": d["ultrasound"],
        "speed_of_sound_m_s": {k: d["speed_of_sound_m_s"][k] for k in ("scanner", "calibration_medium")},
        "phantoms": {"floor": {"pose": gt["phantoms"]["floor"]["camera_from_phantom"], "planes": d["phantoms"]["floor"]["planes"]}},
        "sequences": {"single_plane": {"phantom": "floor", "frames": frames}},
    }
    for rel in [d["ultrasound"]["mask"]] + [f["ultrasound"] for f in frames]:
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src / rel, dst / rel)
    (dst / "dataset.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))


def undecodable_png(png: bytes) -> bytes:
    """A PNG whose header and chunk checksums are right but whose pixel data are not a zlib
    stream: the loader's header check passes it, the decoder refuses it (at a job, not before)."""
    import struct
    import zlib

    out, pos = [png[:8]], 8
    while pos < len(png):
        (n,) = struct.unpack(">I", png[pos : pos + 4])
        kind, body = png[pos + 4 : pos + 8], png[pos + 8 : pos + 8 + n]
        if kind == b"IDAT":
            body = bytes(len(body))
        out.append(struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body)))
        pos += 12 + n
    return b"".join(out)


# --------------------------------------------------------------------------- the pipeline
SIM_OVERRIDES = {
    "session": {"n_intrinsics_images": 8, "n_single_plane": 12, "n_multi_plane": 10, "n_validation": 3, "workers": 2},
}


def tiny_config(workdir: Path) -> dict:
    """The repository's config with a tiny simulated session ``sim_tiny`` (seed 3), N in
    {8, 10} with 3 trials each (the error budget at N = 10 only, 2 trials); writes the
    session's overrides into ``workdir/config``."""
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    (workdir / "config").mkdir(parents=True, exist_ok=True)
    (workdir / "config" / "sim_tiny.yaml").write_text(yaml.safe_dump(SIM_OVERRIDES))
    cfg["simulate"] = [{"name": "sim_tiny", "seed": 3, "config": str(workdir / "config" / "sim_tiny.yaml")}]
    cfg["trials"] = {"n_frames": [8, 10], "count": 3, "seed": 1}
    cfg["report"] = {"table_rows": [8, 10]}
    cfg["rerun"] = {"max_frames": 3}
    cfg["error_budget"] = {**cfg.get("error_budget", {}), "n_frames": [10], "count": 2}
    cfg["temporal"] = []  # the water-tank lag is not part of the tiny run (its data are not in workdir)
    cfg["unknown_plane"] = {**cfg.get("unknown_plane", {}), "repeatability_halves": 2}  # plus_subset: two halves
    return cfg


def plus_subset(dst: Path, step: int = 3) -> Path:
    """A drop-in PLUS recording on a plane of unknown pose: every ``step``-th frame of the
    vendored single-wall sweep (``pose: unknown``), its second frame blanked (no candidate line)
    and its third frame's pose marked INVALID (dropped by the tracking)."""
    from planecal.io.plus import read_sequence, write_sequence

    src = REPO / "data" / "plus-single-wall"
    dst.mkdir(parents=True, exist_ok=True)
    seq = read_sequence(src / "SingleWallCalibrationTest.mha")
    idx = np.arange(0, seq.n_frames, step)
    images = seq.images[idx].copy()
    images[1] = 0
    valid = np.ones(len(idx), bool)
    valid[2] = False
    write_sequence(dst / "sweep.mha", images, {"ProbeToReference": seq.transforms["ProbeToReference"][idx]},
                   {"ProbeToReference": valid}, timestamps=seq.timestamps[idx])
    doc = yaml.safe_load((src / "dataset.yaml").read_text())
    doc["name"] = dst.name
    doc["sequences"] = {"sweep": {"phantom": "tank_floor", "plus": {"file": "sweep.mha", "transform": "ProbeToReference"}}}
    (dst / "dataset.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return dst


def write_config(workdir: Path, cfg: dict) -> None:
    (workdir / "config" / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))


def snakemake(workdir: Path, *args, check=True, hash_seed: str = "0"):
    """Run the repository's Snakefile in ``workdir`` (``--cores 2``, Python's hash seed
    ``hash_seed``); raise with its output on failure when ``check``."""
    cmd = [sys.executable, "-m", "snakemake", "--snakefile", str(REPO / "Snakefile"), "--directory", str(workdir),
           "--cores", "2", *args]
    env = dict(os.environ, PYTHONHASHSEED=hash_seed)
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
    if check and r.returncode != 0:
        raise AssertionError(f"snakemake {' '.join(args)} failed ({r.returncode}):\n{r.stdout[-4000:]}\n{r.stderr[-6000:]}")
    return r


# --------------------------------------------------------------------------- Rerun recordings
def rrd_columns(path) -> dict:
    """A Rerun recording read back with ``rerun.chunk``: ``{entity path: {column: [values]}}``,
    every chunk's rows concatenated (``frame`` the time of each row; static rows without it); a
    row's batch of one scalar or text is given as that value (a strip stays a list of strips)."""
    import rerun.chunk as rc

    out: dict = {}
    for chunk in rc.RrdReader(str(path)).store().stream():
        batch = chunk.to_record_batch()
        cols = out.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            if name in ("log_time", "rerun.controls.RowId"):
                continue
            values = batch.column(name).to_pylist()
            cols.setdefault(name, []).extend(v[0] if isinstance(v, list) and len(v) == 1 and not isinstance(v[0], list)
                                             else v for v in values)
    return out


# --------------------------------------------------------------------------- Ctrl-C
@contextmanager
def python_sigint_handler():
    """Python's own SIGINT handler for the ``with`` block (a test worker may run with SIGINT ignored)."""
    prev = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, prev)


def library_under_ctrl_c(behaviour: str):
    """A stand-in for a library call that gets a Ctrl-C (SIGINT to this process) and passes it on
    as numba's compiler does (``"converts"``: a RuntimeError) or as llvmlite's ctypes callback does
    while a cached kernel loads (``"swallows"``: printed and dropped, the call returns);
    ``"no_ctrl_c"``: the same RuntimeError with no Ctrl-C."""

    def call():
        try:
            if behaviour != "no_ctrl_c":
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(5)
        except KeyboardInterrupt:
            if behaviour == "swallows":
                return
        raise RuntimeError("no compiled object yet for <Library '_inv3'>")

    return call
