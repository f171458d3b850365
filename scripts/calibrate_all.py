"""Rule calibrate_all: one calibration per sequence from all its frames; the primary one
(single plane) as reports/<dataset>/calibration.json and PLUS XML."""
from pathlib import Path

from planecal import __version__
from planecal.dataset import load
from planecal.procedure import CalibrationOutcome, calibrate_sequence, options_from_config, primary_sequence
from planecal.io.atomic import write_json, write_text
from planecal.io.plus_xml import plus_transform_xml
from planecal.jobs import job
from planecal.measurements import load_measurements

with job(snakemake, "calibrate_all") as log:  # noqa: F821
    options = options_from_config(snakemake.params.ransac, snakemake.params.refine)  # noqa: F821
    ds = load(Path(snakemake.input.dataset).parent)  # noqa: F821
    options["nominal_spacing_mm"] = ds.ultrasound.nominal_spacing_mm
    meas = load_measurements(snakemake.input.measurements)  # noqa: F821
    results = {}
    for name, m in meas.items():
        out = calibrate_sequence(m, **options)
        log.info("%s: %s; rms %.3f px; %d/%d frames inliers", name, out.calibration, out.rms_px, len(out.inlier_frames), len(out.frames_used))
        for w in out.warnings:
            log.warning("%s: %s", name, w)
        results[name] = {"kind": m.kind, **out.to_dict()}
    primary = primary_sequence(meas)
    write_json(snakemake.output.all, {"format_version": 1, "primary": primary, "sequences": results})  # noqa: F821
    main = dict(results[primary])
    main.update(sequence=primary, version=__version__, units={"translation": "mm", "scale": "mm/px", "rotation": "marker_from_probe"},
                convention="X_marker = R @ (ax*u, ay*v, 0) + t; matrix = marker_from_image (PLUS ImageToProbe)")
    write_json(snakemake.output.json, main)  # noqa: F821
    oc = CalibrationOutcome.from_dict(results[primary])
    write_text(snakemake.output.xml, plus_transform_xml(oc.calibration, error_px=oc.rms_px))  # noqa: F821
