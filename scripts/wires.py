"""Rule wires: wire blobs on the validation frames, assigned to wires by pattern."""
from pathlib import Path

from planecal.dataset import load
from planecal.io.atomic import write_json
from planecal.pipeline.jobs import job
from planecal.wires.driver import detect_wires_dataset

with job(snakemake, "wires"):
    ds = load(Path(snakemake.input.dataset).parent)
    write_json(snakemake.output[0], detect_wires_dataset(ds))
