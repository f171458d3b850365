"""Rule trust_report: the diagnostics of the all-frame calibrations (diagnostics.md)."""
import json
from pathlib import Path

from planecal.dataset import load
from planecal.io.atomic import write_text
from planecal.pipeline.jobs import job
from planecal.trust.report import diagnostics_markdown

with job(snakemake, "trust_report"):
    ds = load(Path(snakemake.input.dataset).parent)
    cal_all = json.loads(Path(snakemake.input.calibration).read_text())
    write_text(snakemake.output.diagnostics, diagnostics_markdown(cal_all["sequences"], ds.name))
