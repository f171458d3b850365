"""A moving acquisition: PLUS video and tracker buffers, scan lines fired in sequence.

The session (:mod:`planecal.simulate.session`) images a still probe per frame. Here the probe
moves continuously, as in a temporal calibration (up and down over the floor plate,
``streams.motion: bounce``) or a freehand calibration sweep (``freehand``), and the scanner
fires its scan lines one after another: scan line ``k`` of a frame sees the scene with the
probe's pose at its own instant (``scanner.line_sweep_s`` from the first to the last,
``scanner.first_line`` says which side of the image comes first). The video stamps each frame
at one instant of its sweep (``scanner.stamp_at``) on its own clock; the tracker samples the
probe marker's pose at ``streams.tracker_hz`` and stamps it ``streams.tracker_lag_s`` later
(PLUS's convention: positive when the tracker data lag the video).

Written (atomically, into one folder): ``video.igs.mha`` (the frames and their time stamps),
``tracker.igs.mha`` (``ProbeToReference`` per sample, no images; the reference is the tank),
``streams_truth.yaml`` (the lag, the timing, the true calibration ``marker_from_image`` in
water and the floor plane in the reference frame; for evaluation only).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planecal import __version__
from planecal.geometry import invert_rigid, make_transform
from planecal.simulate.config import load_config
from planecal.simulate.motion import face_in_water, pointing_down, pose_from
from planecal.simulate.probe import ProbeModel, fit_calibration
from planecal.simulate.scene import build_setup, rot
from planecal.simulate.ultrasound import UltrasoundSimulator
from planecal.simulate.writer import atomic_dir, dump_yaml

__all__ = ["Trajectory", "line_offsets", "simulate_streams", "trajectory"]

VIDEO_EPOCH_S = 1000.0  # the video clock's reading at true time 0


def line_offsets(n_beams: int, sweep_s: float, first_line: str = "right", stamp_at: str = "middle") -> np.ndarray:
    """When each scan line (beam 0 = leftmost) is fired, relative to the instant the frame's
    time stamp marks, s (n_beams,)."""
    k = np.arange(n_beams, dtype=float)
    order = k if first_line == "left" else (n_beams - 1 - k)
    fired = sweep_s * order / max(n_beams - 1, 1)
    ref = {"start": 0.0, "middle": 0.5 * sweep_s, "end": sweep_s}[stamp_at]
    return fired - ref


@dataclass(frozen=True)
class Trajectory:
    """``tank_from_probe`` as a smooth function of true time.

    ``kind`` is ``bounce`` or ``freehand``; the amplitudes, frequencies and phases are drawn
    once per seed (:func:`trajectory`).
    """

    kind: str
    radius: float
    centre: np.ndarray       # (3,) bounce: the apex at rest; freehand: the aimed point at rest
    params: dict

    def __call__(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        p = self.params
        out = np.empty((t.size, 4, 4))
        for i, s in enumerate(t):
            w = lambda f, ph, s=s: np.sin(2 * np.pi * f * s + ph)  # noqa: E731
            if self.kind == "bounce":
                R = (pointing_down(p["heading"]) @ rot("z", p["tilt"] + p["rock"] * w(p["f_rock"], p["ph"][0]))
                     @ rot("x", p["rock"] * w(0.83 * p["f_rock"], p["ph"][1])))
                dz = p["amp"] * w(p["f"], p["ph"][2]) + 0.3 * p["amp"] * w(1.37 * p["f"], p["ph"][3])
                drift = p["drift"] * np.array([w(0.11, p["ph"][4]), w(0.07, p["ph"][5]), 0.0])
                out[i] = make_transform(R, self.centre + drift + np.array([0.0, 0.0, dz]))
            else:
                f0 = 1.0 / p["period"]
                R = (pointing_down(p["heading"] * w(0.61 * f0, p["ph"][0]))
                     @ rot("z", p["tilt"] * w(f0, p["ph"][1]))
                     @ rot("x", p["obliquity"] * w(1.29 * f0, p["ph"][2])))
                target = self.centre + np.array([35.0 * w(0.43 * f0, p["ph"][3]), 20.0 * w(0.37 * f0, p["ph"][4]), 0.0])
                h = p["height"] + 0.25 * p["height"] * w(0.77 * f0, p["ph"][5])
                out[i] = pose_from(target, h, R, self.radius)
        return out


def trajectory(cfg: dict, rng: np.random.Generator) -> Trajectory:
    """The probe's motion of ``cfg["streams"]`` (phases drawn from ``rng``)."""
    st = cfg["streams"]
    R = float(cfg["probe"]["radius_mm"])
    top = float(cfg["surfaces"]["plate_thickness_mm"])
    ph = rng.uniform(0, 2 * np.pi, 6)
    d2r = np.radians
    heading = rng.uniform(-1, 1) * d2r(20.0)
    if st["motion"] == "bounce":
        tilt = d2r(st["inplane_tilt_deg"])
        Rm = pointing_down(heading) @ rot("z", tilt)
        apex = pose_from([0.0, 0.0, top], st["height_mm"], Rm, R)[:3, 3]
        params = {"heading": heading, "tilt": tilt, "rock": d2r(st["rock_deg"]) * np.sqrt(2), "f_rock": 0.45,
                  "amp": float(st["amplitude_mm"]), "f": float(st["frequency_hz"]), "drift": 3.0, "ph": ph}
        return Trajectory("bounce", R, apex, params)
    params = {"heading": d2r(st["freehand_heading_deg"]), "tilt": d2r(st["freehand_tilt_deg"]),
              "obliquity": d2r(st["freehand_obliquity_deg"]), "period": float(st["freehand_period_s"]),
              "height": float(st["height_mm"]), "ph": ph}
    return Trajectory("freehand", R, np.array([0.0, 0.0, top]), params)


def _check_poses(setup, T: np.ndarray, what: str) -> None:
    scene = setup.scenes["single_plane"]
    bad = [i for i in range(len(T)) if not face_in_water(setup, scene, T[i])]
    if bad:
        raise ValueError(f"simulate streams: the {what} takes the probe face out of the water, into the floor or "
                         f"near a wall at {len(bad)} of {len(T)} instants; reduce streams.amplitude_mm / "
                         "height_mm / the rocking")


def simulate_streams(out, seed: int = 0, config=None, force: bool = False, progress=None) -> Path:
    """Simulate a moving acquisition into the folder ``out`` (see the module docstring).

    Parameters
    ----------
    out : str or Path
        Written atomically (a temporary sibling folder renamed at the end).
    seed : int
        Same seed and config -> identical files.
    config : dict, str, Path or None
        Overrides of ``defaults.yaml`` (``scanner.line_sweep_s``, ``first_line``, ``stamp_at``,
        ``streams.*``, and any image-formation key).
    force : bool
        Replace an existing ``out``.
    progress : callable(), optional
        Called once per rendered frame.

    Returns
    -------
    Path
        ``out``.
    """
    from planecal.io.plus import write_sequence

    cfg = load_config(config)
    st, sc = cfg["streams"], cfg["scanner"]
    setup = build_setup(cfg)
    model = ProbeModel.from_config(cfg)
    us = UltrasoundSimulator(model, cfg)
    ent = np.random.SeedSequence(seed).entropy
    stream = lambda *key: np.random.default_rng(np.random.SeedSequence(ent, spawn_key=key))  # noqa: E731
    traj = trajectory(cfg, stream(0))
    n = int(round(st["duration_s"] * st["video_hz"]))
    tau = np.arange(n) / float(st["video_hz"])  # true instants the stamps mark
    offsets = line_offsets(us.nb, float(sc["line_sweep_s"]), sc["first_line"], sc["stamp_at"])
    s = np.arange(-st["margin_s"], st["duration_s"] + st["margin_s"], 1.0 / st["tracker_hz"])
    _check_poses(setup, traj(np.concatenate([s, tau[:, None].repeat(2, 1).ravel()
                                              + np.tile([offsets.min(), offsets.max()], n)])), st["motion"])
    scene = setup.scenes["single_plane"]
    images = np.empty((n, model.image_size[1], model.image_size[0]), np.uint8)
    for i in range(n):
        line_poses = traj(tau[i] + offsets) if sc["line_sweep_s"] > 0 else None
        images[i] = us.simulate(scene, traj(tau[i])[0], stream(1, i), line_poses=line_poses).bmode
        if progress is not None:
            progress()
    stamps = VIDEO_EPOCH_S + tau + stream(2).normal(0.0, st["stamp_jitter_s"], n)
    marker_from_probe = setup.marker_from_probe
    probe_to_reference = traj(s) @ invert_rigid(marker_from_probe)
    cal = fit_calibration(model, marker_from_probe, float(cfg["speed_of_sound"]["water"]))
    centre = float(offsets[(us.nb - 1) // 2] + offsets[us.nb // 2]) / 2
    truth = {
        "format_version": 1,
        "generator": f"planecal.simulate.streams {__version__}",
        "seed": seed,
        "tracker_lag_s": float(st["tracker_lag_s"]),
        "central_line_lag_s": float(st["tracker_lag_s"]) + centre,
        "line_sweep_s": float(sc["line_sweep_s"]),
        "first_line": sc["first_line"],
        "stamp_at": sc["stamp_at"],
        "video_clock_epoch_s": VIDEO_EPOCH_S,
        "calibration": {**cal.calibration.to_dict(), "fit_rms_mm": cal.rms_mm},
        "plane_reference": [float(x) for x in scene.surfaces[0].plane],
        "motion": st["motion"],
        "simulation_config": cfg,
    }
    out = Path(out)
    with atomic_dir(out, force) as tmp:
        write_sequence(tmp / "video.igs.mha", images, timestamps=stamps)
        write_sequence(tmp / "tracker.igs.mha", np.zeros((len(s), 0, 0), np.uint8),
                       transforms={"ProbeToReference": probe_to_reference},
                       timestamps=VIDEO_EPOCH_S + s + float(st["tracker_lag_s"]),
                       image_valid=np.zeros(len(s), bool))
        dump_yaml(truth, tmp / "streams_truth.yaml",
                  header="# Ground truth of the simulated streams: for evaluation only, never for estimation.\n")
    return out
