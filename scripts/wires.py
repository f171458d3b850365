"""Rule wires: wire blobs on the validation frames, assigned to wires by pattern."""
from pathlib import Path

from planecal.dataset import load
from planecal.io.atomic import write_json
from planecal.jobs import job
from planecal.wires.driver import detect_wires_dataset

with job(snakemake, "wires"):  # noqa: F821
    ds = load(Path(snakemake.input.dataset).parent)  # noqa: F821
    write_json(snakemake.output[0], detect_wires_dataset(ds))  # noqa: F821
