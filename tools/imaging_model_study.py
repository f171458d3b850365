"""The imaging model against the alternatives: exported-calibration error, free-plane offset, power.

    python tools/imaging_model_study.py                       # motion-level sessions (seconds)
    python tools/imaging_model_study.py --rendered data/sim_default data/sim_seed11 ...

Motion-level sessions (:mod:`planecal.simulate.echo_session`: the simulator's set-up, motion
and probe, echoes where the scanner shows them in water, no image) isolate the model: with the
noise off, what moves the calibration and the consistency test's free plane is the model's misfit
to the image formation alone. Rendered sessions (``planecal simulate``) add the segmentation, the
camera tracking and the beam.

Variants compared:

- ``affine`` + ``scale``: the paper's 8-DOF model in water, exported for tissue by multiplying
  the scales by c_tissue / c_water (about the image origin);
- ``affine`` + ``remap``: the same estimate, exported by the scan-line remap and an 8-DOF fit
  over the fan (:mod:`planecal.imaging.media`);
- ``scan_geometry``: the echoes moved to the scanner's display (apex and face radius from the fan
  mask), the 8 parameters of that exact display estimated; exported as estimated;
- ``scan_geometry_nominal``: the same with the pixel spacings fixed at the nominal ones (a rigid
  6-DOF transducer-to-marker calibration): what the frame grabber's resampling does to it;
- ``scan_geometry_radius+-2``: the face radius read 2 mm off: how much the mask's geometry matters.

Figures: the exported calibration's RMS over the fan against the truth at 1540 m/s, the water
calibration's against the truth in water, the free plane's offset (mm, right numbers), the
smallest offset the plane test catches at 95 % (its power), and the CPU time of a calibration.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np


def _rms(a, b, uv) -> float:
    return float(np.sqrt(np.mean(np.sum((a.image_to_marker(uv) - b.image_to_marker(uv)) ** 2, axis=1))))


def _variants(meas):
    from planecal.estimation.options import CalibrationOptions

    aff = CalibrationOptions().replace(imaging={"kind": "affine"})
    geo = CalibrationOptions().replace(imaging={"kind": "scan_geometry"})
    g = meas.geometry
    yield "affine + scale", meas, aff, "scale"
    yield "affine + remap", meas, aff, "remap"
    yield "scan_geometry", meas, geo, "remap"
    if g.kind == "curvilinear":
        for dr in (-2.0, 2.0):
            yield f"scan_geometry radius {dr:+g} mm", replace(meas, geometry=replace(g, radius_mm=g.radius_mm + dr)), geo, "remap"


def _row(name, out, export, truth_0, truth_w, uv, seconds):
    from planecal.calibration import Calibration

    doc = out.to_dict()
    im = out.imaging
    if export == "scale":  # the paper's conversion of the water estimate: scales x c0 / c_water
        exported = out.calibration.with_scale(out.calibration.scale * im.scanner_speed / im.calibration_speed)
    else:
        exported = Calibration.from_dict(doc["media"]["imaging_medium"])
    water = Calibration.from_dict(doc["media"]["calibration_medium"])
    cons = (out.diagnostics.get("consistency") or {}).get("planes") or {}
    p = (cons.get("planes") or [{}])[0]
    return {"variant": name, "exported_mm": _rms(exported, truth_0, uv), "water_mm": _rms(water, truth_w, uv),
            "offset_mm": p.get("offset_mm", float("nan")), "offset_std_mm": p.get("offset_std_mm", float("nan")),
            "detectable_mm": p.get("detectable_offset_mm", float("nan")), "cpu_s": seconds,
            "confident": out.diagnostics.get("confident")}


def motion_level(seeds, n, point_noise, track_noise):
    from planecal.estimation.procedure import calibrate_sequence
    from planecal.simulate.echo_session import echo_session

    rows = []
    for seed in seeds:
        s = echo_session(n, seed, point_noise_px=point_noise, track_noise_mm=track_noise)
        uv = s.model.fan_pixels(8)
        for name, meas, opts, export in _variants(s.meas):
            t0 = time.process_time()
            out = calibrate_sequence(meas, options=opts, declared=s.declared)
            rows.append({"seed": seed, **_row(name, out, export, s.truth_scanner, s.truth_water, uv, time.process_time() - t0)})
    return rows


def rendered(folders):
    from planecal.dataset import load, load_ground_truth
    from planecal.dataset.truth import truth_for_speed
    from planecal.estimation.procedure import calibrate_sequence
    from planecal.measurements import dataset_measurements
    from planecal.segmentation.driver import segment_dataset
    from planecal.simulate.probe import ProbeModel
    from planecal.tracking import track_dataset
    from planecal.trust.declared import declared_geometry

    rows = []
    for folder in folders:
        ds, gt = load(folder), load_ground_truth(folder)
        tracking = track_dataset(ds, workers=2)
        meas = dataset_measurements(ds, tracking, segment_dataset(ds)["sequences"])["single_plane"]
        decl = declared_geometry(ds, tracking, "single_plane")
        uv = ProbeModel.from_config(gt["simulation_config"]).fan_pixels(8)
        t0_, tw = truth_for_speed(gt, ds.speed_of_sound.scanner), truth_for_speed(gt, ds.speed_of_sound.calibration_medium)
        bias = echo_bias_mm(meas, gt, ds.ultrasound.nominal_spacing_mm)
        for name, m, opts, export in _variants(meas):
            t0 = time.process_time()
            out = calibrate_sequence(m, options=opts, declared=decl)
            rows.append({"seed": str(folder), "echo_bias_mm": bias,
                         **_row(name, out, export, t0_, tw, uv, time.process_time() - t0)})
        print(f"{folder}: detected echoes {bias:+.3f} mm from the true echo line along the scan lines (+: nearer the probe)")
    return rows


def echo_bias_mm(meas, gt, spacing) -> float:
    """Median signed distance (mm, positive nearer the probe) of the detected echo points of the
    candidate nearest each frame's true echo (ground truth, elevation 0), along the image rows."""
    truth = {int(f["id"]): f for f in gt["sequences"][meas.name]["frames"]}
    d = []
    for f in meas.frames:
        e = (truth.get(f.id, {}).get("echo") or [None])[0]
        if e is None or not len(f.points):
            continue
        e = np.asarray(e, float)
        e = e[np.argsort(e[:, 0])]
        best = None
        for p in f.points:
            p = np.asarray(p, float)
            ok = (p[:, 0] > e[0, 0]) & (p[:, 0] < e[-1, 0])
            if ok.sum() < 10:
                continue
            dv = np.interp(p[ok, 0], e[:, 0], e[:, 1]) - p[ok, 1]  # rows: positive = detected above (nearer)
            if best is None or abs(np.median(dv)) < abs(np.median(best)):
                best = dv
        if best is not None and abs(np.median(best)) < 3:
            d.append(np.median(best) * float(spacing[1]))
    return float(np.median(d)) if d else float("nan")


def summary(rows) -> str:
    names = list(dict.fromkeys(r["variant"] for r in rows))
    lines = ["| variant | exported vs truth at 1540 m/s, mm (median, max) | water vs truth in water, mm (median, max) | "
             "free-plane offset, mm (mean +- s.e., max abs) | smallest offset caught at 95 %, mm (median) | CPU per calibration, s (median) |",
             "|---|---|---|---|---|---|"]
    for nm in names:
        rr = [r for r in rows if r["variant"] == nm]
        ex = np.array([r["exported_mm"] for r in rr])
        wa = np.array([r["water_mm"] for r in rr])
        off = np.array([r["offset_mm"] for r in rr])
        det = np.array([r["detectable_mm"] for r in rr])
        cpu = np.array([r["cpu_s"] for r in rr])
        se = off.std(ddof=1) / np.sqrt(len(off)) if len(off) > 1 else float("nan")
        lines.append(f"| {nm} | {np.median(ex):.3f}, {ex.max():.3f} | {np.median(wa):.3f}, {wa.max():.3f} | "
                     f"{off.mean():+.3f} +- {se:.3f}, {np.abs(off).max():.3f} | {np.median(det):.2f} | {np.median(cpu):.3f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(7100, 7110)),
                    help="motion-level session seeds (default: 7100-7109, not used to design anything)")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--point-noise-px", type=float, default=0.0)
    ap.add_argument("--track-noise-mm", type=float, default=0.0)
    ap.add_argument("--rendered", nargs="*", default=None, help="rendered session folders instead")
    a = ap.parse_args(argv)
    rows = rendered(a.rendered) if a.rendered else motion_level(a.seeds, a.frames, a.point_noise_px, a.track_noise_mm)
    print(summary(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
