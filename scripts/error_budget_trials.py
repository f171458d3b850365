"""Rule error_budget_base_trials: the session's own trials at the budget's N (the main
study's rows where it ran that N, the same trials otherwise)."""
from pathlib import Path

from planecal.dataset import load
from planecal.jobs import job
from planecal.measurements import load_measurements
from planecal.procedure import options_from_config, primary_sequence
from planecal.study import error_budget as eb
from planecal.study.trials import TRIAL_COLUMNS, read_rows, run_trials, write_rows

with job(snakemake, "error_budget_base_trials") as log:
    p = {**eb.DEFAULTS, **(snakemake.params.budget or {})}
    count = int(p["full_count"] if p.get("full") else p["count"])
    seed = int(snakemake.params.trials["seed"])
    options = options_from_config(snakemake.params.ransac, snakemake.params.refine, snakemake.params.competing,
                                  snakemake.params.diagnostics, dataset=load(Path(snakemake.input.dataset).parent))
    options["ransac_seed"] = options.pop("seed", 0)
    meas = load_measurements(snakemake.input.measurements)
    seq = primary_sequence(meas)
    have = {}
    for f in snakemake.input.main:
        for r in read_rows(f):
            if r["sequence"] == seq and r["trial"] != "" and int(r["trial"]) < count:
                have.setdefault(int(r["n_frames"]), []).append(r)
    rows = []
    for n in p["n_frames"]:
        n = int(n)
        if n in have and len(have[n]) >= min(count, int(snakemake.params.trials["count"])):
            rows += have[n]
            log.info("N=%d: %d trials reused from the main study", n, len(have[n]))
        else:
            rows += run_trials(meas[seq], snakemake.wildcards.dataset, n, count, seed, **options)
            log.info("N=%d: %d trials run", n, count)
    write_rows(snakemake.output[0], rows, TRIAL_COLUMNS)
