"""Rule debug_recording: the stages' recordings merged into reports/<dataset>/debug.rrd."""
from planecal.pipeline.jobs import job
from planecal.pipeline.rerun_log import RerunOptions, merge_recordings

with job(snakemake, "debug_recording") as log:
    log.info("%s", merge_recordings(snakemake.input, snakemake.output[0],
                                    analytics=RerunOptions.from_config(snakemake.params.rerun).analytics))
