"""Rule unknown_plane_repeatability: split-half repeatability of an unknown-plane calibration."""
import json
from pathlib import Path

from planecal.dataset import load
from planecal.io.atomic import write_json
from planecal.pipeline.jobs import Progress, job
from planecal.tracking import TrackingResult
from planecal.unknown_plane.dataset_run import dataset_repeatability
from planecal.unknown_plane.options import PlaneUnknownOptions

with job(snakemake, "unknown_plane_repeatability"):
    rep = dataset_repeatability(load(Path(snakemake.input.dataset).parent), TrackingResult.load(snakemake.input.tracking),
                                json.loads(Path(snakemake.input.segments).read_text())["sequences"],
                                options=PlaneUnknownOptions.from_config(snakemake.params.calibration), progress=Progress)
    write_json(snakemake.output[0], rep)
