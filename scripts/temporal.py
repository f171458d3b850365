"""Rule temporal: the tracker lag of one pair of PLUS streams (lag.json and lag.png)."""
from planecal.pipeline.datasets import TemporalOptions
from planecal.pipeline.jobs import Progress, job
from planecal.temporal.driver import run_temporal, summary, summary_details

with job(snakemake, "temporal") as log:
    entry = TemporalOptions.from_config(snakemake.params.entry)
    doc, _ = run_temporal(snakemake.input.video, snakemake.input.tracker, snakemake.output.json,
                          transform=entry.transform, max_lag_s=entry.max_lag_s, progress=Progress(what="line detection"))
    log.info(summary(doc))
    for line in summary_details(doc):
        log.info(line)
    for w in doc["warnings"]:
        log.warning("temporal calibration: %s", w)
