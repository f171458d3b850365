"""The water-tank path's speed (section ``unknown_plane`` of ``python -m planecal.bench``).

A held-out simulated freehand sweep over the floor plate, as a PLUS recording
(:func:`planecal.simulate.streams.simulate_streams`: 20 s at 11.5 Hz, 230 frames of 640 x 480 px,
the scan lines fired right to left over 85 ms, the tracker at 46 Hz, -65 ms), calibrated with the
plane unknown as ``planecal calibrate RECORDING.mha`` does
(:func:`planecal.unknown_plane.plus_recording.calibrate_recording`):

- *with the firing-time document*: the recording's poses paired at the frames' stamps, ``--lag
  lag.json`` (the simulation's lag and sweep on the central scan line that ``planecal temporal``
  finds, as ``tests/test_line_timing_cli.py`` writes it): the lag applied, two correction passes;
- *without it*: the poses paired at the stamps plus the lag (the firing times alone unmodelled):
  the calibration and the unmodelled-motion check.

Timed: the CPU seconds from the segmented frames to the calibration (segmentation apart, in
section ``segmentation``), best and median of ``--sweep-runs``. Printed with each: the calibration's
error against the simulation's truth (RMS over a 9 x 7 grid of the image, mm) and its matrix'
digest, so that a change of code can be checked for the same calibration.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: The sweep's simulation overrides (the rest: simulate/defaults.yaml).
SWEEP_CONFIG = {"streams": {"motion": "freehand", "duration_s": 20.0}}
#: Seed of the held-out sweep: the stream simulator's seeds used elsewhere are 0-3 (tests, docs).
SWEEP_SEED = 11


@dataclass(frozen=True)
class Sweep:
    """A held-out sweep's files: ``raw`` (poses at the frames' stamps), ``plain`` (poses at the
    stamps plus the tracker lag), ``lag`` (lag.json), ``truth`` (streams_truth.yaml, parsed)."""

    raw: Path
    plain: Path
    lag: Path
    truth: dict


def held_out_sweep(cache_dir, seed: int = SWEEP_SEED, *, log=print) -> Sweep:
    """The sweep of ``seed`` in ``cache_dir/sweep_seed<seed>`` (simulated there first when absent:
    about a minute of CPU)."""
    import yaml

    from planecal.io.plus import read_sequence, write_sequence
    from planecal.simulate.streams import simulate_streams
    from planecal.temporal.scanline import central_scan_line
    from planecal.tracking.interpolate import interpolate_poses

    folder = Path(cache_dir) / f"sweep_seed{seed}"
    out = Sweep(folder / "recording.igs.mha", folder / "recording_lagged.igs.mha", folder / "lag.json",
                {})
    if not out.lag.exists():
        log(f"simulating the held-out sweep (seed {seed}) into {folder} ...")
        t0 = time.process_time()
        simulate_streams(folder / "streams", seed=seed, config=SWEEP_CONFIG, force=True)
        truth = yaml.safe_load((folder / "streams" / "streams_truth.yaml").read_text())
        v, t = read_sequence(folder / "streams" / "video.igs.mha"), read_sequence(folder / "streams" / "tracker.igs.mha")
        for path, shift in ((out.raw, 0.0), (out.plain, truth["tracker_lag_s"])):
            T, ok, _ = interpolate_poses(t.timestamps, t.transforms["ProbeToReference"], v.timestamps + shift)
            T[~ok] = np.eye(4)
            write_sequence(path, v.images, timestamps=v.timestamps, transforms={"ProbeToReference": T},
                           valid={"ProbeToReference": ok})
        sl = central_scan_line(images=v.images)
        k = truth["line_sweep_s"] / sl.extent * (1.0 if truth["first_line"] == "left" else -1.0)
        out.lag.write_text(json.dumps({
            "format_version": 1, "tracker_lag_s": truth["tracker_lag_s"], "scan_line": sl.to_dict(),
            "scan_line_timing": {"detected": True, "sweep_s": truth["line_sweep_s"], "first_line": truth["first_line"],
                                 "seconds_per_lateral": k}}))
        log(f"simulated in {time.process_time() - t0:.0f} s CPU")
    truth = yaml.safe_load((folder / "streams" / "streams_truth.yaml").read_text())
    return Sweep(out.raw, out.plain, out.lag, truth)


def error_mm(calibration, truth: dict, size) -> float:
    """RMS over a 9 x 7 grid of the image of the mapped points' distance to the truth's, mm."""
    M = np.asarray(truth["calibration"]["matrix"], float)
    g = np.stack(np.meshgrid(np.linspace(0, size[0] - 1, 9), np.linspace(0, size[1] - 1, 7)), -1).reshape(-1, 2)
    G = np.c_[g, np.zeros(len(g)), np.ones(len(g))]
    d = (G @ (calibration.matrix - M).T)[:, :3]
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def time_calibration(sweep: Sweep, *, with_lag: bool, runs: int = 1) -> dict:
    """CPU seconds of the calibration from the segmented frames (``runs`` times), the outcome of
    the last and what it is compared by."""
    import planecal.tracking.interpolate  # noqa: F401  (scipy's rotations: imported before the timed calls)
    from planecal.io.plus import read_sequence
    from planecal.measurements.moving_frames import read_lag_document
    from planecal.unknown_plane.dataset_run import displayed_frames
    from planecal.unknown_plane.plus_recording import calibrate_recording, frames_from_plus, recording_imaging_model

    lag = read_lag_document(sweep.lag) if with_lag else None
    seq = read_sequence(sweep.raw if with_lag else sweep.plain)
    frames, dropped, _ = frames_from_plus(seq, tracker_lag_s=lag.tracker_lag_s if lag else 0.0)
    times = []
    for _ in range(runs):
        t0 = time.process_time()  # as planecal calibrate RECORDING.mha does it: the imaging model's remap included
        imaging = recording_imaging_model(seq, calibration_m_s=float(sweep.truth["simulation_config"]["speed_of_sound"]["water"]))
        up = calibrate_recording(seq, displayed_frames(frames, imaging), dropped, lag=lag, imaging=imaging)
        times.append(time.process_time() - t0)
    size = (seq.images.shape[2], seq.images.shape[1])
    lt = up.line_timing or {}
    # the truth is the calibration in the simulated water: the estimate's calibration for that medium
    water = imaging.for_medium(up.calibration, imaging.calibration_speed).calibration
    return {"cpu_s": np.array(times), "outcome": up, "error_mm": error_mm(water, sweep.truth, size),
            "digest": hashlib.sha256(np.asarray(up.calibration.matrix).tobytes()).hexdigest()[:16],
            "frames": len(frames), "unmodelled_motion": lt.get("unmodelled_motion"),
            "passes": len(lt.get("passes", [])) or 1}


def print_unknown_plane(a) -> None:
    sweep = held_out_sweep(a.sweep_cache, a.sweep_seed)
    print(f"held-out simulated freehand sweep, seed {a.sweep_seed} ({sweep.raw.parent}), plane unknown, "
          "as planecal calibrate RECORDING.mha; CPU from the segmented frames to the calibration:")
    for with_lag in (True, False):
        r = time_calibration(sweep, with_lag=with_lag, runs=a.sweep_runs)
        up = r["outcome"]
        um = r["unmodelled_motion"]
        what = ("with the firing-time document (lag and sweep; 2 correction passes)" if with_lag
                else "without it (lag in the poses; the unmodelled-motion check)")
        extra = "" if um is None else (f"; check: bias bound {um['bias_bound_mm']:.2f} mm, uncertainty "
                                       f"{um['uncertainty_mm']:.2f} mm, {um['judgement']}")
        print(f"  {what}: best {r['cpu_s'].min():.2f} s, median {np.median(r['cpu_s']):.2f} s over {len(r['cpu_s'])} "
              f"run(s); {r['frames']} frames, {len(up.outcome.inlier_frames)} inliers, {up.outcome.iterations} RANSAC "
              f"samples in the last pass; error {r['error_mm']:.3f} mm against the truth; matrix {r['digest']}"
              f"; {len(up.outcome.warnings)} warning(s){extra}")
