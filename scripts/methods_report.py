"""Rule methods_report: every method's errors against ground truth and PRA, per trial
(methods.csv), and fig_methods.png."""
import json
from pathlib import Path

from planecal.dataset import load, load_ground_truth
from planecal.evaluation.options import EvaluationOptions
from planecal.io.atomic import atomic_path
from planecal.pipeline.jobs import job
from planecal.study.figures import figure_methods
from planecal.study.methods import METHOD_COLUMNS, dataset_method_rows
from planecal.study.rows import read_rows, write_rows
from planecal.tracking import TrackingResult

with job(snakemake, "methods_report"):
    ds = load(Path(snakemake.input.dataset).parent)
    gt = load_ground_truth(ds.root) if (ds.root / "ground_truth.yaml").exists() else None
    rows = dataset_method_rows(ds, TrackingResult.load(snakemake.input.tracking), json.loads(Path(snakemake.input.wires).read_text()),
                               [r for f in snakemake.input.estimates for r in read_rows(f)], gt,
                               EvaluationOptions.from_config(snakemake.params.evaluation),
                               imaging_kind=snakemake.params.imaging_kind)
    write_rows(snakemake.output.csv, rows, METHOD_COLUMNS)
    with atomic_path(snakemake.output.fig) as tmp:
        figure_methods(rows, tmp, title=f"Methods on the same trials: {ds.name}")
