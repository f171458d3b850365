"""The sessions the calibration benchmarks run on.

:func:`default_session`: the pipeline's default simulated session (``sim_default``, seed 0), read
from ``results/sim_default/measurements.json`` when the pipeline has built it, else built here with
the pipeline's steps (simulate, track, segment, join) and cached. :func:`synthetic_session`:
sessions of any size at the measurement level (no images), for how the cost grows with frames
and candidates.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from planecal.measurements.plane_lines import FrameMeasurements, SequenceMeasurements, load_measurements
from planecal.simulate.instances import realistic_instance, wrong_line

#: Where the pipeline writes the default session's measurements (relative to the working directory).
PIPELINE_MEASUREMENTS = Path("results/sim_default/measurements.json")


def default_session(cache_dir, *, log=print) -> tuple[dict, str]:
    """The default session's measurements and where they came from.

    ``results/sim_default/measurements.json`` (the pipeline's) when it exists, else
    ``cache_dir/measurements.json`` built earlier, else built now into ``cache_dir`` from the
    simulator with the pipeline's default configuration (about a minute of CPU on one core, plus
    rendering).
    """
    if PIPELINE_MEASUREMENTS.exists():
        return load_measurements(PIPELINE_MEASUREMENTS), f"{PIPELINE_MEASUREMENTS} (the pipeline's)"
    cache_dir = Path(cache_dir)
    cached = cache_dir / "measurements.json"
    if cached.exists():
        return load_measurements(cached), f"{cached} (built by an earlier benchmark run)"
    from planecal.dataset import load
    from planecal.measurements import PriorOptions, dataset_measurements, save_measurements
    from planecal.segmentation.driver import segment_dataset
    from planecal.simulate import simulate_session
    from planecal.tracking import track_dataset

    log(f"building the default session (sim_default, seed 0) into {cache_dir}: simulate, track, segment, join ...")
    t0 = time.perf_counter()
    data = simulate_session(cache_dir / "sim_default", seed=0, force=True)
    ds = load(data)
    tracking = track_dataset(ds)
    segments = json.loads(json.dumps(segment_dataset(ds, {})))["sequences"]
    meas = dataset_measurements(ds, tracking, segments, prior=PriorOptions())
    save_measurements(cached, meas)
    took = time.perf_counter() - t0
    log(f"built in {took:.0f} s")
    return meas, f"{cached} (built now in {took:.0f} s)"


def synthetic_session(rng: np.random.Generator, n_frames: int, candidates_per_frame: int = 1, *,
                      points_per_line: int = 400, point_noise_px: float = 0.5, tracking_px: float = 0.3,
                      name: str = "synthetic") -> SequenceMeasurements:
    """A single-plane session at the measurement level (no images).

    Probe poses and the true calibration of :func:`planecal.simulate.instances.realistic_instance`;
    per frame the true line's echo points (``points_per_line``, a point scatter of
    ``point_noise_px`` and a whole-line offset of ``tracking_px``, as tracking error moves it) and
    ``candidates_per_frame - 1`` wrong candidates (:func:`~planecal.simulate.instances.wrong_line`)
    with points of their own. The default session has ~440 echo points per line and 1-4
    candidates per frame.
    """
    inst = realistic_instance(rng, n_frames=n_frames)
    frames = []
    t = np.linspace(0.0, 1.0, points_per_line)[:, None]
    for f in range(n_frames):
        k = int(np.flatnonzero(inst.frames == f)[0])
        seg, plane = inst.segments[k], inst.planes[k]
        line = inst.truth.plane_to_image_line(plane)
        segs = [seg] + [wrong_line(rng, line, (640, 480)) for _ in range(candidates_per_frame - 1)]
        pts = []
        for s in segs:
            d = (s[1] - s[0]) / np.linalg.norm(s[1] - s[0])
            nrm = np.array([-d[1], d[0]])
            off = rng.normal(scale=tracking_px) + rng.normal(scale=point_noise_px, size=(points_per_line, 1))
            pts.append(s[0] + t * (s[1] - s[0]) + off * nrm)
        order = rng.permutation(len(segs))  # the true line is not always the first candidate
        frames.append(FrameMeasurements(id=f, planes=plane[None], segments=np.array(segs)[order],
                                        scores=np.ones(len(segs)), points=[pts[i] for i in order]))
    return SequenceMeasurements(name=name, kind="single_plane", frames=frames, image_size=(640.0, 480.0))
