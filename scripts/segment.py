"""Rule segment: candidate plane-line segments on every calibration frame."""
from pathlib import Path

from planecal.dataset import load
from planecal.io.atomic import write_json
from planecal.pipeline.jobs import job
from planecal.segmentation.driver import segment_dataset

with job(snakemake, "segment"):
    ds = load(Path(snakemake.input.dataset).parent)
    write_json(snakemake.output[0], segment_dataset(ds, dict(snakemake.params.segmentation)))
