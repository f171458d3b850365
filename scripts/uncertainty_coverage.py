"""Rule uncertainty_coverage: the coverage of the trials' stated uncertainty against ground
truth (simulated datasets; a note without ground truth)."""
from pathlib import Path

from planecal.dataset import load, load_ground_truth
from planecal.imaging.model import dataset_estimate_speed
from planecal.io.atomic import write_text
from planecal.pipeline.jobs import job
from planecal.study.coverage import COVERAGE_COLUMNS, dataset_coverage
from planecal.study.rows import read_rows, write_rows

with job(snakemake, "uncertainty_coverage") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    gt = load_ground_truth(ds.root) if (ds.root / "ground_truth.yaml").exists() else None
    table, md = dataset_coverage(read_rows(snakemake.input.trials), ds, gt,
                                 dataset_estimate_speed(ds, snakemake.params.imaging_kind))
    log.info("coverage over %d (sequence, N) groups", len(table))
    write_rows(snakemake.output.coverage_csv, table, COVERAGE_COLUMNS)
    write_text(snakemake.output.coverage_md, md)
