"""Rule evaluate: PRA / reprojection per trial and validation point; errors vs the
all-frame calibration and, for simulated datasets, vs ground truth."""
import json
from pathlib import Path

from planecal.calibration import Calibration
from planecal.dataset import load, load_ground_truth
from planecal.errors import DatasetError
from planecal.estimation.procedure import CalibrationOutcome
from planecal.evaluation.bands import as_bands, band_columns
from planecal.pipeline.jobs import job
from planecal.study.evaluate import POINT_COLUMNS, evaluate_trials, sound_speed_correction, validation_points
from planecal.study.trials import TRIAL_COLUMNS, read_rows, write_rows
from planecal.tracking import TrackingResult

with job(snakemake, "evaluate") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    tracking = TrackingResult.load(snakemake.input.tracking)
    wires = json.loads(Path(snakemake.input.wires).read_text())
    cal_all = json.loads(Path(snakemake.input.calibration).read_text())
    gt = load_ground_truth(ds.root) if (ds.root / "ground_truth.yaml").exists() else None
    truth = Calibration.from_dict(gt["calibration"]) if gt else None
    own = {k: CalibrationOutcome.from_dict(v).calibration for k, v in cal_all["sequences"].items()}
    refs = {"own": own, "common": own[cal_all["primary"]]}
    rows = [r for f in snakemake.input.trials for r in read_rows(f)]
    ev = snakemake.params.evaluation
    bands = as_bands(ev["depth_bands_mm"])
    axes = ev["speed_of_sound_axes"]
    method = ev["speed_of_sound_correction"]
    correction = sound_speed_correction(ds, method, axes)
    if correction.geometry is not None:
        log.info("scan geometry from the fan mask: %s", correction.geometry.to_dict())
    pts = validation_points(ds, tracking, wires, gt, geometry=correction.geometry)
    log.info("%d validation points from %d frames; depth from the probe face %.1f-%.1f mm", len(pts),
             len(set(pts.frame.tolist())), *((pts.depth_mm.min(), pts.depth_mm.max()) if len(pts) else (0, 0)))
    try:  # the other method, for comparison (pra_alt_mm), where it can be built
        alternative = sound_speed_correction(ds, "scale" if method != "scale" else "scanline", axes)
    except DatasetError as exc:
        log.info("no alternative speed-of-sound correction: %s", exc)
        alternative = None
    trial_rows, point_rows = evaluate_trials(
        rows, pts, correction, refs, truth, bands=bands, image_size=tuple(ds.ultrasound.image_size), alternative=alternative,
    )
    extra = ["pra_mm", "reprojection_px", *band_columns(bands), "pra_true_mm", "true_crossing_mm", "pra_alt_mm", "d_rx_deg", "d_ry_deg", "d_rz_deg", "d_tx_mm", "d_ty_mm",
             "d_tz_mm", "ref_rotation_deg", "ref_translation_mm", "ref_mapping_mm"]
    if truth is not None:
        extra += ["gt_rotation_deg", "gt_translation_mm", "gt_scale_x_pct", "gt_scale_y_pct", "gt_mapping_mm"]
    write_rows(snakemake.output.trials, trial_rows, list(TRIAL_COLUMNS) + extra)
    write_rows(snakemake.output.points, point_rows, POINT_COLUMNS)
