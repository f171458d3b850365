"""Rule limit: the Cramer-Rao bound per N beside the trials' errors against ground truth."""
import json
from pathlib import Path

from planecal.dataset import load, load_ground_truth
from planecal.io.atomic import write_json
from planecal.pipeline.jobs import job
from planecal.study.limit import LIMIT_COLUMNS, bound_map, limit_rows, plot_limit, session_frames, session_noise
from planecal.study.trials import read_rows, write_rows
from planecal.tracking import TrackingResult

with job(snakemake, "limit") as log:
    ds = load(Path(snakemake.input.dataset).parent)
    gt = load_ground_truth(ds.root)
    tracking = TrackingResult.load(snakemake.input.tracking)
    segments = json.loads(Path(snakemake.input.segments).read_text())
    seqs = [s for s in ds.sequences if ds.sequence_kind(s) == "single_plane" and s in gt.get("sequences", {})]
    rows, noise_info, image_map = [], {}, None
    trials = read_rows(snakemake.input.trials)
    for seq in seqs:
        frames = session_frames(ds, gt, tracking, segments, seq)
        try:
            noise, info = session_noise(gt, tracking, frames, seq)
        except ValueError as exc:  # no candidate on the echo: nothing to measure the noise on
            log.warning("%s: no bound: %s", seq, exc)
            continue
        log.info("%s noise: %s", seq, info)
        noise_info[seq] = {**info, "model": noise.to_dict()}
        rows += limit_rows(trials, frames, noise, gt["calibration_obj"], seq, tuple(ds.ultrasound.image_size))
        if image_map is None:
            u, v, rms = bound_map(frames, noise, gt["calibration_obj"], tuple(ds.ultrasound.image_size))
            image_map = (u, v, rms, f"bound, all {len(frames)} frames on the echo")
    write_rows(snakemake.output.csv, rows, LIMIT_COLUMNS)
    write_json(snakemake.output.noise, noise_info)
    plot_limit(rows, snakemake.output.fig, f"{snakemake.wildcards.dataset}: accuracy limit ({', '.join(seqs)})", image_map)
