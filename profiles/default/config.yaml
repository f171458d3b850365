# The defaults of `snakemake` in this repository (Snakemake reads profiles/default beside the
# Snakefile; another profile given with --workflow-profile replaces it: keep keep-going there).
# keep-going: a job that refuses its dataset (a file the dry run could not check, a calibration
# the data do not determine) skips that dataset, and the others run to the end; the run's
# summary lists the skipped datasets and it exits with status 3 (docs/pipeline.md).
keep-going: true
