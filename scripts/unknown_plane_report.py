"""Rule unknown_plane_report: summary (Markdown), spacing against nominal, repeatability figure."""
import json
from pathlib import Path

from planecal.dataset import load
from planecal.io.atomic import write_json, write_text
from planecal.pipeline.jobs import job
from planecal.unknown_plane.report import dataset_spacing, repeatability_figure, summary_markdown

with job(snakemake, "unknown_plane_report"):
    ds = load(Path(snakemake.input.dataset).parent)
    doc = json.loads(Path(snakemake.input.calibration).read_text())
    rep = json.loads(Path(snakemake.input.repeatability).read_text())
    spacing = dataset_spacing(ds, doc, rep)
    write_json(snakemake.output.spacing, spacing)
    write_text(snakemake.output.summary, summary_markdown(doc, rep, spacing, spacing["reading"]))
    repeatability_figure(snakemake.output.figure, rep, doc, ds.ultrasound.nominal_spacing_mm)
