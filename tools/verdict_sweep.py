"""The verdict's error rates: calibrations of simulated sessions judged against their truth.

Usage::

    nice python tools/verdict_sweep.py --out sweep/            # the full sweep (docs/trust.md's tables)
    nice python tools/verdict_sweep.py --out sweep/ --quick    # a smoke test: one small session, a few cases
    nice python tools/verdict_sweep.py --out sweep/ --verify   # also re-track edited sessions for real
    nice python tools/verdict_sweep.py --out sweep/ --classes good,small_tilt   # a subset of the session classes

Sessions are cached under ``--out`` (rendered, tracked, segmented and their wires detected once):
rerunning the same command after a change of the checks or the model only recalibrates.

Sessions are rendered by ``planecal.simulate.simulate_session`` with seeds that were not used
to design the checks, tracked and segmented once (cached under ``--out``), and calibrated as
``planecal calibrate`` does (the schema's default options and the dataset's declared numbers).
Each calibration is judged against ``ground_truth.yaml``: what a user loads (the calibration exported
for the imaging medium, the scanner's own speed) against the truth for that medium, the RMS distance between the marker-
frame points the estimated and the true calibration map a grid of the fan to (32 x 24 pixels of
the image, those inside the fan mask). Right: at most 1 mm; a miss: wrong (more than 1 mm) and
``confident``; the target is no miss above 2 mm.

Fault classes (the issue's, plus frame counts):

- ``good``: default configuration, right numbers;
- ``back_face``: ``surfaces.second_surface: 0.9``; ``reverberation``: every distracting event a
  reverberation (``distractors.kinds: [reverberation]``, fraction 0.4);
- ``rotation_quarter`` / ``rotation_tenth``: the probe's rotation ranges scaled by 1/4, 1/10;
- ``small_tilt``: the probe tilted less (heading +-15 deg, in-plane tilt +-10, elevation tilt +-8),
  with right numbers, right numbers declared as measured (``_measured``), a board 1 % off, and a
  board 1 % off declared as measured (a wrong measurement: what declaring a number means is that
  it is taken as declared);
- ``good_15``: the first and the last 15 frames of each good session (two calibrations each);
- ``frames_5`` ... ``frames_8``: the first k frames of the good sessions;
- ``floor_+1%`` ... ``probe_-2%``: a board's ``square_mm`` in dataset.yaml declared that much larger
  or smaller than printed; ``plane_tilt_0.5`` ... ``plane_tilt_2``: the floor plane's normal turned
  that many degrees (d kept); ``plane_offset_+2`` ... ``_-5``: its ``d`` moved 2, 3 or 5 mm;
  ``boards_+1%`` ... ``boards_-2%``: every board (the camera's intrinsics board included) declared
  that much larger or smaller than printed (a printer's fit-to-page);
  ``speed_1540``: the calibration medium declared at the scanner's 1540 m/s instead of 1482.

Every calibration is judged twice: as ``planecal calibrate`` gives it on the dataset with its
validation frames (10 wire-phantom frames: the check of :mod:`planecal.trust.validated`), and
without them (the dataset's ``validation`` left out): the two tables of docs/trust.md.

A wrong number is made by editing the written dataset.yaml (the truth is not touched) and
loading the edited dataset. Boards "declared as measured" get ``square_tolerance_mm`` 0.1 mm over
the board's squares (calipers across the board: 0.011 mm for the floor's 9, 0.014 mm for the
probe's 7). Its tracking is derived from the right one as the tracking stage
computes it, without re-detecting the boards: with fixed intrinsics a planar board's PnP
pose scales exactly with its declared square (translation x factor, rotation unchanged), and the
marker-frame planes are ``transform_planes(inv(camera_from_marker) @ camera_from_phantom, planes)``;
the validation frames' poses and the wire phantom's pose scale alike. The intrinsics board's square
does not change the intrinsics (a board's scale is not seen by the camera model).
``--verify`` re-tracks three edited sessions from their images and reports the difference.
"""

from __future__ import annotations

import argparse
import csv
import json
import pickle
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

GOOD_SEEDS = (9101, 9102, 9103, 9104, 9105, 9106, 9107, 9108, 9109, 9110)
SMALL_TILT = {"motion": {"heading_deg": 15.0, "inplane_tilt_deg": 10.0, "elevation_tilt_deg": 8.0}}
SESSION_CLASSES = {
    # name: (seeds, frames, config overrides)
    "good": (GOOD_SEEDS, 30, {}),
    "small_tilt": ((9601, 9602, 9603, 9604), 30, SMALL_TILT),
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
    "boards_+1%": ("every_square", 1.01), "boards_-1%": ("every_square", 0.99),
    "boards_+2%": ("every_square", 1.02), "boards_-2%": ("every_square", 0.98),
    "plane_tilt_0.5": ("plane_tilt", 0.5), "plane_tilt_1": ("plane_tilt", 1.0), "plane_tilt_2": ("plane_tilt", 2.0),
    "plane_offset_+2": ("plane_offset", 2.0), "plane_offset_-2": ("plane_offset", -2.0),
    "plane_offset_+3": ("plane_offset", 3.0), "plane_offset_-3": ("plane_offset", -3.0),
    "plane_offset_+5": ("plane_offset", 5.0), "plane_offset_-5": ("plane_offset", -5.0),
    "speed_1540": ("speed", 1540.0),
}
#: Edits applied to the small-tilt sessions (class name: small_tilt_<edit>); "measured": the boards
#: declared as measured (square_tolerance_mm) on top of the edit.
SMALL_TILT_FAULTS = {
    "measured": (), "floor_+1%": ("floor_+1%",), "floor_-1%": ("floor_-1%",), "probe_+1%": ("probe_+1%",),
    "probe_-1%": ("probe_-1%",), "boards_-1%": ("boards_-1%",), "floor_-1%_measured": ("floor_-1%",),
}
#: Calipers across the board: 0.1 mm over its squares.
MEASURED_ACROSS_MM = 0.1
QUICK = {"classes": {"good": ((9001,), 12, {})}, "faults": ("floor_+2%", "boards_-1%", "plane_offset_+3"),
         "frames": (6,), "small": ()}

SMALL_SESSION = {"n_intrinsics_images": 8, "n_multi_plane": 4, "n_validation": 10, "workers": 2}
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
    """(tracking, segments, wires) of a session folder, cached."""
    cache = out / "cache" / f"{folder.name}.pkl"
    if cache.exists():
        res = pickle.loads(cache.read_bytes())
        if len(res) == 3:
            return res
    from planecal.dataset import load
    from planecal.segmentation.driver import segment_dataset
    from planecal.tracking import track_dataset
    from planecal.wires.driver import detect_wires_dataset

    ds = load(folder)
    res = (track_dataset(ds), segment_dataset(ds)["sequences"], detect_wires_dataset(ds))
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_bytes(pickle.dumps(res))
    return res


# --------------------------------------------------------------------------- wrong numbers
def _edit(raw: dict, fault: str, seed: int) -> None:
    """One wrong number in the parsed dataset.yaml ``raw`` (in place)."""
    what, value = NUMBER_FAULTS[fault]
    if what in ("floor_square", "probe_square"):
        b = raw["markers"]["floor" if what == "floor_square" else "probe"]
        b["square_mm"] = round(float(b["square_mm"]) * value, 6)
    elif what == "every_square":
        for b in [*raw["markers"].values(), raw["camera"]["calibration"]["board"]]:
            b["square_mm"] = round(float(b["square_mm"]) * value, 6)
    elif what == "speed":
        raw["speed_of_sound_m_s"]["calibration_medium"] = value
    else:
        plane = np.asarray(raw["phantoms"]["floor"]["planes"][0], float)
        if what == "plane_tilt":  # about the floor marker's x or y axis, by seed
            a = np.radians(value)
            axis = np.eye(3)[seed % 2]
            n = plane[:3] * np.cos(a) + np.cross(axis, plane[:3]) * np.sin(a)
            plane = np.concatenate([n / np.linalg.norm(n), plane[3:]])
        else:
            plane = plane + np.array([0, 0, 0, value])
        raw["phantoms"]["floor"]["planes"][0] = [round(float(x), 10) for x in plane]


def declare_measured(raw: dict, across_mm: float = MEASURED_ACROSS_MM) -> None:
    """Every marker board declared as measured: ``square_tolerance_mm`` = ``across_mm`` over its
    squares along the longer side (in place)."""
    for b in raw["markers"].values():
        b["square_tolerance_mm"] = round(across_mm / (int(b["columns"]) + 1), 6)


def edit_dataset(src: Path, dst: Path, faults=(), seed: int = 0, *, measured: bool = False) -> None:
    """Copy the dataset's yaml beside the same files with the ``faults`` applied (and the boards
    declared as measured)."""
    import yaml

    from planecal.simulate.writer import dump_yaml

    raw = yaml.safe_load((src / "dataset.yaml").read_text())
    for f in faults:
        _edit(raw, f, seed)
    if measured:
        declare_measured(raw)
    dst.mkdir(parents=True, exist_ok=True)
    for p in src.iterdir():
        if p.name not in ("dataset.yaml", "ground_truth.yaml") and not (dst / p.name).exists():
            (dst / p.name).symlink_to(p.resolve())
    dump_yaml(raw, dst / "dataset.yaml")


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

    def sequence(s, planes):
        frames = []
        for f in s.frames:
            T = np.asarray(f.camera_from_marker, float).copy()
            T[:3, 3] *= ratio("probe")
            pm = None if planes is None else transform_planes(invert_rigid(T) @ phantoms[s.phantom].camera_from_phantom,
                                                              np.asarray(planes, float))
            frames.append(FrameTrack(f.id, T, f.rms_px, f.n_points, pm, f.wires_marker, f.ultrasound, f.plus_index,
                                     f.corners))
        return replace(s, frames=frames)

    seqs = {name: sequence(s, ds.phantoms[s.phantom].planes) for name, s in base_tracking.sequences.items()}
    val = None if base_tracking.validation is None else sequence(base_tracking.validation, None)
    return replace(base_tracking, phantoms=phantoms, sequences=seqs, validation=val)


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


def judged(out, truth):
    """(the calibration a user loads, its truth): the exported calibration (for the imaging medium)
    against the simulation's truth for that medium (``truth`` is the ground-truth document)."""
    from planecal.dataset.truth import truth_for_speed

    speed = out.imaging.imaging_speed if out.imaging is not None else truth["ultrasound_model"]["speed_calibration_medium_m_s"]
    return out.exported, truth_for_speed(truth, speed)


def _row(out, truth, grid) -> dict:
    d = out.diagnostics
    pl = ((d.get("consistency") or {}).get("planes") or {}).get("planes") or [{}]
    ax = (d.get("consistency") or {}).get("speed_of_sound") or {}
    val = d.get("validation") or {}
    basis = d.get("accuracy_basis") or {}
    u = out.uncertainty or {}
    return dict(status="ok", err_mm=error_mm(*judged(out, truth), grid), confident=bool(d["confident"]),
                consistent=bool(d.get("consistent", True)), n_warnings=len(out.warnings),
                reasons=" | ".join(r[:90] for r in d.get("reasons", [])),
                notes=" | ".join(w[:60] for w in out.warnings if w not in d.get("reasons", [])),
                p95_mm=(u.get("point_error_mm") or {}).get("p95"), competitor_resolved=d["competing_models"].get("resolved"),
                offset_mm=pl[0].get("offset_mm"), offset_std_mm=pl[0].get("offset_std_mm"), tilt_deg=pl[0].get("tilt_deg"),
                plane_p=pl[0].get("p_value"), n_frames=len(out.frames_used), axial_ratio=ax.get("ratio"),
                axial_disagrees=ax.get("disagrees"), pra_mm=val.get("pra_mm"), pra_predicted_mm=val.get("predicted_pra_mm"),
                validation_statistic_mm=val.get("statistic_mm"), validation_critical_mm=val.get("critical_mm"),
                validation_consistent=val.get("consistent"),
                unverified=" | ".join(r["number"] for r in basis.get("numbers", []) if r["status"] == "unverified"))


def calibrate_case(ds, tracking, segments, truth, grid, frame_ids=None, *, wires=None, timing: bool = False) -> list:
    """One calibration as planecal calibrate does it, judged against the truth: the rows without
    and (with ``wires`` and validation frames) with the validation."""
    from planecal.errors import PlanecalError
    from planecal.estimation.procedure import calibrate_sequence, primary_sequence
    from planecal.measurements import dataset_measurements
    from planecal.trust.declared import declared_geometry
    from planecal.trust.validated import validate

    meas = dataset_measurements(ds, tracking, segments)
    name = primary_sequence(meas)
    decl = declared_geometry(ds, tracking, name)
    extra = {}
    t0 = time.process_time()
    try:
        out = calibrate_sequence(meas[name], frame_ids, declared=decl)
    except PlanecalError as exc:
        row = {"status": "refused", "reason": str(exc)[:300], "err_mm": None}
        return [dict(row, validation=False)] + ([dict(row, validation=True)] if wires is not None else [])
    extra["cpu_s"] = time.process_time() - t0
    if timing:  # the same calibration without the declared checks (the trials' path)
        t0 = time.process_time()
        calibrate_sequence(meas[name], frame_ids)
        extra["cpu_without_checks_s"] = time.process_time() - t0
    rows = [dict(_row(out, truth, grid), validation=False, **extra)]
    if wires is not None and ds.validation is not None:
        t0 = time.process_time()
        v = validate(out, ds, tracking, wires, decl)
        rows.append(dict(_row(v, truth, grid), validation=True, cpu_validation_s=time.process_time() - t0))
    return rows


def outcome(row) -> str:
    if row["status"] == "refused":
        return "refused"
    right = row["err_mm"] <= RIGHT_MM
    return {(True, True): "right_confident", (True, False): "right_not_confident",
            (False, False): "wrong_not_confident", (False, True): "miss"}[(right, row["confident"])]


def table(rows, validation: bool) -> str:
    """The Markdown table of outcomes per class, with or without the validation frames."""
    rows = [r for r in rows if r.get("validation") == validation]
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
def run(out: Path, quick: bool, verify: bool, only=None) -> list:
    from planecal.dataset import load, load_ground_truth

    classes = QUICK["classes"] if quick else {k: v for k, v in SESSION_CLASSES.items() if not only or k in only}
    faults = QUICK["faults"] if quick else tuple(NUMBER_FAULTS)
    counts = QUICK["frames"] if quick else FRAME_COUNTS
    small = QUICK["small"] if quick else tuple(SMALL_TILT_FAULTS)
    rows = []

    def add(case_rows, **kw):
        for row in case_rows:
            row.update(kw)
            rows.append(row)
            e = "-" if row.get("err_mm") is None else f"{row['err_mm']:.2f}"
            print(f"{row['class']:24s} s{row['seed']} {'val' if row['validation'] else '   '} {row['status']:8s} err {e:>6s} mm "
                  f"confident {row.get('confident')} consistent {row.get('consistent')} {row.get('reasons', '')[:100]}",
                  flush=True)

    def edited(folder, ds, tracking, name, faults_, seed, measured=False):
        dst = out / "edited" / f"{folder.name}_{name}"
        edit_dataset(folder, dst, faults_, seed, measured=measured)
        eds = load(dst)
        return eds, derived_tracking(tracking, ds, eds)

    for cname, (seeds, n_frames, over) in classes.items():
        for seed in seeds:
            t0 = time.time()
            folder = render(out, cname, seed, n_frames, over)
            tracking, segments, wires = track_and_segment(out, folder)
            ds = load(folder)
            truth = load_ground_truth(folder)
            grid = fan_grid(ds)
            print(f"# {cname} s{seed}: rendered, tracked and segmented in {time.time() - t0:.0f} s", flush=True)
            add(calibrate_case(ds, tracking, segments, truth, grid, wires=wires, timing=True),
                **{"class": cname, "seed": seed, "variant": "right"})
            if cname == "small_tilt":
                for name in small:
                    eds, etr = edited(folder, ds, tracking, name, SMALL_TILT_FAULTS[name], seed,
                                      measured=name.startswith("measured") or name.endswith("_measured"))
                    add(calibrate_case(eds, etr, segments, truth, grid, wires=wires),
                        **{"class": f"small_tilt_{name}", "seed": seed, "variant": name})
            if cname != "good":
                continue
            ids = [f.id for f in tracking.sequences[next(iter(ds.sequences))].frames]
            if not quick:
                for part, sub in (("first 15", ids[:15]), ("last 15", ids[15:30])):
                    add(calibrate_case(ds, tracking, segments, truth, grid, frame_ids=sub, wires=wires),
                        **{"class": "good_15", "seed": seed, "variant": part})
            for k in counts:
                add(calibrate_case(ds, tracking, segments, truth, grid, frame_ids=ids[:k], wires=wires),
                    **{"class": f"frames_{k}", "seed": seed, "variant": f"first {k}"})
            for fault in faults:
                eds, etr = edited(folder, ds, tracking, fault, (fault,), seed)
                add(calibrate_case(eds, etr, segments, truth, grid, wires=wires),
                    **{"class": fault, "seed": seed, "variant": fault})
    if verify:
        rows_v = verify_derived(out)
        (out / "verify.json").write_text(json.dumps(rows_v, indent=1))
    return rows


def verify_derived(out: Path) -> list:
    """Re-track edited sessions from their images; compare with the derived tracking."""
    from planecal.dataset import load
    from planecal.tracking import track_dataset

    res = []
    folder = sorted((out / "sessions").glob("good_s*"))[0]
    seed = int(folder.name.split("_s")[1].split("_")[0])
    tracking, _, _ = track_and_segment(out, folder)
    ds = load(folder)
    for fault in ("floor_+2%", "probe_-2%", "boards_-1%"):
        dst = out / "edited" / f"{folder.name}_{fault}"
        edit_dataset(folder, dst, (fault,), seed)
        eds = load(dst)
        real, derived = track_dataset(eds), derived_tracking(tracking, ds, eds)
        seq = next(iter(eds.sequences))
        pairs = list(zip(real.sequences[seq].frames, derived.sequences[seq].frames))
        dp = max(float(np.abs(a.planes_marker - b.planes_marker).max()) for a, b in pairs)
        pairs += list(zip(real.validation.frames, derived.validation.frames)) if real.validation else []
        dt = max(float(np.abs(a.camera_from_marker - b.camera_from_marker).max()) for a, b in pairs)
        dph = max(float(np.abs(np.asarray(real.phantoms[k].camera_from_phantom) - derived.phantoms[k].camera_from_phantom).max())
                  for k in real.phantoms)
        res.append({"seed": seed, "fault": fault, "max_plane_difference": dp, "max_pose_difference": dt,
                    "max_phantom_pose_difference": dph})
        print(f"# verify {fault}: re-tracked vs derived: planes differ by {dp:.2e}, poses (with the validation frames) "
              f"by {dt:.2e}, phantom poses by {dph:.2e}", flush=True)
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="working folder (sessions, cache, results)")
    p.add_argument("--quick", action="store_true", help="one small session and three wrong numbers (smoke test)")
    p.add_argument("--verify", action="store_true", help="re-track three edited sessions and compare")
    p.add_argument("--classes", default="", help="comma-separated session classes to run (default: all)")
    p.add_argument("--clean", action="store_true", help="remove the edited copies afterwards")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    only = {c for c in a.classes.split(",") if c}
    unknown = only - set(SESSION_CLASSES)
    if unknown:
        p.error(f"--classes: unknown {sorted(unknown)} (have: {', '.join(SESSION_CLASSES)})")
    t0, c0 = time.time(), time.process_time()
    rows = run(out, a.quick, a.verify, only)
    keys = sorted({k for r in rows for k in r})
    with open(out / "verdict_sweep.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    md = ("## Without the validation frames\n\n" + table(rows, False) + "\n## With the validation frames\n\n"
          + table(rows, True))
    (out / "verdict_sweep.md").write_text(md)
    print(md)
    cpu = [r for r in rows if r.get("cpu_without_checks_s")]
    if cpu:
        print("CPU per all-frame calibration, with / without the declared checks (median): "
              f"{np.median([r['cpu_s'] for r in cpu]):.3f} / {np.median([r['cpu_without_checks_s'] for r in cpu]):.3f} s")
    cv = [r["cpu_validation_s"] for r in rows if r.get("cpu_validation_s")]
    if cv:
        print(f"CPU of the validation check per calibration (median): {np.median(cv):.3f} s")
    print(f"sweep: {time.time() - t0:.0f} s wall, {time.process_time() - c0:.0f} s CPU in this process")
    if a.clean:
        shutil.rmtree(out / "edited", ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
