"""Rule methods: for one N, every method on the primary sequence's trials (same frames,
same candidates, same RANSAC seeds as the trials rule)."""
from pathlib import Path

from planecal.dataset import load, load_ground_truth
from planecal.estimation.options import CalibrationOptions
from planecal.measurements.plane_lines import load_measurements
from planecal.pipeline.jobs import job
from planecal.study.methods import ESTIMATE_COLUMNS, dataset_methods
from planecal.study.rows import read_rows, write_rows

with job(snakemake, "methods"):
    ds = load(Path(snakemake.input.dataset).parent)
    gt = load_ground_truth(ds.root) if (ds.root / "ground_truth.yaml").exists() else None
    est = dataset_methods(load_measurements(snakemake.input.measurements), read_rows(snakemake.input.trials),
                          read_rows(snakemake.input.time), gt, options=CalibrationOptions.from_config(snakemake.params.calibration))
    write_rows(snakemake.output[0], est, ESTIMATE_COLUMNS)
