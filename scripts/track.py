"""Rule track: intrinsics, marker poses, phantom planes in the marker frame per frame."""
from pathlib import Path

from planecal.dataset import load
from planecal.io.atomic import write_json
from planecal.pipeline.jobs import Progress, job
from planecal.tracking import track_dataset
from planecal.tracking.options import TrackingOptions

with job(snakemake, "track") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    result = track_dataset(ds, max_rms_px=TrackingOptions.from_config(snakemake.params.tracking).max_rms_px,
                           progress=Progress(what=f"track {ds.name}"), workers=snakemake.threads)
    for seq, fid, why in result.dropped:
        log.warning("dropped %s frame %s: %s", seq, fid, why)
    write_json(snakemake.output[0], result.to_dict())
