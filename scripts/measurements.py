"""Rule measurements: join tracked planes and candidate segments per sequence."""
import json
from pathlib import Path

from planecal.candidate_prior import PriorParams, sequence_geometry
from planecal.dataset import load
from planecal.jobs import job
from planecal.measurements import build_measurements, save_measurements
from planecal.tracking import TrackingResult

with job(snakemake, "measurements") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    tracking = TrackingResult.load(snakemake.input.tracking)
    segments = json.loads(Path(snakemake.input.segments).read_text())["sequences"]
    prior = PriorParams.from_config(snakemake.params.prior)
    geometry = sequence_geometry(ds, next(iter(ds.sequences)))
    meas = build_measurements(tracking, segments, {k: ds.sequence_kind(k) for k in ds.sequences},
                              geometry=geometry, prior=prior)
    for m in meas.values():
        n_c = sum(len(f.segments) for f in m.frames)
        n_d = sum(int(f.demoted.sum()) for f in m.frames)
        log.info("%s (%s): %d frames, %d candidates (%d demoted by the physics prior), %d dropped",
                 m.name, m.kind, len(m.frames), n_c, n_d, len(m.dropped))
    save_measurements(snakemake.output[0], meas)
