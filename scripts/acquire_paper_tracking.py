"""Rule acquire_paper_tracking: the dataset's session re-rendered with the paper-like camera
set-up (planecal.study.error_budget.render_paper_tracking)."""
from pathlib import Path

from planecal.pipeline.jobs import job
from planecal.study.error_budget import render_paper_tracking

with job(snakemake, "acquire_paper_tracking") as log:
    out = Path(snakemake.output[0]).parent
    render_paper_tracking(out, int(snakemake.params.seed), snakemake.params.config, snakemake.params.overrides)
    log.info("paper-tracking session written to %s", out)
