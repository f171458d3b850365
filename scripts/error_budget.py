"""Rule error_budget: PRA per N with one error source at a time moved towards the paper's."""
import json
from dataclasses import replace
from pathlib import Path

from planecal.dataset import load, load_ground_truth
from planecal.estimation.options import CalibrationOptions
from planecal.estimation.procedure import primary_sequence
from planecal.measurements.plane_lines import load_measurements
from planecal.pipeline.jobs import job
from planecal.study import error_budget as eb
from planecal.study.evaluate import sound_speed_correction, validation_points
from planecal.study.limit import session_frames
from planecal.study.trials import read_rows, write_rows
from planecal.tracking import TrackingResult

PAPER_TOTALS = {10: 2.20, 20: 1.26, 30: 1.06}  # Table 1, "Total" column

with job(snakemake, "error_budget") as log:
    p = eb.ErrorBudgetOptions.from_config(snakemake.params.budget)
    full = p.full
    ns = [int(n) for n in p.n_frames]
    count = p.trials
    seed = int(snakemake.params.trials["seed"])
    options = CalibrationOptions.from_config(snakemake.params.calibration)
    name = snakemake.wildcards.dataset

    def session(ds_yaml, tracking, wires, segments, measurements):
        ds = load(Path(ds_yaml).parent)
        gt = load_ground_truth(ds.root)
        tr = TrackingResult.load(tracking)
        w = json.loads(Path(wires).read_text())
        seg = json.loads(Path(segments).read_text())
        meas = load_measurements(measurements)
        seq = primary_sequence(meas)
        pts = validation_points(ds, tr, w, gt)
        frames = session_frames(ds, gt, tr, seg, seq)
        return ds, gt, meas[seq], pts, frames

    inp = snakemake.input
    ds, gt, meas, pts, frames = session(inp.dataset, inp.tracking, inp.wires, inp.segments, inp.measurements)
    ev = snakemake.params.evaluation
    axes = ev.get("speed_of_sound_axes", "both")
    ours_corr = sound_speed_correction(ds, ev.get("speed_of_sound_correction", "scanline"), axes)
    scale_corr = sound_speed_correction(ds, "scale", axes)
    scale_axial = sound_speed_correction(ds, "scale", "axial")
    h = int(ds.ultrasound.image_size[1])
    clicked = replace(pts, uv=eb.click_points(pts.uv, h, float(p.click_px), float(p.click_growth), seed))
    true_cand = {fid: f["candidate"] for fid, f in frames.items()}
    true_lines = {fid: f["line"] for fid, f in frames.items()}
    log.info("%d validation points; %d of %d frames with a candidate on the echo", len(pts), len(frames), len(meas.frames))

    rows = []
    base = eb.calibrations_by_n(read_rows(inp.trials), meas.name, ns, count)
    rows += eb.summarize("ours", "the session as simulated; planecal's evaluation", eb.trial_pra(base, pts, ours_corr))
    rows += eb.summarize("click", f"wire points clicked by hand ({p.click_px} px std, x{1 + p.click_growth} at the bottom)",
                         eb.trial_pra(base, clicked, ours_corr))
    rows += eb.summarize("sos_scale", "speed of sound: ax, ay scaled by 1.03 (the paper's correction)",
                         eb.trial_pra(base, pts, scale_corr))
    rows += eb.summarize("sos_scale_axial", "speed of sound: ay only scaled by 1.03 (a linear probe's correction)",
                         eb.trial_pra(base, pts, scale_axial))
    for f in p.outlier_fractions:
        m = eb.with_outliers(meas, true_cand, true_lines, float(f), seed)
        cals = eb.run_source(m, name, ns, count, seed, options)
        rows += eb.summarize(f"outliers_{round(100 * f)}", f"one line per frame, {round(100 * f)} % of frames a brighter wrong line",
                             eb.trial_pra(cals, pts, ours_corr))
        log.info("outliers %.2f done", f)
    for s in p.line_noise_px:
        cals = eb.run_source(eb.with_line_noise(meas, float(s), seed), name, ns, count, seed, options)
        rows += eb.summarize(f"line_noise_{s:g}", f"line points + {s:g} px Gaussian noise", eb.trial_pra(cals, pts, ours_corr))
        log.info("line noise %g done", s)
    f30 = float(p.all_outlier_fraction)
    m = eb.with_outliers(meas, true_cand, true_lines, f30, seed)
    cals = eb.run_source(m, name, ns, count, seed, options)
    rows += eb.summarize(f"click+outliers_{round(100 * f30)}", "click and one line per frame with outliers, nothing else",
                         eb.trial_pra(cals, clicked, ours_corr))
    rows += eb.summarize(f"click+outliers_{round(100 * f30)}+sos_axial", "the same with the axial speed-of-sound scaling",
                         eb.trial_pra(cals, clicked, scale_axial))
    all_meas, all_pts, all_frames, all_desc = meas, clicked, frames, "click + sos_scale + outliers + line noise"
    if full:
        _, _, pt_meas, pt_pts, pt_frames = session(inp.pt_dataset, inp.pt_tracking, inp.pt_wires, inp.pt_segments, inp.pt_measurements)
        cals = eb.run_source(pt_meas, name, ns, count, seed, options)
        rows += eb.summarize("paper_tracking", "the paper-like camera set-up, rendered", eb.trial_pra(cals, pt_pts, ours_corr))
        all_meas, all_frames, all_desc = pt_meas, pt_frames, "paper_tracking + " + all_desc
        all_pts = replace(pt_pts, uv=eb.click_points(pt_pts.uv, h, float(p.click_px), float(p.click_growth), seed))
    m = eb.with_outliers(all_meas, {k: f["candidate"] for k, f in all_frames.items()},
                         {k: f["line"] for k, f in all_frames.items()}, float(p.all_outlier_fraction), seed)
    m = eb.with_line_noise(m, float(p.all_line_noise_px), seed)
    cals = eb.run_source(m, name, ns, count, seed, options)
    rows += eb.summarize("all", all_desc, eb.trial_pra(cals, all_pts, scale_corr))
    write_rows(snakemake.output.csv, rows, eb.BUDGET_COLUMNS)
    eb.plot_budget(rows, snakemake.output.fig, PAPER_TOTALS, f"{name}: error budget ({'full' if full else 'small'})")
    log.info("wrote %d rows", len(rows))
