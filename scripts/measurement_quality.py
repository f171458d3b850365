"""Rule measurement_quality: tracking, candidate and wire-point quality (vs ground truth
for simulated datasets)."""
import json
from pathlib import Path

from planecal.dataset import load, load_ground_truth
from planecal.evaluation.quality import measurement_quality, quality_markdown
from planecal.io.atomic import write_text
from planecal.pipeline.jobs import job
from planecal.tracking import TrackingResult

with job(snakemake, "measurement_quality"):
    inp = snakemake.input
    ds = load(Path(inp.dataset).parent)
    gt = load_ground_truth(ds.root) if (ds.root / "ground_truth.yaml").exists() else None
    q = measurement_quality(
        TrackingResult.load(inp.tracking),
        json.loads(Path(inp.segments).read_text()),
        json.loads(Path(inp.wires).read_text()),
        json.loads(Path(inp.calibration).read_text()),
        gt,
        json.loads(Path(inp.measurements).read_text()),
    )
    write_text(snakemake.output[0], quality_markdown(q, ds.name))
