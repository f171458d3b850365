"""A simulated session as a tracker-mode dataset: B-mode frames and poses in one PLUS file.

:func:`write_tracked_session` forms the single-plane sequence's ultrasound frames of a
:class:`planecal.simulate.Session` (the physical image formation of
:mod:`planecal.simulate.ultrasound`, 640 x 480) and records them with the probe marker's true pose
in the tank frame (``ProbeToReference``: a tracker whose reference is the tank), at ``rate_hz``,
in a PLUS sequence file; ``dataset.yaml`` gives the floor phantom's pose in the tank frame
(``tracking: tracker``), the fan mask and the scanner; ``ground_truth.json`` the true calibration.
Without camera tracking the session is quick to form (about 0.15 s of CPU per frame) and is what
``planecal serve`` streams for the known-plane live tests and demos.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from planecal.geometry import invert_rigid
from planecal.simulate.probe import display_spacing

__all__ = ["write_tracked_session"]


def write_tracked_session(out, *, seed: int = 0, n_frames: int = 30, rate_hz: float = 10.0, config=None) -> Path:
    """Write the dataset folder ``out`` (see the module docstring); returns it.

    Parameters
    ----------
    config : dict, optional
        Overrides of the simulator's defaults (``session.n_single_plane`` is set to ``n_frames``).
    """
    from planecal.io.atomic import atomic_path, write_json
    from planecal.io.plus import write_sequence
    from planecal.simulate.session import Session
    from planecal.simulate.ultrasound import UltrasoundSimulator
    from planecal.simulate.writer import atomic_dir, dump_yaml, write_png

    cfg = dict(config or {})
    cfg["session"] = {**cfg.get("session", {}), "n_single_plane": int(n_frames), "n_multi_plane": 1,
                      "n_validation": 1, "n_intrinsics_images": 3}
    s = Session(seed, cfg)
    us = UltrasoundSimulator(s.model, s.cfg)
    mfp_inv = invert_rigid(s.setup.marker_from_probe)
    images, poses = [], []
    for i, pose in enumerate(s.poses["single_plane"]):
        images.append(s.ultrasound_frame(us, "single_plane", i).bmode)
        poses.append(pose.tank_from_probe @ mfp_inv)  # tank_from_marker: the tracker's pose of the probe
    out = Path(out)
    with atomic_dir(out, True) as tmp:
        write_png(tmp / "us_mask.png", s.model.fan_mask())
        with atomic_path(tmp / "recording.igs.mha", suffix=".igs.mha") as p:
            write_sequence(p, np.stack(images), {"ProbeToReference": np.stack(poses)},
                           timestamps=np.arange(len(images)) / float(rate_hz))
        m = s.model
        doc = {
            "format_version": 1, "name": out.name,
            "description": (f"Simulated single-plane session (seed {seed}), tracker mode: B-mode frames with the probe "
                            "marker's true pose in the tank frame (planecal.simulate.tracked)"),
            "tracking": "tracker",
            "ultrasound": {"image_size": list(m.image_size), "nominal_spacing_mm": [display_spacing(s.cfg)] * 2,
                           "depth_mm": m.depth, "mask": "us_mask.png"},
            "speed_of_sound_m_s": {"scanner": m.c0, "calibration_medium": s.c_water},
            "phantoms": {"floor": {"pose": s.setup.tank_from_marker["floor"], "planes": s.setup.phantom_planes["floor"]}},
            "sequences": {"single_plane": {"phantom": "floor", "plus": {"file": "recording.igs.mha",
                                                                        "transform": "ProbeToReference", "frames": "all"}}},
        }
        dump_yaml(doc, tmp / "dataset.yaml", header="# Simulated by planecal.simulate.tracked; format: docs/dataset_format.md\n")
        write_json(tmp / "ground_truth.json", {"seed": int(seed), "calibration": s.fit_water.calibration.to_dict(),
                                               "fit_rms_mm": float(s.fit_water.rms_mm),
                                               "calibration_nominal": s.fit_nominal.calibration.to_dict(),
                                               "speeds_m_s": {"scanner": float(m.c0), "calibration_medium": float(s.c_water)}})
    return out


def truth(root, speed_m_s: float | None = None):
    """The true calibration of a dataset written by :func:`write_tracked_session`: for images in
    the calibration medium (water; default), or at ``speed_m_s`` (the scanner's own speed:
    ``calibration_nominal``, exact)."""
    from planecal.calibration import Calibration

    doc = json.loads((Path(root) / "ground_truth.json").read_text())
    if speed_m_s is not None and float(speed_m_s) == doc.get("speeds_m_s", {}).get("scanner"):
        return Calibration.from_dict(doc["calibration_nominal"])
    if speed_m_s is not None and float(speed_m_s) != doc.get("speeds_m_s", {}).get("calibration_medium", speed_m_s):
        raise ValueError(f"{root}: no true calibration stored for {speed_m_s} m/s")
    return Calibration.from_dict(doc["calibration"])
