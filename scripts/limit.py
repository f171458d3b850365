"""Rule limit: the Cramer-Rao bound per N beside the trials' errors against ground truth."""
import json
from pathlib import Path

from planecal.dataset import load, load_ground_truth
from planecal.imaging.model import dataset_estimate_speed
from planecal.io.atomic import write_json
from planecal.pipeline.jobs import job
from planecal.study.limit import LIMIT_COLUMNS, limit_study, plot_limit
from planecal.study.rows import read_rows, write_rows
from planecal.tracking import TrackingResult

with job(snakemake, "limit"):
    ds = load(Path(snakemake.input.dataset).parent)
    rows, noise, image_map, title = limit_study(ds, load_ground_truth(ds.root), TrackingResult.load(snakemake.input.tracking),
                                                json.loads(Path(snakemake.input.segments).read_text()),
                                                read_rows(snakemake.input.trials),
                                                estimate_speed=dataset_estimate_speed(ds, snakemake.params.imaging_kind))
    write_rows(snakemake.output.csv, rows, LIMIT_COLUMNS)
    write_json(snakemake.output.noise, noise)
    plot_limit(rows, snakemake.output.fig, title, image_map)
