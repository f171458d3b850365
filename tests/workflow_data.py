"""Small hand-written datasets and working directories for the workflow's dry-run tests.

Nothing here simulates a session: a known-plane dataset is a few blank PNG frames with tracker
poses (enough for :func:`planecal.dataset.load` and a dry run, not for a calibration), a PLUS
dataset a tiny MetaImage written by :func:`planecal.io.plus.write_sequence`.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]


def _png(path: Path, w: int = 32, h: int = 24) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.zeros((h, w), np.uint8))


def _pose(k: int) -> list:
    T = np.eye(4)
    T[:3, 3] = [float(k), 2.0 * k, 0.5 * k]
    return T.tolist()


def known_plane_dataset(root: Path, *, study: str | None = None, frames: int = 6) -> Path:
    """A tracker-mode dataset: one single-plane sequence of ``frames`` blank frames, no validation."""
    seq = [{"id": k, "ultrasound": f"us/{k:04d}.png", "pose": _pose(k)} for k in range(frames)]
    for f in seq:
        _png(root / f["ultrasound"])
    doc = {
        "format_version": 1,
        "tracking": "tracker",
        "ultrasound": {"image_size": [32, 24], "nominal_spacing_mm": [0.25, 0.27], "depth_mm": 60},
        "speed_of_sound_m_s": {"scanner": 1540, "calibration_medium": 1482},
        "phantoms": {"floor": {"pose": np.eye(4).tolist(), "planes": [[0.0, 0.0, 1.0, 50.0]]}},
        "sequences": {"single_plane": {"phantom": "floor", "frames": seq}},
    }
    if study is not None:
        doc["study"] = study
    (root / "dataset.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return root


def plus_file(path: Path, transforms=("ProbeToTracker", "ReferenceToTracker"), frames: int = 5) -> Path:
    """A tiny PLUS MetaImage with the named per-frame transforms."""
    from planecal.io.plus import write_sequence

    path.parent.mkdir(parents=True, exist_ok=True)
    poses = np.stack([np.asarray(_pose(k)) for k in range(frames)])
    write_sequence(path, np.zeros((frames, 24, 32), np.uint8), {t: poses for t in transforms})
    return path


def plus_dataset(root: Path, transform: str, transforms=("ProbeToTracker", "ReferenceToTracker"),
                 frames="all") -> Path:
    """A dataset whose sequence is a PLUS recording on a plane of unknown pose."""
    plus_file(root / "sweep.mha", transforms)
    doc = {
        "format_version": 1,
        "tracking": "tracker",
        "ultrasound": {"image_size": [32, 24], "nominal_spacing_mm": [0.25, 0.27], "depth_mm": 60},
        "speed_of_sound_m_s": {"scanner": 1540, "calibration_medium": 1482},
        "phantoms": {"floor": {"pose": "unknown"}},
        "sequences": {"sweep": {"phantom": "floor", "plus": {"file": "sweep.mha", "transform": transform, "frames": frames}}},
    }
    (root / "dataset.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return root


def shipped_config() -> dict:
    return yaml.safe_load((REPO / "config" / "config.yaml").read_text())


def validated(cfg: dict) -> dict:
    """``cfg`` with the schema's defaults filled in, as the workflow sees it."""
    from snakemake.utils import validate

    validate(cfg, str(REPO / "workflow" / "schemas" / "config.schema.yaml"))
    return cfg


def workdir(root: Path, **changes) -> Path:
    """A working directory whose config is the shipped one without the simulated session and
    the temporal calibration (their data are not there), with ``changes``."""
    cfg = shipped_config()
    cfg.update(simulate=[], temporal=[])
    cfg.update(changes)
    (root / "config").mkdir(parents=True, exist_ok=True)
    (root / "data").mkdir(exist_ok=True)
    (root / "config" / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    return root


def snakemake(root: Path, *args) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "snakemake", "--snakefile", str(REPO / "Snakefile"), "--directory", str(root),
           "--cores", "1", *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, PYTHONHASHSEED="0"), timeout=600)


def dry_run_jobs(root: Path) -> dict[str, set[str]]:
    """``snakemake -n`` in ``root``: the rules of the jobs it would run, with the datasets
    (or temporal names) of each (``{rule: {dataset}}``)."""
    r = snakemake(root, "-n")
    if r.returncode != 0:
        raise AssertionError(f"dry run failed ({r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    jobs: dict[str, set[str]] = {}
    rule = None
    for line in r.stdout.splitlines():
        s = line.strip()
        if s.startswith("rule ") and s.endswith(":"):
            rule = s[5:-1]
            jobs.setdefault(rule, set())
        elif rule and s.startswith("wildcards:"):
            for kv in s[len("wildcards:"):].split(","):
                k, _, v = kv.strip().partition("=")
                if k in ("dataset", "name"):
                    jobs[rule].add(v)
    return jobs
