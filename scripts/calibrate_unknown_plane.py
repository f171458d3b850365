"""Rule calibrate_unknown_plane: calibration and plane of a dataset whose plane pose is unknown."""
import json
from pathlib import Path

from planecal.dataset import load
from planecal.pipeline.jobs import job
from planecal.tracking import TrackingResult
from planecal.unknown_plane.dataset_run import calibrate_dataset_unknown_plane, write_unknown_plane_outputs
from planecal.unknown_plane.options import PlaneUnknownOptions

with job(snakemake, "calibrate_unknown_plane") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    tracking = TrackingResult.load(snakemake.input.tracking)
    segments = json.loads(Path(snakemake.input.segments).read_text())["sequences"]
    name, up = calibrate_dataset_unknown_plane(ds, tracking, segments,
                                               options=PlaneUnknownOptions.from_config(snakemake.params.calibration))
    out = up.outcome
    log.info("%s: %s; plane %s; rms %.3f px, %.3f mm; %d/%d frames", name, out.calibration, up.plane.round(5).tolist(),
             out.rms_px, up.rms_mm, len(out.inlier_frames), len(out.frames_used))
    for w in out.warnings:
        log.warning("%s: %s", name, w)
    write_unknown_plane_outputs(snakemake.output.json, ds, name, up, xml_path=snakemake.output.xml,
                                tfm_path=snakemake.output.tfm,
                                residuals_csv=snakemake.output.residuals)
