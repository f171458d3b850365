"""Rule measurements: join tracked planes and candidate segments per sequence."""
import json
from pathlib import Path

from planecal.dataset import load
from planecal.measurements import PriorOptions, dataset_measurements, save_measurements
from planecal.pipeline.jobs import job
from planecal.tracking import TrackingResult

with job(snakemake, "measurements") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    tracking = TrackingResult.load(snakemake.input.tracking)
    segments = json.loads(Path(snakemake.input.segments).read_text())["sequences"]
    meas = dataset_measurements(ds, tracking, segments, prior=PriorOptions.from_config(snakemake.params.prior))
    for m in meas.values():
        n_c = sum(len(f.segments) for f in m.frames)
        n_d = sum(int(f.demoted.sum()) for f in m.frames)
        log.info("%s (%s): %d frames, %d candidates (%d demoted by the physics prior), %d dropped",
                 m.name, m.kind, len(m.frames), n_c, n_d, len(m.dropped))
    save_measurements(snakemake.output[0], meas)
