"""Rule acquire: simulate a session into data/<dataset>/ (the embedded default)."""
from pathlib import Path

from planecal.pipeline.jobs import job
from planecal.simulate import simulate_session

with job(snakemake, "acquire") as log:  # `snakemake` is injected by Snakemake
    out = Path(snakemake.output[0]).parent
    simulate_session(out, seed=int(snakemake.params.seed), config=snakemake.params.config, force=True)
    log.info("simulated session written to %s", out)
