"""Rule trials: for one N, the configured number of trials on every sequence."""
from planecal.estimation.options import CalibrationOptions
from planecal.measurements import load_measurements
from planecal.pipeline.jobs import Progress, job
from planecal.study.trials import TIME_COLUMNS, run_trials, write_rows

with job(snakemake, "trials") as log:
    n = int(snakemake.wildcards.n)
    p_t = snakemake.params.trials
    options = CalibrationOptions.from_config(snakemake.params.calibration)
    meas = load_measurements(snakemake.input.measurements)
    rows = []
    for name, m in meas.items():
        prog = Progress(int(p_t["count"]), f"trials {name} N={n}")
        rows += run_trials(m, snakemake.wildcards.dataset, n, int(p_t["count"]), int(p_t["seed"]), options=options,
                           progress=prog)
    failed = [r for r in rows if r["status"] == "failed"]
    for r in rows:
        if r["status"] in ("skipped", "refused"):
            log.warning("%s N=%s #%s %s: %s", r["sequence"], n, r["trial"], r["status"], r["reason"])
    for r in failed:
        log.warning("trial %s N=%s #%s failed: %s", r["sequence"], n, r["trial"], r["reason"])
    log.info("%d trials, %d failed, %d refused", len(rows), len(failed), sum(r["status"] == "refused" for r in rows))
    write_rows(snakemake.output[0], rows)
    write_rows(snakemake.output.time, [r for r in rows if r["status"] != "skipped"], TIME_COLUMNS)
