"""Measurement accuracy of a simulated dataset: tracking and wire points against ground truth.

Usage::

    python tools/measurement_report.py data/sim_default reports/sim_default/measurement_report.md

Runs the estimation steps (``planecal.tracking.track_dataset``; ``planecal.wires``
detection and assignment on the validation frames) and compares their output with the
simulator's ``ground_truth.yaml``. This is an evaluation script: it is the only place here
that reads the ground truth, and nothing it reads goes back into an estimate.

Figures: camera intrinsics (fx, fy, cx, cy, distortion), phantom poses, probe-marker poses
per sequence (rotation deg, translation mm: median, 95th percentile, max; translation split
into along / across the line of sight), the phantom planes in the marker frame (normal angle,
offset, and the image-line error they alone cause under the true calibration, px), and the
wire centres (matched / present, wrong assignments, error px and mm, by image depth).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from planecal.dataset import load, load_ground_truth
from planecal.evaluation.bands import DEFAULT_BANDS_MM, band_label
from planecal.geometry import invert_rigid, point_line_distance, rotation_angle_deg, transform_planes
from planecal.io.images import read_image
from planecal.tracking import TrackingResult, track_dataset
from planecal.wires import detect_blobs, register_wires

DEPTH_BANDS_MM = [*DEFAULT_BANDS_MM, (120.0, np.inf)]  # the tables' bands and what lies below them


def _stats(x) -> dict:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return {"n": 0, "median": np.nan, "p95": np.nan, "max": np.nan}
    return {"n": int(x.size), "median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "max": float(x.max())}


def _fmt(s: dict, digits: int = 3) -> str:
    """``median / p95 / max`` in one table cell."""
    if s["n"] == 0:
        return "-"
    return f"{s['median']:.{digits}f} / {s['p95']:.{digits}f} / {s['max']:.{digits}f}"


def _pose_errors(T_est, T_true):
    """Rotation (deg), translation (mm), and its components along / across the line of sight."""
    rot = float(rotation_angle_deg(T_est[:3, :3], T_true[:3, :3]))
    d = T_est[:3, 3] - T_true[:3, 3]
    los = T_true[:3, 3] / np.linalg.norm(T_true[:3, 3])
    along = float(abs(d @ los))
    return rot, float(np.linalg.norm(d)), along, float(np.linalg.norm(d - (d @ los) * los))


def tracking_figures(ds, gt, tr: TrackingResult) -> dict:
    """Intrinsics, phantom, marker-pose and marker-frame-plane errors against the truth."""
    out: dict = {}
    if tr.intrinsics is not None and "camera" in gt:
        Kt, Ke = np.asarray(gt["camera"]["matrix"], float), tr.intrinsics.matrix
        dt = np.asarray(gt["camera"]["distortion"], float)
        de = np.asarray(tr.intrinsics.distortion, float)
        n = min(len(dt), len(de))
        out["intrinsics"] = {
            "fx_rel": float(Ke[0, 0] / Kt[0, 0] - 1), "fy_rel": float(Ke[1, 1] / Kt[1, 1] - 1),
            "cx_px": float(Ke[0, 2] - Kt[0, 2]), "cy_px": float(Ke[1, 2] - Kt[1, 2]),
            "distortion_err": (de[:n] - dt[:n]).tolist(),
            "rms_px": tr.intrinsics.rms_px, "used": len(tr.intrinsics.used), "dropped": list(tr.intrinsics.dropped),
        }
    out["phantoms"] = {}
    for name, ph in tr.phantoms.items():
        T = np.asarray(gt["phantoms"][name]["camera_from_phantom"], float)
        rot, trans, along, across = _pose_errors(ph.camera_from_phantom, T)
        out["phantoms"][name] = {"rotation_deg": rot, "translation_mm": trans, "along_mm": along,
                                 "across_mm": across, "rms_px": ph.rms_px, "source": ph.source}
    cal = gt.get("calibration_obj")
    out["sequences"] = {}
    seqs = list(tr.sequences.items()) + ([("validation", tr.validation)] if tr.validation else [])
    for key, st in seqs:
        g = gt["validation"] if key == "validation" else gt["sequences"][key]
        gframes = {f["id"]: f for f in g["frames"]}
        T_ph = np.asarray(gt["phantoms"][st.phantom]["camera_from_phantom"], float)
        planes = ds.phantoms[st.phantom].planes
        rot, trans, along, across, rms = [], [], [], [], []
        ang, off, line_px, echo_px = [], [], [], []
        for f in st.frames:
            Tt = np.asarray(gframes[f.id]["camera_from_marker"], float)
            r, t, a, c = _pose_errors(f.camera_from_marker, Tt)
            rot.append(r), trans.append(t), along.append(a), across.append(c)
            if f.rms_px is not None:
                rms.append(f.rms_px)
            if planes is None or f.planes_marker is None:
                continue
            true_pl = transform_planes(invert_rigid(Tt) @ T_ph, planes)
            est_pl = np.asarray(f.planes_marker, float)
            ang.extend(np.degrees(np.arccos(np.clip(np.sum(true_pl[:, :3] * est_pl[:, :3], 1), -1, 1))))
            off.extend(np.abs(true_pl[:, 3] - est_pl[:, 3]))
            if cal is not None and "echo" in gframes[f.id]:
                est_l, true_l = cal.plane_to_image_line(est_pl), cal.plane_to_image_line(true_pl)
                for k, echo in enumerate(gframes[f.id]["echo"]):
                    if echo is None or not len(echo) or not np.all(np.isfinite(est_l[k])):
                        continue
                    e = np.asarray(echo, float)
                    echo_px.append(float(np.abs(point_line_distance(est_l[k], e)).max()))
                    # the same echo extent, on the true plane's line: the tracking error alone
                    on_true = e - point_line_distance(true_l[k], e)[:, None] * true_l[k][:2]
                    line_px.append(float(np.abs(point_line_distance(est_l[k], on_true)).max()))
        out["sequences"][key] = {
            "kept": len(st.frames), "dropped": list(st.dropped), "rms_px": _stats(rms),
            "rotation_deg": _stats(rot), "translation_mm": _stats(trans),
            "along_mm": _stats(along), "across_mm": _stats(across),
            "plane_angle_deg": _stats(ang), "plane_offset_mm": _stats(off), "line_error_px": _stats(line_px),
            "echo_error_px": _stats(echo_px),
        }
    return out


def wire_figures(ds, gt) -> dict:
    """Detected + assigned wire centres against the exact wire crossings."""
    if ds.validation is None or "validation" not in gt:
        return {}
    mask = read_image(ds.ultrasound.mask) if ds.ultrasound.mask else None
    wires = ds.phantoms[ds.validation.phantom].wires
    spacing = np.asarray(ds.ultrasound.nominal_spacing_mm, float)
    truth = {f["id"]: {str(w["id"]): np.asarray(w["uv"], float) for w in f["wires"]} for f in gt["validation"]["frames"]}
    errs, depth, n_true, wrong, ambiguous_frames, t_det = [], [], 0, 0, 0, 0.0
    for frame in ds.validation.frames:
        if frame.problem:  # an unusable frame, dropped by the tracking stage
            continue
        img = read_image(frame.ultrasound, expected_size=ds.ultrasound.image_size)
        t0 = time.perf_counter()
        reg = register_wires(detect_blobs(img, mask), wires, spacing)
        t_det += time.perf_counter() - t0
        ambiguous_frames += reg.ambiguous_with is not None
        t = truth.get(frame.id, {})
        n_true += len(t)
        for wid, uv in reg.matches:
            e = np.linalg.norm(uv - t[str(wid)]) if str(wid) in t else np.inf
            if e > 3.0:  # the blob is not at that wire's crossing: a wrong assignment
                wrong += 1
                continue
            errs.append(e)
            depth.append(uv[1] * spacing[1])
    errs, depth = np.asarray(errs), np.asarray(depth)
    bands = {}
    for lo, hi in DEPTH_BANDS_MM:
        sel = (depth >= lo) & (depth < hi)
        if sel.any():
            bands[band_label(lo, hi)] = _stats(errs[sel])
    return {"frames": len(ds.validation.frames), "present": n_true, "matched": int(len(errs) + wrong), "wrong": wrong,
            "ambiguous_frames": int(ambiguous_frames), "error_px": _stats(errs),
            "error_mm": _stats(errs * float(np.mean(spacing))), "by_depth_px": bands,
            "seconds_per_frame": t_det / max(len(ds.validation.frames), 1)}


def to_markdown(name: str, trk: dict, wir: dict, seconds: float) -> str:
    L = [f"# Measurement accuracy: {name}", "",
         f"Tracking took {seconds:.1f} s. Errors are estimate minus simulator truth.", ""]
    if "intrinsics" in trk:
        i = trk["intrinsics"]
        L += ["## Camera intrinsics", "",
              f"{i['used']} views used ({len(i['dropped'])} dropped), reprojection RMS {i['rms_px']:.3f} px. "
              f"fx {100 * i['fx_rel']:+.3f} %, fy {100 * i['fy_rel']:+.3f} %, cx {i['cx_px']:+.2f} px, "
              f"cy {i['cy_px']:+.2f} px; distortion error {np.round(i['distortion_err'], 4).tolist()}.", ""]
    L += ["## Phantom poses", "", "| phantom | source | rotation (deg) | translation (mm) | along sight (mm) | RMS (px) |",
          "|---|---|---|---|---|---|"]
    for k, p in trk["phantoms"].items():
        rms = "-" if p["rms_px"] is None else f"{p['rms_px']:.3f}"
        L.append(f"| {k} | {p['source']} | {p['rotation_deg']:.4f} | {p['translation_mm']:.3f} | {p['along_mm']:.3f} | {rms} |")
    L += ["", "## Probe marker poses (median / 95th percentile / max)", "",
          "| sequence | kept | dropped | rotation (deg) | translation (mm) | along sight (mm) | across (mm) | board RMS (px) |",
          "|---|---|---|---|---|---|---|---|"]
    for k, s in trk["sequences"].items():
        L.append(f"| {k} | {s['kept']} | {len(s['dropped'])} | {_fmt(s['rotation_deg'], 4)} | {_fmt(s['translation_mm'])} | "
                 f"{_fmt(s['along_mm'])} | {_fmt(s['across_mm'])} | {_fmt(s['rms_px'])} |")
    drops = [(k, i, r) for k, s in trk["sequences"].items() for i, r in s["dropped"]]
    if drops:
        L += ["", "Dropped frames:", ""] + [f"- {k} frame {i}: {r}" for k, i, r in drops]
    L += ["", "## Phantom planes in the marker frame (median / 95th percentile / max)", "",
          "Line error: under the true calibration, the largest distance over the echo's extent between the "
          "lines of the tracked and of the true plane (the tracking error alone). Echo error: the same against "
          "the simulated echo itself (adds the 8-DOF model's misfit to the exact scanner map).", "",
          "| sequence | normal angle (deg) | offset (mm) | line error (px) | echo error (px) |", "|---|---|---|---|---|"]
    for k, s in trk["sequences"].items():
        if s["plane_angle_deg"]["n"]:
            L.append(f"| {k} | {_fmt(s['plane_angle_deg'], 4)} | {_fmt(s['plane_offset_mm'])} | "
                     f"{_fmt(s['line_error_px'])} | {_fmt(s['echo_error_px'])} |")
    if wir:
        L += ["", "## Wire centres (validation frames)", "",
              f"{wir['matched']} of {wir['present']} wire crossings matched in {wir['frames']} frames, "
              f"{wir['wrong']} wrong assignments, {wir['ambiguous_frames']} frames with an ambiguous runner-up "
              f"registration; {wir['seconds_per_frame']:.2f} s per frame.", "",
              "| | median / 95th percentile / max |", "|---|---|",
              f"| error (px) | {_fmt(wir['error_px'])} |", f"| error (mm, nominal spacing) | {_fmt(wir['error_mm'])} |",
              "", "| image depth v*ay | n | median (px) | 95th percentile (px) |", "|---|---|---|---|"]
        for band, s in wir["by_depth_px"].items():
            L.append(f"| {band} | {s['n']} | {s['median']:.3f} | {s['p95']:.3f} |")
    return "\n".join(L) + "\n"


def main(dataset_dir, out_md, *, tracking=None, workers: int = 2) -> dict:
    """Write the measurement report of a simulated dataset; returns the figures.

    Parameters
    ----------
    dataset_dir : str or Path
        Simulated dataset folder (with ``ground_truth.yaml``).
    out_md : str or Path
        Markdown file to write (its folder is created).
    tracking : str or Path, optional
        A saved :class:`~planecal.tracking.TrackingResult` (JSON) to use instead of tracking.
    workers : int
        Threads for the tracking.
    """
    ds = load(dataset_dir)
    gt = load_ground_truth(ds.root)
    t0 = time.perf_counter()
    tr = TrackingResult.load(tracking) if tracking else track_dataset(ds, workers=workers)
    seconds = time.perf_counter() - t0
    figures = {"tracking": tracking_figures(ds, gt, tr), "wires": wire_figures(ds, gt)}
    text = to_markdown(ds.name, figures["tracking"], figures["wires"], seconds)
    out = Path(out_md)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    print(text)
    return figures


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4):
        sys.exit("usage: python tools/measurement_report.py DATASET_DIR OUT.md [TRACKING.json]")
    main(sys.argv[1], sys.argv[2], tracking=sys.argv[3] if len(sys.argv) == 4 else None)
