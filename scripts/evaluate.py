"""Rule evaluate: PRA / reprojection per trial and validation point; errors vs the
all-frame calibration and, for simulated datasets, vs ground truth."""
import json
from pathlib import Path

from planecal.dataset import load, load_ground_truth
from planecal.evaluation.options import EvaluationOptions
from planecal.pipeline.jobs import job
from planecal.study.evaluate import POINT_COLUMNS, evaluate_dataset
from planecal.study.rows import read_rows, write_rows
from planecal.tracking import TrackingResult

with job(snakemake, "evaluate"):
    inp = snakemake.input
    ds = load(Path(inp.dataset).parent)
    gt = load_ground_truth(ds.root) if (ds.root / "ground_truth.yaml").exists() else None
    trial_rows, point_rows, columns = evaluate_dataset(
        ds, TrackingResult.load(inp.tracking), json.loads(Path(inp.wires).read_text()),
        json.loads(Path(inp.calibration).read_text()), [r for f in inp.trials for r in read_rows(f)], gt,
        EvaluationOptions.from_config(snakemake.params.evaluation))
    write_rows(snakemake.output.trials, trial_rows, columns)
    write_rows(snakemake.output.points, point_rows, POINT_COLUMNS)
