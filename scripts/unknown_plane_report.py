"""Rule unknown_plane_report: summary (Markdown), spacing against nominal, repeatability figure."""
import json
from pathlib import Path

from planecal.dataset import load
from planecal.io.atomic import write_json, write_text
from planecal.pipeline.jobs import job
from planecal.unknown_plane.report import repeatability_figure, spacing_comparison, spacing_reading, summary_markdown

with job(snakemake, "unknown_plane_report"):
    ds = load(Path(snakemake.input.dataset).parent)
    doc = json.loads(Path(snakemake.input.calibration).read_text())
    rep = json.loads(Path(snakemake.input.repeatability).read_text())
    sos = ds.speed_of_sound
    spacing = spacing_comparison(doc, rep, ds.ultrasound.nominal_spacing_mm, c_scanner=sos.scanner,
                                 c_medium=sos.calibration_medium, image_size=ds.ultrasound.image_size)
    spacing["reading"] = spacing_reading(spacing)
    write_json(snakemake.output.spacing, spacing)
    write_text(snakemake.output.summary, summary_markdown(doc, rep, spacing, spacing["reading"]))
    repeatability_figure(snakemake.output.figure, rep, doc, ds.ultrasound.nominal_spacing_mm)
