"""Rule trust_report: diagnostics of the all-frame calibrations, and the coverage of the stated
uncertainty against ground truth (simulated datasets)."""
import json
from pathlib import Path

from planecal.calibration import Calibration
from planecal.dataset import load, load_ground_truth
from planecal.io.atomic import write_text
from planecal.pipeline.jobs import job
from planecal.study.coverage import COVERAGE_COLUMNS, coverage_markdown, coverage_table
from planecal.study.trials import read_rows, write_rows
from planecal.trust.report import diagnostics_markdown

with job(snakemake, "trust_report") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    cal_all = json.loads(Path(snakemake.input.calibration).read_text())
    write_text(snakemake.output.diagnostics, diagnostics_markdown(cal_all["sequences"], ds.name))
    rows = read_rows(snakemake.input.trials)
    if (ds.root / "ground_truth.yaml").exists():
        truth = Calibration.from_dict(load_ground_truth(ds.root)["calibration"])
        table = coverage_table(rows, truth, tuple(ds.ultrasound.image_size))
        md = coverage_markdown(table, ds.name)
    else:
        table = []
        md = f"# Uncertainty coverage: {ds.name}\n\nNo ground truth for this dataset: coverage is measured on simulated datasets only.\n"
    log.info("coverage over %d (sequence, N) groups", len(table))
    write_rows(snakemake.output.coverage_csv, table, COVERAGE_COLUMNS)
    write_text(snakemake.output.coverage_md, md)
