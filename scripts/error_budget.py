"""Rule error_budget: PRA per N with one error source at a time moved towards the paper's."""
import json
from pathlib import Path

from planecal.dataset import load, load_ground_truth
from planecal.estimation.options import CalibrationOptions
from planecal.evaluation.options import EvaluationOptions
from planecal.imaging.model import dataset_estimate_speed
from planecal.measurements.plane_lines import load_measurements
from planecal.pipeline.jobs import job
from planecal.study import error_budget as eb
from planecal.study.options import TrialsOptions
from planecal.study.rows import read_rows, write_rows
from planecal.study.tables import PAPER_TOTALS
from planecal.tracking import TrackingResult


def read_session(ds_yaml, tracking, wires, segments, measurements):
    ds = load(Path(ds_yaml).parent)
    return ds, eb.budget_session(ds, load_ground_truth(ds.root), TrackingResult.load(tracking), json.loads(Path(wires).read_text()),
                                 json.loads(Path(segments).read_text()), load_measurements(measurements))


with job(snakemake, "error_budget") as log:
    inp, name = snakemake.input, snakemake.wildcards.dataset
    budget = eb.ErrorBudgetOptions.from_config(snakemake.params.budget)
    ds, session = read_session(inp.dataset, inp.tracking, inp.wires, inp.segments, inp.measurements)
    paper_tracking = read_session(inp.pt_dataset, inp.pt_tracking, inp.pt_wires, inp.pt_segments, inp.pt_measurements)[1] \
        if budget.full else None
    options = CalibrationOptions.from_config(snakemake.params.calibration)
    corrections = eb.budget_corrections(ds, EvaluationOptions.from_config(snakemake.params.evaluation),
                                        dataset_estimate_speed(ds, options.imaging.kind))
    rows = eb.error_budget_rows(session, read_rows(inp.trials), name, corrections,
                                budget=budget, seed=TrialsOptions.from_config(snakemake.params.trials).seed,
                                options=options, paper_tracking=paper_tracking)
    write_rows(snakemake.output.csv, rows, eb.BUDGET_COLUMNS)
    eb.plot_budget(rows, snakemake.output.fig, PAPER_TOTALS if snakemake.params.paper else None, eb.budget_title(name, budget))
    log.info("wrote %d rows", len(rows))
