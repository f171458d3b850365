"""Rule unknown_plane_repeatability: split-half repeatability of an unknown-plane calibration."""
import json
from pathlib import Path

from planecal.dataset import load
from planecal.io.atomic import write_json
from planecal.pipeline.jobs import Progress, job
from planecal.tracking import TrackingResult
from planecal.unknown_plane import frames_from_tracking
from planecal.unknown_plane.options import PlaneUnknownOptions
from planecal.unknown_plane.repeatability import split_half

with job(snakemake, "unknown_plane_repeatability") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    tracking = TrackingResult.load(snakemake.input.tracking)
    segments = json.loads(Path(snakemake.input.segments).read_text())["sequences"]
    name = next(k for k in ds.sequences if ds.sequence_kind(k) == "unknown_plane")
    options = PlaneUnknownOptions.from_config(snakemake.params.calibration)
    n = options.unknown_plane.repeatability_halves
    rep = split_half(frames_from_tracking(tracking.sequences[name], segments[name]), options=options,
                     image_size=ds.ultrasound.image_size, progress=Progress(n, f"split-half {ds.name}/{name}"))
    log.info("%d/%d halves; points %.3f mm RMS spread", rep["n_calibrated"], rep["n_halves"], rep["points"]["rms_mm"])
    for f in rep["failed"]:
        log.warning("%s", f)
    write_json(snakemake.output[0], rep)
