"""Rule acquire_paper_tracking: the dataset's session re-rendered with the paper-like camera
set-up (same seed; probe poses drawn with the dataset's own configuration, so the
ultrasound images are the same and only the tracking differs)."""
from pathlib import Path

import yaml

from planecal.pipeline.jobs import job
from planecal.simulate import simulate_session
from planecal.simulate.config import load_config, merge_config

with job(snakemake, "acquire_paper_tracking") as log:
    base = snakemake.params.config
    base_cfg = yaml.safe_load(Path(base).read_text()) if base else {}
    over = yaml.safe_load(Path(snakemake.params.overrides).read_text()) or {}
    variant = merge_config(load_config(base_cfg), over, where=str(snakemake.params.overrides))
    out = Path(snakemake.output[0]).parent
    simulate_session(out, seed=int(snakemake.params.seed), config=variant, pose_config=base_cfg, force=True)
    log.info("paper-tracking session written to %s", out)
