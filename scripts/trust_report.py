"""Rule trust_report: the diagnostics of a dataset's calibrations (diagnostics.md): every
sequence's all-frame calibration (calibration_all.json), or the document of a plane unknown."""
import json
from pathlib import Path

from planecal.dataset import load
from planecal.io.atomic import write_text
from planecal.pipeline.jobs import job
from planecal.pipeline.rerun_draw import calibration_entries
from planecal.trust.report import diagnostics_markdown

with job(snakemake, "trust_report"):
    ds = load(Path(snakemake.input.dataset).parent)
    _, sequences = calibration_entries(json.loads(Path(snakemake.input.calibration).read_text()))
    write_text(snakemake.output.diagnostics, diagnostics_markdown(sequences, ds.name))
