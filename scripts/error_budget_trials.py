"""Rule error_budget_base_trials: the session's own trials at the budget's N (the main
study's rows where it ran that N, the same trials otherwise)."""

from planecal.estimation.options import CalibrationOptions
from planecal.estimation.procedure import primary_sequence
from planecal.measurements.plane_lines import load_measurements
from planecal.pipeline.jobs import job
from planecal.study import error_budget as eb
from planecal.study.trials import TRIAL_COLUMNS, read_rows, run_trials, write_rows

with job(snakemake, "error_budget_base_trials") as log:
    p = eb.ErrorBudgetOptions.from_config(snakemake.params.budget)
    count = p.trials
    seed = int(snakemake.params.trials["seed"])
    options = CalibrationOptions.from_config(snakemake.params.calibration)
    meas = load_measurements(snakemake.input.measurements)
    seq = primary_sequence(meas)
    have = {}
    for f in snakemake.input.main:
        for r in read_rows(f):
            if r["sequence"] == seq and r["trial"] != "" and int(r["trial"]) < count:
                have.setdefault(int(r["n_frames"]), []).append(r)
    rows = []
    for n in p.n_frames:
        n = int(n)
        if n in have and len(have[n]) >= min(count, int(snakemake.params.trials["count"])):
            rows += have[n]
            log.info("N=%d: %d trials reused from the main study", n, len(have[n]))
        else:
            rows += run_trials(meas[seq], snakemake.wildcards.dataset, n, count, seed, options=options)
            log.info("N=%d: %d trials run", n, count)
    write_rows(snakemake.output[0], rows, TRIAL_COLUMNS)
