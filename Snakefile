# planecal: single-plane calibration of freehand 3D ultrasound, end to end (docs/pipeline.md).
#   snakemake --cores 2            every dataset under data/ (and the simulated default)
#   snakemake --cores 2 --report report.html
from snakemake.utils import min_version, validate

from planecal.pipeline.config import check_config_files

min_version("9.0")


configfile: "config/config.yaml"


# Before validate: a misspelt key gets one line naming the file, the key and the nearest valid
# key (validate would print the whole schema); duplicates and .nan, which Snakemake's loading
# lets through, are refused too.
check_config_files(workflow.configfiles)


validate(config, "workflow/schemas/config.schema.yaml")


include: "workflow/rules/common.smk"
include: "workflow/rules/acquire.smk"
include: "workflow/rules/track.smk"
include: "workflow/rules/segment.smk"
include: "workflow/rules/calibrate.smk"
include: "workflow/rules/evaluate.smk"
include: "workflow/rules/report.smk"
include: "workflow/rules/methods.smk"
include: "workflow/rules/limit.smk"
include: "workflow/rules/error_budget.smk"
include: "workflow/rules/unknown_plane.smk"
include: "workflow/rules/temporal.smk"


# The run's summary: the datasets skipped (before any job, or refused by one of their jobs)
# with their reasons; exit status 3 when there are any and nothing else failed (docs/pipeline.md).
onsuccess:
    finish_run(False)


onerror:
    finish_run(True)


rule all:
    input:
        dataset_targets(),
        temporal_targets(),
    default_target: True
