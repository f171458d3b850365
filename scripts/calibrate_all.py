"""Rule calibrate_all: one calibration per sequence from all its frames, with the checks of the
declared numbers (sensitivity, consistency); the primary one (single plane) as
reports/<dataset>/calibration.json, PLUS XML and the 3D Slicer ImageToProbe.tfm. A calibration
inconsistent with its data is written (and shown at the top of diagnostics.md) but does not fail
the job."""
from pathlib import Path

from planecal.dataset import load
from planecal.estimation.dataset_run import calibrate_all_sequences
from planecal.estimation.options import CalibrationOptions
from planecal.io.atomic import write_json
from planecal.io.calibration_document import write_calibration
from planecal.measurements.plane_lines import load_measurements
from planecal.pipeline.jobs import job
from planecal.tracking.result import TrackingResult

with job(snakemake, "calibrate_all"):
    ds = load(Path(snakemake.input.dataset).parent)
    meas = load_measurements(snakemake.input.measurements)
    doc, outcomes, primary = calibrate_all_sequences(meas, ds, TrackingResult.load(snakemake.input.tracking),
                                                     options=CalibrationOptions.from_config(snakemake.params.calibration))
    write_json(snakemake.output.all, doc)
    write_calibration(snakemake.output.json, outcomes[primary], dataset=ds.name, sequence=primary,
                      kind=meas[primary].kind, xml_path=snakemake.output.xml, tfm_path=snakemake.output.tfm,
                      dropped=meas[primary].dropped,
                      extra={k: doc["sequences"][primary][k] for k in ("line_timing",) if k in doc["sequences"][primary]})
