"""The verdict's error rates: calibrations of simulated sessions judged against their truth.

Usage::

    python tools/verdict_sweep.py --out sweep/            # the full sweep (docs/trust.md's table)
    python tools/verdict_sweep.py --out sweep/ --quick    # a smoke test: one small session, a few cases
    python tools/verdict_sweep.py --out sweep/ --verify   # also re-track two edited sessions for real

Sessions are rendered by ``planecal.simulate.simulate_session`` with seeds that were not used
to design the checks, tracked and segmented once (cached under ``--out``), and calibrated as
``planecal calibrate`` does (the schema's default options and the dataset's declared numbers).
Each calibration is judged against ``ground_truth.yaml``: the RMS distance between the marker-
frame points the estimated and the true calibration map a grid of the fan to (32 x 24 pixels of
the image, those inside the fan mask). Right: at most 1 mm; a miss: wrong (more than 1 mm) and
``confident``; the target is no miss above 2 mm.

Fault classes (the issue's, plus frame counts):

- ``good``: default configuration, right numbers;
- ``back_face``: ``surfaces.second_surface: 0.9``; ``reverberation``: every distracting event a
  reverberation (``distractors.kinds: [reverberation]``, fraction 0.4);
- ``rotation_quarter`` / ``rotation_tenth``: the probe's rotation ranges scaled by 1/4, 1/10;
- ``good_15``: the first and the last 15 frames of each good session (two calibrations each);
- ``frames_5`` ... ``frames_8``: the first k frames of the good sessions;
- ``floor_+1%`` ... ``probe_-2%``: a board's ``square_mm`` in dataset.yaml declared that much larger
  or smaller than printed; ``plane_tilt_0.5`` ... ``plane_tilt_2``: the floor plane's normal turned
  that many degrees (d kept); ``plane_offset_+2`` / ``_-2``: its ``d`` moved 2 mm;
  ``speed_1540``: the calibration medium declared at the scanner's 1540 m/s instead of 1482.

A wrong number is made by editing the written dataset.yaml (the truth is not touched) and
loading the edited dataset. Its tracking is derived from the right one as the tracking stage
computes it, without re-detecting the boards: with fixed intrinsics a planar board's PnP
pose scales exactly with its declared square (translation x factor, rotation unchanged), and the
marker-frame planes are ``transform_planes(inv(camera_from_marker) @ camera_from_phantom, planes)``.
``--verify`` re-tracks two edited sessions from their images and reports the difference.
"""

from __future__ import annotations

import argparse
import csv
import json
import pickle
import re
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

GOOD_SEEDS = (9101, 9102, 9103, 9104, 9105, 9106)
SESSION_CLASSES = {
    # name: (seeds, frames, config overrides)
    "good": (GOOD_SEEDS, 30, {}),
    "back_face": ((9201, 9202, 9203), 20, {"surfaces": {"second_surface": 0.9}}),
    "reverberation": ((9301, 9302, 9303), 20, {"distractors": {"kinds": ["reverberation"], "fraction": 0.4}}),
    "rotation_quarter": ((9401, 9402), 20, {"motion": {"heading_deg": 35.0 / 4, "inplane_tilt_deg": 22.0 / 4,
                                                       "elevation_tilt_deg": 18.0 / 4}}),
    "rotation_tenth": ((9501, 9502), 20, {"motion": {"heading_deg": 3.5, "inplane_tilt_deg": 2.2,
                                                     "elevation_tilt_deg": 1.8}}),
}
FRAME_COUNTS = (5, 6, 7, 8)
#: Edits of dataset.yaml: name -> (what, value); applied to the good sessions.
NUMBER_FAULTS = {
    "floor_+1%": ("floor_square", 1.01), "floor_-1%": ("floor_square", 0.99),
    "floor_+2%": ("floor_square", 1.02), "floor_-2%": ("floor_square", 0.98),
    "probe_+1%": ("probe_square", 1.01), "probe_-1%": ("probe_square", 0.99),
    "probe_+2%": ("probe_square", 1.02), "probe_-2%": ("probe_square", 0.98),
    "plane_tilt_0.5": ("plane_tilt", 0.5), "plane_tilt_1": ("plane_tilt", 1.0), "plane_tilt_2": ("plane_tilt", 2.0),
    "plane_offset_+2": ("plane_offset", 2.0), "plane_offset_-2": ("plane_offset", -2.0),
    "speed_1540": ("speed", 1540.0),
}
QUICK = {"classes": {"good": ((9001,), 12, {})}, "faults": ("floor_+2%", "plane_tilt_1", "speed_1540"), "frames": (6,)}

SMALL_SESSION = {"n_intrinsics_images": 8, "n_multi_plane": 4, "n_validation": 2, "workers": 2}
RIGHT_MM, MISS_MM = 1.0, 2.0


# --------------------------------------------------------------------------- sessions
def render(out: Path, cname: str, seed: int, n_frames: int, overrides: dict) -> Path:
    """The session folder (rendered once)."""
    from planecal.simulate import simulate_session

    folder = out / "sessions" / f"{cname}_s{seed}_n{n_frames}"
    if (folder / "ground_truth.yaml").exists():
        return folder
    cfg = {"session": {**SMALL_SESSION, "n_single_plane": n_frames}}
    for k, v in overrides.items():
        cfg.setdefault(k, {}).update(v)
    return Path(simulate_session(folder, seed=seed, config=cfg, force=True))


def track_and_segment(out: Path, folder: Path):
    """(tracking, segments) of a session folder, cached."""
    cache = out / "cache" / f"{folder.name}.pkl"
    if cache.exists():
        return pickle.loads(cache.read_bytes())
    from planecal.dataset import load
    from planecal.segmentation.driver import segment_dataset
    from planecal.tracking import track_dataset

    ds = load(folder)
    res = (track_dataset(ds), segment_dataset(ds)["sequences"])
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_bytes(pickle.dumps(res))
    return res


# --------------------------------------------------------------------------- wrong numbers
def _edit_block(text: str, block: str, key: str, fn) -> str:
    """Replace ``key: value`` inside the two-space-indented mapping ``block`` of dataset.yaml."""
    pat = re.compile(rf"(\n  {re.escape(block)}:\n(?:    [^\n]*\n)*?    {re.escape(key)}: )([^\n]+)\n")
    m = pat.search(text)
    if m is None:
        raise ValueError(f"dataset.yaml: no {block}.{key}")
    return text[:m.start(2)] + fn(m.group(2)) + text[m.end(2):]


def edit_dataset(src: Path, dst: Path, fault: str, seed: int) -> None:
    """Copy the dataset's yaml beside the same files with one declared number wrong."""
    import yaml

    what, value = NUMBER_FAULTS[fault]
    text = (src / "dataset.yaml").read_text()
    if what in ("floor_square", "probe_square"):
        board = "floor" if what == "floor_square" else "probe"
        text = _edit_block(text, board, "square_mm", lambda v: repr(round(float(v) * value, 6)))
    elif what == "speed":
        text = re.sub(r"(\n  calibration_medium: )([^\n]+)", lambda m: m.group(1) + repr(value), text, count=1)
    else:
        raw = yaml.safe_load(text)
        plane = np.asarray(raw["phantoms"]["floor"]["planes"][0], float)
        if what == "plane_tilt":  # about the floor marker's x or y axis, by seed
            a = np.radians(value)
            axis = np.eye(3)[seed % 2]
            n = plane[:3] * np.cos(a) + np.cross(axis, plane[:3]) * np.sin(a)
            plane = np.concatenate([n / np.linalg.norm(n), plane[3:]])
        else:
            plane = plane + np.array([0, 0, 0, value])
        new = "[" + ", ".join(repr(round(float(x), 10)) for x in plane) + "]"
        text = re.sub(r"(\n  floor:\n(?:    [^\n]*\n)*?    planes:\s*)(\[\[[^\n]*\]\]|\n(?:    - [^\n]*\n)+)",
                      lambda m: m.group(1) + "[" + new + "]" + ("\n" if m.group(2).endswith("\n") else ""), text, count=1)
    dst.mkdir(parents=True, exist_ok=True)
    for p in src.iterdir():
        if p.name != "dataset.yaml" and not (dst / p.name).exists():
            (dst / p.name).symlink_to(p.resolve())
    (dst / "dataset.yaml").write_text(text)


def derived_tracking(base_tracking, base_ds, ds):
    """The tracking the tracking stage gives ``ds`` (an edited copy of ``base_ds``): board poses
    scaled by the squares' ratio, marker-frame planes from the declared planes (module docstring)."""
    from planecal.geometry import invert_rigid, transform_planes
    from planecal.tracking.result import FrameTrack

    def ratio(marker):
        return ds.markers[marker].square_mm / base_ds.markers[marker].square_mm

    phantoms = {}
    for name, p in base_tracking.phantoms.items():
        T = np.asarray(p.camera_from_phantom, float).copy()
        if p.source == "pose_image" and ds.phantoms[name].marker:
            T[:3, 3] *= ratio(ds.phantoms[name].marker)
        phantoms[name] = replace(p, camera_from_phantom=T)
    seqs = {}
    for name, s in base_tracking.sequences.items():
        planes = ds.phantoms[s.phantom].planes
        frames = []
        for f in s.frames:
            T = np.asarray(f.camera_from_marker, float).copy()
            T[:3, 3] *= ratio("probe")
            pm = None if planes is None else transform_planes(invert_rigid(T) @ phantoms[s.phantom].camera_from_phantom,
                                                              np.asarray(planes, float))
            frames.append(FrameTrack(f.id, T, f.rms_px, f.n_points, pm, f.wires_marker, f.ultrasound, f.plus_index,
                                     f.corners))
        seqs[name] = replace(s, frames=frames)
    return replace(base_tracking, phantoms=phantoms, sequences=seqs)


# --------------------------------------------------------------------------- judging
def fan_grid(ds) -> np.ndarray:
    """32 x 24 pixels of the image, those inside the fan mask (all without a mask)."""
    from planecal.io.images import read_image

    w, h = ds.ultrasound.image_size
    u, v = np.meshgrid(np.linspace(0, w - 1, 32), np.linspace(0, h - 1, 24))
    g = np.column_stack([u.ravel(), v.ravel()])
    if ds.ultrasound.mask is not None:
        m = read_image(ds.ultrasound.mask)
        m = m if m.ndim == 2 else m[..., 0]
        g = g[m[np.round(g[:, 1]).astype(int), np.round(g[:, 0]).astype(int)] > 0]
    return g


def error_mm(cal, truth, grid) -> float:
    return float(np.sqrt(np.mean(np.sum((cal.image_to_marker(grid) - truth.image_to_marker(grid)) ** 2, axis=1))))


def calibrate_case(ds, tracking, segments, truth, grid, frame_ids=None, *, timing: bool = False) -> dict:
    """One calibration as planecal calibrate does it, judged against the truth."""
    from planecal.errors import PlanecalError
    from planecal.estimation.procedure import calibrate_sequence, primary_sequence
    from planecal.measurements import dataset_measurements
    from planecal.trust.declared import declared_geometry

    meas = dataset_measurements(ds, tracking, segments)
    name = primary_sequence(meas)
    decl = declared_geometry(ds, tracking, name)
    row = {}
    t0 = time.process_time()
    try:
        out = calibrate_sequence(meas[name], frame_ids, declared=decl)
    except PlanecalError as exc:
        return {"status": "refused", "reason": str(exc)[:300], "err_mm": None}
    row["cpu_s"] = time.process_time() - t0
    if timing:  # the same calibration without the declared checks (the trials' path)
        t0 = time.process_time()
        calibrate_sequence(meas[name], frame_ids)
        row["cpu_without_checks_s"] = time.process_time() - t0
    d = out.diagnostics
    pl = ((d.get("consistency") or {}).get("planes") or {}).get("planes") or [{}]
    u = out.uncertainty or {}
    row.update(status="ok", err_mm=error_mm(out.calibration, truth, grid), confident=bool(d["confident"]),
               consistent=bool(d.get("consistent", True)), n_warnings=len(out.warnings),
               reasons=" | ".join(r[:90] for r in d.get("reasons", [])),
               notes=" | ".join(w[:60] for w in out.warnings if w not in d.get("reasons", [])),
               p95_mm=(u.get("point_error_mm") or {}).get("p95"), competitor_resolved=d["competing_models"].get("resolved"),
               offset_mm=pl[0].get("offset_mm"), offset_std_mm=pl[0].get("offset_std_mm"), tilt_deg=pl[0].get("tilt_deg"),
               plane_p=pl[0].get("p_value"), n_frames=len(out.frames_used))
    return row


def outcome(row) -> str:
    if row["status"] == "refused":
        return "refused"
    right = row["err_mm"] <= RIGHT_MM
    return {(True, True): "right_confident", (True, False): "right_not_confident",
            (False, False): "wrong_not_confident", (False, True): "miss"}[(right, row["confident"])]


def table(rows) -> str:
    """The Markdown table of outcomes per class."""
    classes = list(dict.fromkeys(r["class"] for r in rows))
    head = ("| class | n | right, confident | right, not confident (false alarm) | wrong, not confident | "
            "wrong and confident (miss) | misses > 2 mm | refused | exit 3 | error mm (median, max) |")
    L = [head, "|" + "---|" * 10]
    for c in classes:
        rs = [r for r in rows if r["class"] == c]
        k = {o: sum(outcome(r) == o for r in rs) for o in ("right_confident", "right_not_confident",
                                                           "wrong_not_confident", "miss", "refused")}
        big = sum(outcome(r) == "miss" and r["err_mm"] > MISS_MM for r in rs)
        e = [r["err_mm"] for r in rs if r["err_mm"] is not None]
        ex3 = sum(r["status"] == "ok" and not r["consistent"] for r in rs)
        L.append(f"| {c} | {len(rs)} | {k['right_confident']} | {k['right_not_confident']} | {k['wrong_not_confident']} | "
                 f"{k['miss']} | {big} | {k['refused']} | {ex3} | "
                 + (f"{np.median(e):.2f}, {max(e):.2f}" if e else "-") + " |")
    return "\n".join(L) + "\n"


# --------------------------------------------------------------------------- the sweep
def run(out: Path, quick: bool, verify: bool) -> list:
    from planecal.calibration import Calibration
    from planecal.dataset import load, load_ground_truth

    classes = QUICK["classes"] if quick else SESSION_CLASSES
    faults = QUICK["faults"] if quick else tuple(NUMBER_FAULTS)
    counts = QUICK["frames"] if quick else FRAME_COUNTS
    rows = []

    def add(row, **kw):
        row.update(kw)
        rows.append(row)
        e = "-" if row.get("err_mm") is None else f"{row['err_mm']:.2f}"
        print(f"{row['class']:18s} s{row['seed']} {row.get('variant', ''):16s} {row['status']:8s} err {e:>6s} mm "
              f"confident {row.get('confident')} consistent {row.get('consistent')} {row.get('reasons', '')[:100]}",
              flush=True)

    for cname, (seeds, n_frames, over) in classes.items():
        for seed in seeds:
            t0 = time.time()
            folder = render(out, cname, seed, n_frames, over)
            tracking, segments = track_and_segment(out, folder)
            ds = load(folder)
            truth = Calibration.from_dict(load_ground_truth(folder)["calibration"])
            grid = fan_grid(ds)
            print(f"# {cname} s{seed}: rendered, tracked and segmented in {time.time() - t0:.0f} s", flush=True)
            add(calibrate_case(ds, tracking, segments, truth, grid, timing=True), **{"class": cname, "seed": seed,
                                                                                      "variant": "right"})
            if cname != "good":
                continue
            ids = [f.id for f in tracking.sequences[next(iter(ds.sequences))].frames]
            if not quick:
                for part, sub in (("first 15", ids[:15]), ("last 15", ids[15:30])):
                    add(calibrate_case(ds, tracking, segments, truth, grid, frame_ids=sub),
                        **{"class": "good_15", "seed": seed, "variant": part})
            for k in counts:
                add(calibrate_case(ds, tracking, segments, truth, grid, frame_ids=ids[:k]),
                    **{"class": f"frames_{k}", "seed": seed, "variant": f"first {k}"})
            for fault in faults:
                dst = out / "edited" / f"{folder.name}_{fault}"
                edit_dataset(folder, dst, fault, seed)
                eds = load(dst)
                add(calibrate_case(eds, derived_tracking(tracking, ds, eds), segments, truth, grid),
                    **{"class": fault, "seed": seed, "variant": fault})
    if verify:
        rows_v = verify_derived(out, rows)
        (out / "verify.json").write_text(json.dumps(rows_v, indent=1))
    return rows


def verify_derived(out: Path, rows) -> list:
    """Re-track two edited sessions from their images; compare with the derived tracking."""
    from planecal.dataset import load
    from planecal.tracking import track_dataset

    res = []
    folder = sorted((out / "sessions").glob("good_s*"))[0]
    seed = int(folder.name.split("_s")[1].split("_")[0])
    tracking, _ = track_and_segment(out, folder)
    ds = load(folder)
    for fault in ("floor_+2%", "probe_-2%"):
        dst = out / "edited" / f"{folder.name}_{fault}"
        edit_dataset(folder, dst, fault, seed)
        eds = load(dst)
        real, derived = track_dataset(eds), derived_tracking(tracking, ds, eds)
        seq = next(iter(eds.sequences))
        dp = max(float(np.abs(a.planes_marker - b.planes_marker).max())
                 for a, b in zip(real.sequences[seq].frames, derived.sequences[seq].frames))
        dt = max(float(np.abs(a.camera_from_marker - b.camera_from_marker).max())
                 for a, b in zip(real.sequences[seq].frames, derived.sequences[seq].frames))
        res.append({"seed": seed, "fault": fault, "max_plane_difference": dp, "max_pose_difference": dt})
        print(f"# verify {fault}: re-tracked vs derived: planes differ by {dp:.2e}, poses by {dt:.2e}", flush=True)
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="working folder (sessions, cache, results)")
    p.add_argument("--quick", action="store_true", help="one small session and three wrong numbers (smoke test)")
    p.add_argument("--verify", action="store_true", help="re-track two edited sessions and compare")
    p.add_argument("--clean", action="store_true", help="remove the edited copies afterwards")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0, c0 = time.time(), time.process_time()
    rows = run(out, a.quick, a.verify)
    keys = sorted({k for r in rows for k in r})
    with open(out / "verdict_sweep.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    md = table(rows)
    (out / "verdict_sweep.md").write_text(md)
    print(md)
    cpu = [r for r in rows if r.get("cpu_without_checks_s")]
    if cpu:
        print("CPU per all-frame calibration, with / without the declared checks (median): "
              f"{np.median([r['cpu_s'] for r in cpu]):.3f} / {np.median([r['cpu_without_checks_s'] for r in cpu]):.3f} s")
    print(f"sweep: {time.time() - t0:.0f} s wall, {time.process_time() - c0:.0f} s CPU in this process")
    if a.clean:
        shutil.rmtree(out / "edited", ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
