"""Rule error_budget_base_trials: the session's own trials at the budget's N (the main
study's rows where it ran that N, the same trials otherwise)."""
from planecal.estimation.options import CalibrationOptions
from planecal.estimation.procedure import primary_sequence
from planecal.measurements.plane_lines import load_measurements
from planecal.pipeline.jobs import job
from planecal.study.error_budget import ErrorBudgetOptions, budget_base_trials
from planecal.study.options import TrialsOptions
from planecal.study.rows import TRIAL_COLUMNS, read_rows, write_rows

with job(snakemake, "error_budget_base_trials"):
    meas = load_measurements(snakemake.input.measurements)
    rows = budget_base_trials(meas[primary_sequence(meas)], snakemake.wildcards.dataset,
                              [r for f in snakemake.input.main for r in read_rows(f)],
                              budget=ErrorBudgetOptions.from_config(snakemake.params.budget),
                              trials=TrialsOptions.from_config(snakemake.params.trials),
                              options=CalibrationOptions.from_config(snakemake.params.calibration))
    write_rows(snakemake.output[0], rows, TRIAL_COLUMNS)
