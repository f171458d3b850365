"""Rule calibrate_unknown_plane: calibration and plane of a dataset whose plane pose is unknown."""
import json
from pathlib import Path

from planecal.dataset import load
from planecal.io.atomic import write_text
from planecal.io.calibration_document import write_calibration
from planecal.jobs import job
from planecal.tracking import TrackingResult
from planecal.unknown_plane import calibrate_unknown_plane, frames_from_tracking

with job(snakemake, "calibrate_unknown_plane") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    tracking = TrackingResult.load(snakemake.input.tracking)
    segments = json.loads(Path(snakemake.input.segments).read_text())["sequences"]
    name = next(k for k in ds.sequences if ds.sequence_kind(k) == "unknown_plane")
    track = tracking.sequences[name]
    up = calibrate_unknown_plane(
        frames_from_tracking(track, segments[name]), dropped=track.dropped, name=f"{ds.name}/{name}",
        threshold_px=float(snakemake.params.ransac.get("threshold_px", 4.0)), seed=int(snakemake.params.ransac.get("seed", 0)),
        sample_frames=int(snakemake.params.unknown_plane.get("sample_frames", 10)),
        max_point_std_mm=float(snakemake.params.unknown_plane.get("max_point_std_mm", 10.0)),
        nominal_spacing_mm=ds.ultrasound.nominal_spacing_mm, image_size=ds.ultrasound.image_size)
    out = up.outcome
    log.info("%s: %s; plane %s; rms %.3f px, %.3f mm; %d/%d frames", name, out.calibration, up.plane.round(5).tolist(),
             out.rms_px, up.rms_mm, len(out.inlier_frames), len(out.frames_used))
    for w in out.warnings:
        log.warning("%s: %s", name, w)
    extra = up.extra()
    extra["frame_residuals"] = up.frame_residuals
    write_calibration(snakemake.output.json, out, dataset=ds.name, sequence=name, kind="unknown_plane",
                      extra=extra, dropped=up.dropped, xml_path=snakemake.output.xml)
    rows = ["frame,candidate,points,rms_px,rms_mm"] + [
        f"{r['frame']},{r['candidate']},{r['points']},{r['rms_px']:.4f},{r['rms_mm']:.4f}" for r in up.frame_residuals]
    write_text(snakemake.output.residuals, "\n".join(rows) + "\n")
