"""The figures of docs/robust_estimation.md: one robust-estimation loop, before and after.

Every subcommand writes JSON (or CSV) that ``compare`` reads. Subcommands that only call the
public API (``known``, ``unknown``, ``trials``, ``competing``) run on any version of planecal, so
the "before" figures come from the same script with an older checkout on ``PYTHONPATH``::

    git archive 6a7da19 src | tar -x -C /tmp/planecal-before      # the commit before the loop
    PYTHONPATH=/tmp/planecal-before/src python tools/robust_estimation.py known --out before/known.json
    PYTHONPATH=src                      python tools/robust_estimation.py known --out after/known.json
    python tools/robust_estimation.py compare-known before/known.json after/known.json

``mask-vs-weights`` needs the shared loop (this version). Run from the repository root with
``OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1`` for the CPU times. Inputs:
``results/sim_default/measurements.json`` (``snakemake --cores 2 results/sim_default/measurements.json``),
``data/sim_default/ground_truth.yaml`` and ``data/plus-single-wall``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

MEAS = "results/sim_default/measurements.json"
TRACKING = "results/sim_default/tracking.json"
SEGMENTS = "results/sim_default/segments.json"
SIM = "data/sim_default"
STUDY_SEED = 2026


def _dump(path, obj):
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(obj, indent=1, sort_keys=True, default=float))


def _truth(root=SIM):
    from planecal.dataset import load_ground_truth

    return load_ground_truth(root)["calibration_obj"]


def _map_mm(cal, ref, size=(640, 480)):
    from planecal.evaluation.accuracy import calibration_error

    return calibration_error(cal, ref, size).mapping_rms_mm


# --- known plane: byte identity ------------------------------------------------------------


def cmd_known(a):
    """ransac() on 20 realistic instances and calibrate_sequence on the default session."""
    from planecal.estimation.procedure import calibrate_sequence
    from planecal.measurements.plane_lines import load_measurements
    from planecal.robust import ransac
    from planecal.simulate.instances import realistic_instance

    out = {"ransac": [], "sequence": {}}
    for seed in range(20):
        inst = realistic_instance(np.random.default_rng(1000 + seed), n_frames=30, noise_px=0.5, outlier_fraction=0.4)
        r = ransac(inst.planes, inst.segments, threshold_px=3.0, seed=seed, frames=inst.frames)
        out["ransac"].append({"matrix": [repr(float(x)) for x in r.calibration.matrix.ravel()],
                              "inliers": r.inliers.astype(int).tolist(), "iterations": r.iterations,
                              "score": repr(r.score), "confident": r.confident,
                              "map_mm_vs_truth": _map_mm(r.calibration, inst.truth)})
    for name, m in load_measurements(MEAS).items():
        t0 = time.process_time()
        o = calibrate_sequence(m)
        d = json.loads(json.dumps(o.to_dict(), default=float))
        d["cpu_s"] = time.process_time() - t0
        out["sequence"][name] = d
    _dump(a.out, out)


def _apart_mm(ma, mb, size=(640, 480)):
    from planecal.calibration import Calibration

    return _map_mm(Calibration.from_matrix(np.asarray(ma, float).reshape(4, 4)),
                   Calibration.from_matrix(np.asarray(mb, float).reshape(4, 4)), size)


def cmd_compare_known(a):
    A, B = (json.loads(Path(p).read_text()) for p in (a.before, a.after))
    same = sum(x == y for x, y in zip(A["ransac"], B["ransac"]))
    apart = [_apart_mm([float(v) for v in x["matrix"]], [float(v) for v in y["matrix"]]) for x, y in zip(A["ransac"], B["ransac"])]
    inl = sum(x["inliers"] == y["inliers"] for x, y in zip(A["ransac"], B["ransac"]))
    its = sum(x["iterations"] == y["iterations"] for x, y in zip(A["ransac"], B["ransac"]))
    dt = [abs(x["map_mm_vs_truth"] - y["map_mm_vs_truth"]) for x, y in zip(A["ransac"], B["ransac"])]
    print(f"ransac() on 20 realistic instances: {same}/20 byte-identical; inliers identical {inl}/20, iterations {its}/20; "
          f"models apart max {max(apart):.2e} mm (median {np.median(apart):.2e}); error vs truth changed at most {max(dt):.2e} mm")
    for name in A["sequence"]:
        x, y = dict(A["sequence"][name]), dict(B["sequence"][name])
        cx, cy = x.pop("cpu_s"), y.pop("cpu_s")
        diff = sorted(k for k in set(x) | set(y) if x.get(k) != y.get(k))
        extra = ""
        if diff:
            dx, dy = x.get("diagnostics", {}), y.get("diagnostics", {})
            extra = (f"; final calibrations apart {_apart_mm(x['matrix'], y['matrix']):.2e} mm, inliers identical "
                     f"{x['inliers'] == y['inliers']}, iterations {x['ransac_iterations']} -> {y['ransac_iterations']}, "
                     f"warnings identical {x['warnings'] == y['warnings']}, confident {dx.get('confident')} -> {dy.get('confident')}, "
                     f"diagnostics keys differing: {sorted(k for k in set(dx) | set(dy) if dx.get(k) != dy.get(k))}")
        print(f"calibrate_sequence({name}): {'identical' if not diff else 'differs in ' + ', '.join(diff)}{extra}; "
              f"cpu {cx:.2f} -> {cy:.2f} s")


# --- unknown plane ---------------------------------------------------------------------------


def _sim_as_unknown_plane():
    """The default session's single-plane sweep with the floor's pose hidden: PoseFrames from
    its tracking and detections (the detector's ranking, real back faces and reverberations)."""
    from planecal.tracking.result import TrackingResult
    from planecal.unknown_plane.procedure import frames_from_tracking

    track = TrackingResult.from_dict(json.loads(Path(TRACKING).read_text())).sequences["single_plane"]
    seg = json.loads(Path(SEGMENTS).read_text())["sequences"]["single_plane"]
    return frames_from_tracking(track, seg)


def _unknown_row(frames, truth, plane, seed, size, label=None):
    from planecal.errors import PlanecalError
    from planecal.unknown_plane import calibrate_unknown_plane
    from planecal.unknown_plane.options import PlaneUnknownOptions

    opts = PlaneUnknownOptions().replace(ransac={"seed": seed})
    t0 = time.process_time()
    try:
        up = calibrate_unknown_plane(frames, options=opts, image_size=size, jackknife=False)
    except PlanecalError as exc:
        return {"seed": seed, "session": label, "status": type(exc).__name__, "reason": str(exc)[:200],
                "cpu_s": time.process_time() - t0}
    o = up.outcome
    row = {"seed": seed, "session": label, "status": "ok", "iterations": o.iterations, "confident_ransac": bool(o.confident),
           "inlier_frames": len(o.inlier_frames), "cpu_s": time.process_time() - t0}
    if truth is not None:
        row["map_mm_vs_truth"] = _map_mm(o.calibration, truth, size)
    if plane is not None:
        row["normal_deg"] = float(np.degrees(np.arccos(min(1.0, abs(up.plane[:3] @ plane[:3])))))
    return row


def cmd_unknown(a):
    """calibrate_unknown_plane on unknown_plane_session seeds, on the default session's sweep
    (floor pose hidden) and on data/plus-single-wall."""
    from planecal.dataset import load_ground_truth
    from planecal.geometry import transform_planes
    from planecal.simulate.instances import unknown_plane_session

    out = {"session": [], "sim_default": [], "plus": None}
    for seed in range(a.seeds):
        frames, cal, plane = unknown_plane_session(np.random.default_rng(seed), 40, noise_px=0.3, outlier_fraction=0.25)
        out["session"].append(_unknown_row(frames, cal, plane, 0, (640, 480), label=seed))
    frames = _sim_as_unknown_plane()
    gt = load_ground_truth(SIM)
    from planecal.dataset import load

    ds = load(SIM)
    plane = transform_planes(np.asarray(gt["phantoms"]["floor"]["camera_from_phantom"]), ds.phantoms["floor"].planes[0])
    plane = plane / np.linalg.norm(plane[:3])
    for seed in range(a.seeds):
        out["sim_default"].append(_unknown_row(frames, gt["calibration_obj"], plane, seed, tuple(ds.ultrasound.image_size)))
    if not a.skip_plus:
        import subprocess
        import sys

        doc = Path(a.out).with_name(Path(a.out).stem + "_plus.json")
        t0 = time.time()
        subprocess.run([sys.executable, "-m", "planecal", "calibrate", "data/plus-single-wall", "--out", str(doc)],
                       check=True, capture_output=True)
        d = json.loads(doc.read_text())
        out["plus"] = {"document": str(doc), "wall_s": time.time() - t0,
                       **{k: d.get(k) for k in ("rotation", "translation", "scale", "ransac_iterations", "ransac_confident",
                                                 "rms_px", "inlier_frames", "warnings")}}
    _dump(a.out, out)


def _summary(rows):
    ok = [r for r in rows if r["status"] == "ok"]
    def med(k):
        v = [r[k] for r in ok if k in r]
        return float(np.median(v)) if v else float("nan")
    return {"runs": len(rows), "ok": len(ok), "confident": sum(r["confident_ransac"] for r in ok),
            "iterations_median": med("iterations"), "iterations_max": max((r["iterations"] for r in ok), default=0),
            "map_mm_median": med("map_mm_vs_truth"), "map_mm_max": max((r.get("map_mm_vs_truth", 0) for r in ok), default=0),
            "normal_deg_median": med("normal_deg"), "cpu_s_median": med("cpu_s")}


def cmd_compare_unknown(a):
    A, B = (json.loads(Path(p).read_text()) for p in (a.before, a.after))
    for part in ("session", "sim_default"):
        print(part)
        for tag, X in (("before", A), ("after", B)):
            print(f"  {tag}: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                           for k, v in _summary(X[part]).items()))
    for tag, X in (("before", A), ("after", B)):
        p = X.get("plus")
        if p:
            print(f"plus-single-wall {tag}: iterations {p['ransac_iterations']}, confident {p['ransac_confident']}, "
                  f"rms {p['rms_px']:.4f} px, inlier frames {len(p['inlier_frames'])}, t {p['translation']}, s {p['scale']}")


def cmd_unknown_ablation(a):
    """Why the unknown-plane sweep of the default session failed before: the shared loop with its
    parts switched off, RANSAC seeds 0..seeds-1: one polish level of the normal search (the former
    hypotheses), no promising-model refinement (the former loop refined improvements only), both,
    and the former 0.2 ** rank sampling weights instead of the first-candidate mask."""
    import planecal.estimation.robust_loop as loop
    import planecal.unknown_plane.estimator as est
    import planecal.unknown_plane.robust as urobust
    from planecal.dataset import load_ground_truth
    from planecal.unknown_plane.estimator import flatten_candidates

    frames = _sim_as_unknown_plane()
    truth = load_ground_truth(SIM)["calibration_obj"]
    _, rank, _ = flatten_candidates([f for f in frames if len(f.segments)])
    defaults = (est.POLISH_LEVELS, loop.PROMISING_LO_BUDGET, urobust.FrameSampler)
    variants = {"as is": {}, "one polish level": {"polish": 1}, "no promising LO": {"promising": 0},
                "both off": {"polish": 1, "promising": 0}, "weights 0.2^rank": {"weights": True}}
    out = {}
    for name, v in variants.items():
        est.POLISH_LEVELS = v.get("polish", defaults[0])
        loop.PROMISING_LO_BUDGET = v.get("promising", defaults[1])
        urobust.FrameSampler = ((lambda owner, mask, S, rng: WeightedFrameSampler(owner, 0.2 ** rank, S, rng))
                                if v.get("weights") else defaults[2])
        rows = [_unknown_row(frames, truth, None, s, (640, 480)) for s in range(a.seeds)]
        out[name] = rows
        ok = [r for r in rows if r["status"] == "ok"]
        print(f"{name}: confident {sum(r['confident_ransac'] for r in ok)}/{len(rows)}, samples "
              f"{[r['iterations'] for r in ok]}, > 2 mm from the truth in {sum(r['map_mm_vs_truth'] > 2 for r in ok)}")
    est.POLISH_LEVELS, loop.PROMISING_LO_BUDGET, urobust.FrameSampler = defaults
    _dump(a.out, out)


# --- mask or weights --------------------------------------------------------------------------


class WeightedFrameSampler:
    """The alternative to masks: frames uniformly, then a measurement with probability
    proportional to its weight; ``required`` is exact for this sampling (``q_f`` = the weight
    share of the frame's inliers)."""

    def __init__(self, frame_idx, weights, sample_size, rng):
        self.frame_idx = np.asarray(frame_idx)
        self.w = np.asarray(weights, float)
        self.frames = np.unique(self.frame_idx[self.w > 0])
        self.n_frames, self.m, self.rng = len(self.frames), int(sample_size), rng
        self.members = [np.flatnonzero((self.frame_idx == f) & (self.w > 0)) for f in self.frames]
        self.cum = [np.cumsum(self.w[k]) / self.w[k].sum() for k in self.members]

    def draw(self, B):
        out = np.empty((B, self.m), int)
        for b in range(B):
            fs = self.rng.choice(self.n_frames, self.m, replace=False)
            for j, f in enumerate(fs):
                out[b, j] = self.members[f][min(int(np.searchsorted(self.cum[f], self.rng.random(), side="right")),
                                                len(self.members[f]) - 1)]
        return out

    def required(self, inliers, confidence):
        from planecal.estimation.robust_loop import required_iterations

        W = np.array([self.w[k].sum() for k in self.members])
        q = np.array([self.w[k][inliers[k]].sum() for k in self.members]) / W
        return required_iterations(q, confidence, self.m)


def _known_ransac_model(arr, weights, seed, ro):
    """RANSAC's own model on one trial's measurements with a given sampler ("mask": the
    prior's mask, or weights)."""
    from planecal.estimation.ransac import MinimalSolverEstimator, solve_minimal_batch
    from planecal.estimation.robust_loop import FrameSampler, run_ransac
    from planecal.estimation.scoring import check_inputs

    prob = check_inputs(arr.planes, arr.segments, ro.threshold_px, ro.confidence, arr.frames, arr.line_ids,
                        arr.plane_ids, None, 4)
    rng = np.random.default_rng(seed)
    est = MinimalSolverEstimator(prob, ro.threshold_px, lambda P, S: solve_minimal_batch(P, S, on_complex="nearest"),
                                 rng, 4)
    w = np.asarray(weights, float)[prob.idx]
    if np.all((w == 0) | (w == 1)):
        sampler = FrameSampler(prob.frame_idx, w > 0, 4, rng)
    else:
        sampler = WeightedFrameSampler(prob.frame_idx, w, 4, rng)
    run = run_ransac(est, sampler, confidence=ro.confidence, min_iterations=ro.min_iterations,
                     max_iterations=ro.max_iterations, batch_size=ro.batch_size)
    return run, sampler, prob


def _expected_samples(q_per_frame, m, confidence=0.999):
    from planecal.estimation.robust_loop import required_iterations

    return required_iterations(q_per_frame, confidence, m)


def cmd_mask_vs_weights(a):
    """Known plane: RANSAC's own model with the prior's mask vs demoted candidates drawn with
    weight 0.2, on the default session's trials (N = 20) and on the synthetic back-face
    sessions of tests/test_competing.py. Unknown plane: samples to confidence (exact formula,
    at the true inliers) and runs, for three samplings: all candidates uniform, the detector's
    first candidate only (mask), weights 0.2 ** rank."""
    from planecal.estimation.options import RansacOptions
    from planecal.estimation.ransac import assign_inliers
    from planecal.measurements.plane_lines import load_measurements
    from planecal.study.trials import draw_frames, trial_seed

    ro = RansacOptions()
    truth = _truth()
    meas = load_measurements(MEAS)["single_plane"]
    known = {"mask": [], "weights_0.2": []}
    for k in range(a.trials):
        fr = draw_frames(meas.frame_ids, 20, trial_seed(STUDY_SEED, "sim_default", meas.name, 20, k))
        arr = meas.arrays(fr)
        inl, _ = assign_inliers(truth, arr.planes, arr.segments, ro.threshold_px, frames=arr.frames,
                                line_ids=arr.line_ids, plane_ids=arr.plane_ids)
        for tag, w in (("mask", arr.sampleable.astype(float)), ("weights_0.2", np.where(arr.sampleable, 1.0, 0.2))):
            run, sampler, prob = _known_ransac_model(arr, w, ro.seed + k, ro)
            known[tag].append({"trial": k, "iterations": run.iterations,
                               "required_at_truth": sampler.required(inl[prob.idx], ro.confidence),
                               "map_mm_vs_truth": _map_mm(run.model, truth)})
    # synthetic: the back face in every frame, noise-free and brighter (tests/test_competing.py)
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_competing import back_face_session

    synth = {}
    for min_it in (50, 1000, 5000):
        for tag in ("mask", "weights_0.2"):
            synth[f"{tag}, min_iterations {min_it}"] = []
        for seed in range(a.synthetic):
            inst, m = back_face_session(prior=True, seed=100 + seed)
            arr = m.arrays()
            for tag, w in (("mask", arr.sampleable.astype(float)), ("weights_0.2", np.where(arr.sampleable, 1.0, 0.2))):
                run, _, _ = _known_ransac_model(arr, w, seed, RansacOptions(threshold_px=3.0, min_iterations=min_it))
                off = float((run.model.translation - inst.truth.translation) @ inst.truth.rotation[:, 1])
                synth[f"{tag}, min_iterations {min_it}"].append(
                    {"seed": 100 + seed, "iterations": run.iterations, "row_offset_mm": off, "back_face": bool(off < -2.0)})
    # unknown plane: exact samples to confidence at the true inliers
    from planecal.simulate.instances import unknown_plane_session

    def qs(frames, true_idx, policy):
        q = []
        for f, t in zip(frames, true_idx):
            C = len(f.segments)
            if C == 0:
                continue
            w = {"uniform": np.ones(C), "first": (np.arange(C) == 0).astype(float), "weights_0.2": 0.2 ** np.arange(C)}[policy]
            q.append(0.0 if t < 0 else w[t] / w.sum())
        return np.array(q)

    policies = ("uniform", "first", "weights_0.2")
    unknown = {"session": {p: [] for p in policies}, "sim_default": {p: [] for p in policies}}
    for seed in range(a.seeds):
        frames, _, _ = unknown_plane_session(np.random.default_rng(seed), 40, noise_px=0.3, outlier_fraction=0.25)
        true_idx = [next(c for c in range(len(f.segments)) if np.allclose(f.segments[c], f.points[c][[0, -1]]))
                    for f in frames]
        for p in policies:
            unknown["session"][p].append(_expected_samples(qs(frames, true_idx, p), 10))
    frames = _sim_as_unknown_plane()
    arr = meas.arrays()
    inl, _ = assign_inliers(truth, arr.planes, arr.segments, ro.threshold_px, frames=arr.frames, line_ids=arr.line_ids,
                            plane_ids=arr.plane_ids)
    true_of = {int(f): int(c) for f, c in zip(arr.frames[inl], arr.line_ids[inl])}
    true_idx = [true_of.get(int(f.id), -1) for f in frames]
    ranks = [t for t in true_idx if t >= 0]
    for p in policies:
        unknown["sim_default"][p].append(_expected_samples(qs(frames, true_idx, p), 10))
    # and the prior's mask on the same sweep (the known-plane path's treatment)
    dem = {f.id: f.demoted for f in meas.frames}
    q = []
    for f, t in zip(frames, true_idx):
        s = ~dem[f.id] if f.id in dem else np.ones(len(f.segments), bool)
        if len(f.segments) and s.any():
            q.append(0.0 if t < 0 or not s[t] else 1.0 / s.sum())
    unknown["sim_default"]["prior_mask"] = [_expected_samples(np.array(q), 10)]
    unknown["sim_default_true_rank_counts"] = {str(r): ranks.count(r) for r in sorted(set(ranks))}
    unknown["sim_default_frames_without_true"] = sum(t < 0 for t in true_idx)
    _dump(a.out, {"known_default_trials_N20": known, "known_synthetic_back_face": synth, "unknown_expected": unknown})
    _print_mask_vs_weights(a.out)


def _print_mask_vs_weights(path):
    d = json.loads(Path(path).read_text())
    for tag, rows in d["known_default_trials_N20"].items():
        m = np.array([r["map_mm_vs_truth"] for r in rows])
        print(f"default trials N=20, {tag}: RANSAC model > 2 mm from truth in {(m > 2).sum()}/{len(m)}, "
              f"median {np.median(m):.3f} mm, iterations median {np.median([r['iterations'] for r in rows]):.0f}, "
              f"samples to confidence at the true inliers median {np.median([r['required_at_truth'] for r in rows]):.0f}")
    for tag, rows in d["known_synthetic_back_face"].items():
        print(f"synthetic back face, {tag}: RANSAC's model is the back face in {sum(r['back_face'] for r in rows)}/{len(rows)}")
    u = d["unknown_expected"]
    for part in ("session", "sim_default"):
        print(part + ": samples to confidence 0.999 (median): "
              + ", ".join(f"{p} {np.median(v):.0f}" for p, v in u[part].items()))
    print("sim_default true-line rank counts", u["sim_default_true_rank_counts"], "frames without", u["sim_default_frames_without_true"])


# --- the trials of the default session ---------------------------------------------------------


def cmd_trials(a):
    """run_trials with CalibrationOptions() for each N (as the pipeline's trials rule), one CSV
    per N and the CPU time of each calibration (``time.process_time``)."""
    from planecal.estimation.options import CalibrationOptions
    from planecal.measurements.plane_lines import load_measurements
    from planecal.study.trials import TRIAL_COLUMNS, run_trials, write_rows

    meas = load_measurements(MEAS)["single_plane"]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cpu = {}
    for n in a.n:
        ticks = [time.process_time()]
        rows = run_trials(meas, "sim_default", n, a.count, STUDY_SEED, options=CalibrationOptions(),
                          progress=lambda ticks=ticks: ticks.append(time.process_time()))
        write_rows(out / f"N{n}.csv", rows, TRIAL_COLUMNS)
        cpu[str(n)] = np.diff(ticks).tolist()
    _dump(out / "cpu_s.json", cpu)


def _rows(path):
    from planecal.study.trials import read_rows

    return {(r["n_frames"], r["trial"]): r for r in read_rows(path)}


def cmd_compare_trials(a):
    """Count the trials whose rows differ, by how much (mm of mapped points against the ground
    truth and against each other, over the 640 x 480 image), and verdict changes."""
    from planecal.calibration import Calibration
    from planecal.estimation.procedure import PARAM_NAMES
    from planecal.study.trials import TRIAL_COLUMNS

    truth = _truth()
    cpu = [json.loads((Path(d) / "cpu_s.json").read_text()) for d in (a.before, a.after)]
    for n in a.n:
        A, B = _rows(Path(a.before) / f"N{n}.csv"), _rows(Path(a.after) / f"N{n}.csv")
        differ, cols, verdict, status, d_mm, err, d_init = 0, {}, 0, 0, [], [], []
        discrete = ("status", "n_inlier_frames", "ransac_iterations", "ransac_confident", "confident", "n_warnings",
                    "unc_trustworthy", "n_measurements")
        changed_discrete = {}
        for key in A:
            x, y = A[key], B[key]
            diff = [c for c in TRIAL_COLUMNS if str(x.get(c, "")) != str(y.get(c, ""))]
            if diff:
                differ += 1
                for c in diff:
                    cols[c] = cols.get(c, 0) + 1
            status += x["status"] != y["status"]
            for c in discrete:
                changed_discrete[c] = changed_discrete.get(c, 0) + (str(x.get(c, "")) != str(y.get(c, "")))
            verdict += str(x.get("confident")) != str(y.get("confident"))
            if x["status"] == y["status"] == "ok":
                cx = Calibration.from_params([float(x[k]) for k in PARAM_NAMES])
                cy = Calibration.from_params([float(y[k]) for k in PARAM_NAMES])
                d_mm.append(_map_mm(cx, cy))
                ix = Calibration.from_params([float(x["init_" + k]) for k in PARAM_NAMES])
                iy = Calibration.from_params([float(y["init_" + k]) for k in PARAM_NAMES])
                d_init.append(_map_mm(ix, iy))
                err.append((_map_mm(cx, truth), _map_mm(cy, truth)))
        err = np.array(err)
        big = sorted(cols.items(), key=lambda kv: -kv[1])[:8]
        print(f"N={n}: {differ}/{len(A)} rows differ (columns: {big}); discrete columns changed: {changed_discrete}; "
              f"RANSAC models (init_*) apart max {max(d_init):.3g} mm (median {np.median(d_init):.3g}); "
              f"calibrations apart max {max(d_mm):.3g} mm (median {np.median(d_mm):.3g}); vs truth median "
              f"{np.median(err[:, 0]):.4f} -> {np.median(err[:, 1]):.4f} mm, max |change| "
              f"{np.abs(err[:, 1] - err[:, 0]).max():.3g} mm; CPU per calibration median "
              f"{1e3 * np.median(cpu[0][str(n)]):.0f} -> {1e3 * np.median(cpu[1][str(n)]):.0f} ms")


# --- CPU time of the robust estimation inside a calibration ----------------------------------


def cmd_time(a):
    """CPU time (``time.process_time``, no profiler) of the trials' calibrations at N frames:
    the whole calibrate_sequence, its first RANSAC, its competing-model check, and the rest
    (final LM, diagnostics, jackknife); then, with ``--profile``, a cProfile (CPU timer) listing."""
    import planecal.estimation.procedure as proc
    from planecal.estimation.options import CalibrationOptions
    from planecal.measurements.plane_lines import load_measurements
    from planecal.study.trials import draw_frames, trial_options, trial_seed

    meas = load_measurements(MEAS)["single_plane"]
    spent = {"ransac": 0.0, "competing": 0.0}

    def timed(fn, key):
        def wrapper(*args, **kw):
            t0 = time.process_time()
            try:
                return fn(*args, **kw)
            finally:
                spent[key] += time.process_time() - t0
        return wrapper

    proc.ransac = timed(proc.ransac, "ransac")
    proc.check_competing = timed(proc.check_competing, "competing")
    draws = [draw_frames(meas.frame_ids, a.n, trial_seed(STUDY_SEED, "sim_default", meas.name, a.n, k))
             for k in range(a.count)]
    for k in range(3):  # warm-up (imports, caches)
        proc.calibrate_sequence(meas, draws[k], options=trial_options(CalibrationOptions(), k))
    rows = []
    for rep in range(a.repeat):
        for k, fr in enumerate(draws):
            spent.update(ransac=0.0, competing=0.0)
            t0 = time.process_time()
            proc.calibrate_sequence(meas, fr, options=trial_options(CalibrationOptions(), k))
            total = time.process_time() - t0
            rows.append((total, spent["ransac"], spent["competing"]))
    r = 1e3 * np.array(rows)
    med = np.median(r, axis=0)
    print(f"N={a.n}, {a.count} trials x {a.repeat}: CPU per calibration median {med[0]:.1f} ms "
          f"(RANSAC {med[1]:.1f} ms, competing-model check {med[2]:.1f} ms, rest {np.median(r[:, 0] - r[:, 1] - r[:, 2]):.1f} ms); "
          f"mean {r[:, 0].mean():.1f} ms")
    if a.profile:
        import cProfile
        import pstats

        pr = cProfile.Profile(time.process_time)
        pr.enable()
        for k, fr in enumerate(draws):
            proc.calibrate_sequence(meas, fr, options=trial_options(CalibrationOptions(), k))
        pr.disable()
        pstats.Stats(pr).sort_stats("cumulative").print_stats(a.profile)


# --- competing-model decisions on the default study and held-out sessions ------------------------

# Held-out simulated sessions (not the default seed 0): other seeds, strong plate back faces, and
# reverberation frames; fewer intrinsics images and one multi-plane and validation frame, as the
# single-plane sweep is all the check sees.
HELD_OUT = {
    "seed1": (1, {}),
    "seed2": (2, {}),
    "seed3": (3, {}),
    "backface_x3_s4": (4, {"surfaces": {"second_surface": 1.05}}),
    "backface_x5_s5": (5, {"surfaces": {"second_surface": 1.75}}),
    "reverberation_s6": (6, {"distractors": {"kinds": ["reverberation"], "fraction": 0.5}}),
    # no plate back face and no distractor events: the check should find nothing
    "no_back_face_s7": (7, {"surfaces": {"second_surface": 0.0}, "distractors": {"fraction": 0.0}}),
}
# The same simulated data with the physics prior off: RANSAC may take the back face, and the
# check swap the surface back in.
NO_PRIOR = {"seed1_no_prior": "seed1", "backface_x5_s5_no_prior": "backface_x5_s5"}
SMALL = {"session": {"n_intrinsics_images": 3, "n_multi_plane": 1, "n_validation": 1, "workers": 2}}


def _held_out_measurements(root: Path, name: str):
    """The session's single-plane measurements (simulated, tracked and segmented once, cached)."""
    from planecal.measurements.plane_lines import load_measurements

    path = root / name / "measurements.json"
    if not path.exists():
        from planecal.dataset import load
        from planecal.measurements import PriorOptions, dataset_measurements, save_measurements
        from planecal.segmentation.driver import segment_dataset
        from planecal.simulate import simulate_session
        from planecal.tracking import track_dataset

        base = NO_PRIOR.get(name, name)
        data = root / base / "data"
        if not (data / "dataset.yaml").exists():
            seed, cfg = HELD_OUT[base]
            simulate_session(data, seed=seed, config={**cfg, **SMALL}, force=True)
        ds = load(data)
        prior = PriorOptions().replace(enabled=name not in NO_PRIOR)
        meas = dataset_measurements(ds, track_dataset(ds), segment_dataset(ds)["sequences"], prior=prior)
        save_measurements(path, meas)
    return load_measurements(path)["single_plane"]


def _decision(out) -> dict:
    rec = out.diagnostics["competing_models"]
    models = [(m["role"], bool(m["kept"]), len(m["inlier_frames"])) for m in rec["models"]]
    return {"searched": bool(rec["searched"]), "found": bool(rec["found"]),
            "kept": next((r for r, k, _ in models if k), None), "models": models,
            "depth": rec.get("depth_offset"), "confident": out.diagnostics.get("confident"),
            "warnings": len(out.warnings)}


def _decisions(meas, dataset, sizes, count):
    from planecal.errors import PlanecalError
    from planecal.estimation.options import CalibrationOptions
    from planecal.estimation.procedure import calibrate_sequence
    from planecal.study.trials import draw_frames, trial_options, trial_seed

    rows = []
    for n in sizes:
        for k in range(count):
            fr = None if n == "all" else draw_frames(meas.frame_ids, n, trial_seed(STUDY_SEED, dataset, meas.name, n, k))
            if n == "all" and k:
                break
            try:
                out = calibrate_sequence(meas, fr, options=trial_options(CalibrationOptions(), k))
                rows.append({"n": n, "trial": k, **_decision(out)})
            except PlanecalError as exc:
                rows.append({"n": n, "trial": k, "error": type(exc).__name__})
    return rows


def cmd_competing(a):
    """The competing-model check's decisions (searched, found, which model kept) on the default
    session's trials and on the held-out sessions (the all-frame calibration and N = 20 trials)."""
    from planecal.measurements.plane_lines import load_measurements

    out = {"sim_default": _decisions(load_measurements(MEAS)["single_plane"], "sim_default", a.n, a.count)}
    root = Path(a.sessions)
    for name in [*HELD_OUT, *NO_PRIOR]:
        meas = _held_out_measurements(root, name)
        out[name] = _decisions(meas, name, ["all", 20], a.held_out_count)
    _dump(a.out, out)


def cmd_compare_competing(a):
    A, B = (json.loads(Path(p).read_text()) for p in (a.before, a.after))
    keys = ("searched", "found", "kept", "error")
    for name in A:
        same = sum(all(x.get(k) == y.get(k) for k in keys) for x, y in zip(A[name], B[name]))
        frames_same = sum(x.get("models") == y.get("models") for x, y in zip(A[name], B[name]))
        verdict_same = sum(x.get("confident") == y.get("confident") and x.get("warnings") == y.get("warnings")
                           for x, y in zip(A[name], B[name]))
        found = sum(bool(x.get("found")) for x in A[name])
        swaps = sum(x.get("kept") == "competitor" for x in A[name])
        print(f"{name}: {len(A[name])} calibrations, competitor found in {found} (kept instead of RANSAC's in {swaps}); "
              f"decisions (searched, found, kept) identical in {same}, models' inlier-frame counts identical in {frames_same}, "
              f"verdict and warning count identical in {verdict_same}")
        for x, y in zip(A[name], B[name]):
            if not all(x.get(k) == y.get(k) for k in keys):
                print("   differs:", x, "->", y)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("known")
    s.add_argument("--out", required=True)
    s = sub.add_parser("compare-known")
    s.add_argument("before")
    s.add_argument("after")
    s = sub.add_parser("unknown")
    s.add_argument("--out", required=True)
    s.add_argument("--seeds", type=int, default=20)
    s.add_argument("--skip-plus", action="store_true")
    s = sub.add_parser("compare-unknown")
    s.add_argument("before")
    s.add_argument("after")
    s = sub.add_parser("mask-vs-weights")
    s.add_argument("--out", required=True)
    s.add_argument("--trials", type=int, default=50)
    s.add_argument("--synthetic", type=int, default=20)
    s.add_argument("--seeds", type=int, default=20)
    s = sub.add_parser("trials")
    s.add_argument("--out", required=True)
    s.add_argument("--n", type=int, nargs="+", default=[10, 20, 30])
    s.add_argument("--count", type=int, default=50)
    s = sub.add_parser("compare-trials")
    s.add_argument("before")
    s.add_argument("after")
    s.add_argument("--n", type=int, nargs="+", default=[10, 20, 30])
    s = sub.add_parser("time")
    s.add_argument("--n", type=int, default=20)
    s.add_argument("--count", type=int, default=10)
    s.add_argument("--repeat", type=int, default=3)
    s.add_argument("--profile", type=int, default=0, help="print this many lines of a cProfile listing")
    s = sub.add_parser("competing")
    s.add_argument("--out", required=True)
    s.add_argument("--sessions", default="/tmp/planecal-held-out", help="cache of the simulated held-out sessions")
    s.add_argument("--n", type=int, nargs="+", default=[10, 20, 30])
    s.add_argument("--count", type=int, default=50)
    s.add_argument("--held-out-count", type=int, default=10)
    s = sub.add_parser("compare-competing")
    s.add_argument("before")
    s.add_argument("after")
    s = sub.add_parser("unknown-ablation")
    s.add_argument("--out", required=True)
    s.add_argument("--seeds", type=int, default=10)
    a = p.parse_args(argv)
    {"known": cmd_known, "compare-known": cmd_compare_known, "unknown": cmd_unknown,
     "compare-unknown": cmd_compare_unknown, "mask-vs-weights": cmd_mask_vs_weights, "trials": cmd_trials,
     "compare-trials": cmd_compare_trials, "time": cmd_time, "competing": cmd_competing,
     "compare-competing": cmd_compare_competing, "unknown-ablation": cmd_unknown_ablation}[a.cmd](a)


if __name__ == "__main__":
    main()
