"""Rule unknown_plane_repeatability: split-half repeatability of an unknown-plane calibration."""
import json
from pathlib import Path

from planecal.dataset import load
from planecal.io.atomic import write_json
from planecal.jobs import Progress, job
from planecal.tracking import TrackingResult
from planecal.unknown_plane import frames_from_tracking
from planecal.unknown_plane.repeatability import split_half

with job(snakemake, "unknown_plane_repeatability") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    tracking = TrackingResult.load(snakemake.input.tracking)
    segments = json.loads(Path(snakemake.input.segments).read_text())["sequences"]
    name = next(k for k in ds.sequences if ds.sequence_kind(k) == "unknown_plane")
    cfg, ransac = dict(snakemake.params.unknown_plane), dict(snakemake.params.ransac)
    n = int(cfg["repeatability_halves"])  # the validated config holds the schema's defaults
    rep = split_half(frames_from_tracking(tracking.sequences[name], segments[name]), n_halves=n,
                     seed=int(ransac["seed"]), image_size=ds.ultrasound.image_size,
                     progress=Progress(n, f"split-half {ds.name}/{name}"),
                     threshold_px=float(ransac["threshold_px"]),
                     sample_frames=int(cfg["sample_frames"]),
                     max_points_per_line=int(cfg["repeatability_points_per_line"]),
                     min_iterations=int(cfg["repeatability_min_iterations"]),
                     max_iterations=int(cfg["max_iterations"]), confidence=float(ransac["confidence"]))
    log.info("%d/%d halves; points %.3f mm RMS spread", rep["n_calibrated"], rep["n_halves"], rep["points"]["rms_mm"])
    for f in rep["failed"]:
        log.warning("%s", f)
    write_json(snakemake.output[0], rep)
