"""Rule trials: for one N, the configured number of trials on every sequence."""
from planecal.estimation.options import CalibrationOptions
from planecal.measurements import load_measurements
from planecal.pipeline.jobs import Progress, job
from planecal.study.options import TrialsOptions
from planecal.study.trials import TIME_COLUMNS, dataset_trials, write_rows

with job(snakemake, "trials"):
    rows = dataset_trials(load_measurements(snakemake.input.measurements), snakemake.wildcards.dataset,
                          int(snakemake.wildcards.n), TrialsOptions.from_config(snakemake.params.trials),
                          options=CalibrationOptions.from_config(snakemake.params.calibration), progress=Progress)
    write_rows(snakemake.output[0], rows)
    write_rows(snakemake.output.time, [r for r in rows if r["status"] != "skipped"], TIME_COLUMNS)
