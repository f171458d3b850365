"""Rule rerun_stage: one stage's intermediate results as a Rerun recording."""
import json
from pathlib import Path

from planecal.dataset import load
from planecal.pipeline import rerun_log as rd
from planecal.pipeline.jobs import job
from planecal.tracking import TrackingResult

with job(snakemake, f"rerun {snakemake.wildcards.stage}"):
    inp, stage = snakemake.input, snakemake.wildcards.stage
    ds = load(Path(inp.dataset).parent)
    tracking = TrackingResult.load(inp.tracking)
    max_frames = int(snakemake.params.max_frames)
    rec = rd.recording(ds.name, snakemake.output[0])
    if stage == "tracking":
        rec.send_blueprint(rd.blueprint(list(ds.sequences)))
        rd.log_tracking(rec, ds, tracking, max_frames)
    else:
        cal = json.loads(Path(inp.calibration).read_text())
        if stage == "segmentation":
            rd.log_segmentation(rec, ds, json.loads(Path(inp.segments).read_text()), json.loads(Path(inp.wires).read_text()),
                                tracking, cal, max_frames)
        elif stage == "calibration":
            rd.log_calibration(rec, ds, tracking, cal, max_frames)
        else:
            from planecal.study.evaluate import sound_speed_correction
            from planecal.study.trials import read_rows

            ev = snakemake.params.evaluation
            corr = sound_speed_correction(ds, ev["speed_of_sound_correction"], ev["speed_of_sound_axes"])
            rd.log_evaluation(rec, ds, tracking, json.loads(Path(inp.wires).read_text()), cal, read_rows(inp.trials), corr)
    rec.flush()
