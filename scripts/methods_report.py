"""Rule methods_report: every method's errors against ground truth and PRA, per trial
(methods.csv), and fig_methods.png."""
import json
from pathlib import Path

from planecal.calibration import Calibration
from planecal.dataset import load, load_ground_truth
from planecal.io.atomic import atomic_path
from planecal.pipeline.jobs import job
from planecal.study.evaluate import sound_speed_correction, validation_points
from planecal.study.figures import figure_methods
from planecal.study.methods import METHOD_COLUMNS, method_rows, summary_lines
from planecal.study.trials import read_rows, write_rows
from planecal.tracking import TrackingResult

with job(snakemake, "methods_report") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    gt = load_ground_truth(ds.root) if (ds.root / "ground_truth.yaml").exists() else None
    truth = Calibration.from_dict(gt["calibration"]) if gt else None
    ev = snakemake.params.evaluation
    correction = sound_speed_correction(ds, ev.get("speed_of_sound_correction", "scanline"), ev.get("speed_of_sound_axes", "both"))
    pts = validation_points(ds, TrackingResult.load(snakemake.input.tracking), json.loads(Path(snakemake.input.wires).read_text()),
                            gt, geometry=correction.geometry)
    est = [r for f in snakemake.input.estimates for r in read_rows(f)]
    rows = method_rows(est, pts, correction, truth, tuple(ds.ultrasound.image_size))
    for line in summary_lines(rows):
        log.info("%s", line)
    write_rows(snakemake.output.csv, rows, METHOD_COLUMNS)
    with atomic_path(snakemake.output.fig) as tmp:
        figure_methods(rows, tmp, title=f"Methods on the same trials: {ds.name}")
