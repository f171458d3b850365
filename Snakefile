# planecal: single-plane calibration of freehand 3D ultrasound, end to end.
#   snakemake --cores 2            every dataset under data/ (and the simulated default)
#   snakemake --cores 2 --report report.html
from snakemake.utils import min_version, validate

min_version("9.0")


configfile: "config/config.yaml"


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


rule all:
    input:
        all_outputs(),
        temporal_outputs(),
    default_target: True
