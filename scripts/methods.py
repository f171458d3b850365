"""Rule methods: for one N, every method on the primary sequence's trials (same frames,
same candidates, same RANSAC seeds as the trials rule)."""
from collections import Counter
from pathlib import Path

from planecal.dataset import load, load_ground_truth
from planecal.estimation.options import CalibrationOptions
from planecal.estimation.procedure import primary_sequence
from planecal.measurements.plane_lines import load_measurements
from planecal.pipeline.jobs import job
from planecal.study.methods import ESTIMATE_COLUMNS, estimate_methods, true_candidates
from planecal.study.trials import read_rows, write_rows

with job(snakemake, "methods") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    meas = load_measurements(snakemake.input.measurements)
    primary = primary_sequence(meas)
    rows = [r for r in read_rows(snakemake.input.trials) if r["sequence"] == primary]
    times = {int(r["trial"]): float(r["time_ms"]) for r in read_rows(snakemake.input.time) if r["sequence"] == primary}
    # ground truth (simulated datasets) only tells the oracle methods which candidates are true
    gt = load_ground_truth(ds.root) if (ds.root / "ground_truth.yaml").exists() else None
    oracle = true_candidates(meas[primary], gt.get("sequences", {}).get(primary)) if gt else None
    if oracle is not None:
        log.info("%s: %d of %d candidate-plane pairs on the true echo", primary, sum(oracle.values()), len(oracle))
    options = CalibrationOptions.from_config(snakemake.params.calibration)
    est = estimate_methods(meas[primary], rows, oracle=oracle, options=options, times=times)
    failed = Counter(e["method"] for e in est if e["status"] != "ok")
    for m, k in sorted(failed.items()):
        log.warning("%s N=%s: %d trials failed, e.g. %s", m, snakemake.wildcards.n, k,
                    next(e["reason"] for e in est if e["method"] == m and e["status"] != "ok"))
    write_rows(snakemake.output[0], est, ESTIMATE_COLUMNS)
