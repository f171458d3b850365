"""Rule rerun_stage: one stage's intermediate results as a Rerun recording (any dataset kind:
the calibration is ``calibration_all.json`` of a known plane or the document of an unknown one)."""
import json
from pathlib import Path

from planecal.dataset import load
from planecal.evaluation.options import EvaluationOptions
from planecal.pipeline.jobs import job
from planecal.pipeline.rerun_log import RerunOptions, log_stage
from planecal.study.rows import read_rows
from planecal.tracking import TrackingResult

with job(snakemake, f"rerun {snakemake.wildcards.stage}"):
    inp = snakemake.input

    def read(key, how=lambda p: json.loads(Path(p).read_text())):
        return how(inp[key]) if key in inp.keys() else None

    meas = read("measurements")
    dropped = {k: m.get("dropped", []) for k, m in meas["sequences"].items()} if meas else None
    log_stage(snakemake.wildcards.stage, snakemake.output[0], load(Path(inp.dataset).parent), TrackingResult.load(inp.tracking),
              calibration=read("calibration"), segments=read("segments"), wires=read("wires"), dropped=dropped,
              trials=read("trials", read_rows), options=RerunOptions.from_config(snakemake.params.rerun),
              evaluation=EvaluationOptions.from_config(snakemake.params.evaluation))
