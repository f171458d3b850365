"""Rule calibrate_all: one calibration per sequence from all its frames, with the checks of the
declared numbers (sensitivity, consistency); the primary one (single plane) as
reports/<dataset>/calibration.json, PLUS XML and the 3D Slicer ImageToProbe.tfm. A calibration
inconsistent with its data is written (and shown at the top of diagnostics.md) but does not fail
the job."""
from pathlib import Path

from planecal.dataset import load
from planecal.errors import PlanecalError
from planecal.estimation.options import CalibrationOptions
from planecal.estimation.procedure import calibrate_sequence, primary_sequence
from planecal.io.atomic import write_json
from planecal.io.calibration_document import write_calibration
from planecal.measurements.plane_lines import load_measurements
from planecal.pipeline.jobs import job
from planecal.tracking.result import TrackingResult
from planecal.trust.declared import declared_geometry

with job(snakemake, "calibrate_all") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    options = CalibrationOptions.from_config(snakemake.params.calibration)
    meas = load_measurements(snakemake.input.measurements)
    tracking = TrackingResult.load(snakemake.input.tracking)
    results, outcomes = {}, {}
    for name, m in meas.items():
        try:
            out = calibrate_sequence(m, options=options, declared=declared_geometry(ds, tracking, name))
        except PlanecalError as exc:  # a refusal fails the job, naming dataset and sequence
            raise type(exc)(f"dataset {ds.name}: {exc}") from exc
        log.info("%s: %s; rms %.3f px; %d/%d frames inliers", name, out.calibration, out.rms_px, len(out.inlier_frames), len(out.frames_used))
        for w in out.warnings:
            log.warning("%s: %s", name, w)
        if out.diagnostics.get("consistent") is False:
            log.warning("%s: INCONSISTENT with its data (%s): written for inspection; planecal calibrate would exit 3",
                        name, "; ".join(out.diagnostics.get("inconsistencies") or []))
        results[name] = {"kind": m.kind, **out.to_dict()}
        outcomes[name] = out
    primary = primary_sequence(meas)
    write_json(snakemake.output.all, {"format_version": 1, "primary": primary, "sequences": results})
    write_calibration(snakemake.output.json, outcomes[primary], dataset=ds.name, sequence=primary,
                      kind=meas[primary].kind, xml_path=snakemake.output.xml, tfm_path=snakemake.output.tfm,
                      dropped=meas[primary].dropped)
