"""Coverage of the unknown-plane jackknife: does the stated uncertainty cover the true error?

For simulated plane-unknown sessions with their truth, the calibration is run as a user runs
it (``calibrate_unknown_plane``; with ``--plus``, from a PLUS ``.mha`` written from a rendered
simulated session, through the line detector, as ``planecal calibrate RECORDING.mha``) and its
stated uncertainty is compared with the true error on a 9 x 9 grid over the image, as
``planecal.study.coverage`` does for the known plane:

* ``cover``: share of grid points whose true mapped-point error is within 2 x the stated RMS
  std of that point (a calibrated Gaussian error: 0.954-0.993);
* ``true/stated``: RMS true error over the RMS stated std (1 when calibrated, > 1 optimistic);
* ``stated p95`` and ``true p95``: 95th percentiles over the grid (mm).

Each session is judged with the jackknife the calibration states (``gn``: one Gauss-Newton
step per replicate) and, for the causes of a miss, with full LM refits per replicate
(``refit``).

Examples
--------
python tools/unknown_plane_coverage.py                      # the synthetic table of docs/unknown_plane.md
python tools/unknown_plane_coverage.py --seeds 0-4 --frames 40 --tilts 25
python tools/unknown_plane_coverage.py --plus SIMDIR [SIMDIR ...]   # simulated sessions (planecal simulate)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from planecal.errors import PlanecalError
from planecal.geometry import make_transform, rotvec_to_matrix
from planecal.simulate.instances import unknown_plane_session
from planecal.trust.metric import image_grid, point_std_mm, to_local
from planecal.unknown_plane import PoseFrame, calibrate_unknown_plane
from planecal.unknown_plane.uncertainty import jackknife_covariance, jackknife_refits

GRID = image_grid((640, 480))


def with_tracking_error(frames, rng, rot_deg: float, trans_mm: float):
    """The frames with each pose moved by a random rigid error (rotation ``rot_deg`` RMS per
    axis, translation ``trans_mm`` RMS per axis, marker frame): what a tracker adds."""
    out = []
    for f in frames:
        E = make_transform(rotvec_to_matrix(np.radians(rng.normal(scale=rot_deg, size=3))),
                           rng.normal(scale=trans_mm, size=3))
        out.append(PoseFrame(f.id, f.reference_from_marker @ E, f.segments, f.points))
    return out


def judge(cal, cov_rotvec, truth) -> dict:
    """Coverage figures of one calibration against the truth, for a covariance over
    ``(rotvec, t, ax, ay)``."""
    err = np.linalg.norm(cal.image_to_marker(GRID) - truth.image_to_marker(GRID), axis=1)
    sd = point_std_mm(cal, to_local(cal, cov_rotvec), GRID)
    return {"cover": float(np.mean(err <= 2 * sd)),
            "ratio": float(np.sqrt(np.mean(err**2)) / max(np.sqrt(np.mean(sd**2)), 1e-300)),
            "stated_p95": float(np.percentile(sd, 95)), "true_p95": float(np.percentile(err, 95)),
            "true_rms": float(np.sqrt(np.mean(err**2)))}


def run_one(frames, truth, *, image_size=(640, 480), refits: bool = True, name="session") -> dict:
    """Calibrate, then judge the stated (one-step) and the refit jackknife."""
    from planecal.trust.motion import unknown_plane_motion

    bound = unknown_plane_motion([f.reference_from_marker for f in frames if len(f.segments)]).std_mm
    try:
        up = calibrate_unknown_plane(frames, image_size=image_size, name=name)
    except PlanecalError as exc:
        return {"status": type(exc).__name__, "reason": str(exc)[:120], "motion_bound_mm": bound}
    out = up.outcome
    cov = np.asarray(out.uncertainty["covariance"])[:8, :8]
    row = {"status": "ok", "confident": bool(out.diagnostics["confident"]), "frames": len(out.inlier_frames),
           "motion_bound_mm": bound, "jk_rms_mm": out.uncertainty["mapped_point_std_mm"]["rms_mm"],
           "trustworthy": bool(out.uncertainty.get("trustworthy", True)), "warnings": list(out.warnings)}
    row.update({f"gn_{k}": v for k, v in judge(up.calibration, cov, truth).items()})
    if refits:
        fr = {f.id: f for f in frames}
        poses = [fr[i].reference_from_marker for i, _, _ in out.inliers]
        pts = [fr[i].points[c] for i, c, _ in out.inliers]
        from planecal.unknown_plane.refine import refine_unknown_plane

        # the all-frame solution as a PlaneRefineResult (the refits start there)
        full = refine_unknown_plane(up.calibration, up.plane, poses, pts, max_iterations=0)
        steps = jackknife_refits(full, poses, pts)
        cj = jackknife_covariance(steps, up.calibration.rotation)[:8, :8]
        row.update({f"refit_{k}": v for k, v in judge(up.calibration, cj, truth).items()})
    return row


def synthetic(seeds, n_frames, tilts, *, outliers=0.25, rot_deg=0.03, trans_mm=0.1, refits=True, progress=True):
    rows = []
    for tilt in tilts:
        for n in n_frames:
            for seed in seeds:
                rng = np.random.default_rng(seed)
                frames, truth, _ = unknown_plane_session(rng, n, max_tilt_deg=tilt, outlier_fraction=outliers)
                frames = with_tracking_error(frames, rng, rot_deg, trans_mm)
                t0 = time.process_time()
                r = run_one(frames, truth, refits=refits, name=f"seed {seed}")
                r.update(tilt=tilt, n=n, seed=seed, cpu_s=time.process_time() - t0)
                rows.append(r)
                if progress:
                    print(f"  tilt {tilt} N {n} seed {seed}: {r.get('status')} "
                          f"{ {k: round(v, 3) for k, v in r.items() if k.startswith(('gn_', 'refit_', 'motion', 'jk'))} }",
                          file=sys.stderr, flush=True)
    return rows


def plus_from_session(root: Path, out: Path, *, rng=None, rot_deg: float = 0.0, trans_mm: float = 0.0) -> Path:
    """A PLUS ``.mha`` of a simulated session's single-plane sweep: its ultrasound images with
    the true ``camera_from_marker`` as ``ProbeToReference`` (optionally moved by a tracking
    error), as a tracker would record it."""
    import yaml
    from PIL import Image

    from planecal.io.plus import write_sequence

    gt = yaml.safe_load((root / "ground_truth.yaml").read_text())
    frs = gt["sequences"]["single_plane"]["frames"]
    images = np.stack([np.asarray(Image.open(root / "us" / "single_plane" / f"{f['id']:04d}.png").convert("L")) for f in frs])
    T = np.array([f["camera_from_marker"] for f in frs], float)
    if rot_deg or trans_mm:
        T = np.array([t @ make_transform(rotvec_to_matrix(np.radians(rng.normal(scale=rot_deg, size=3))),
                                         rng.normal(scale=trans_mm, size=3)) for t in T])
    return write_sequence(out, images, {"ProbeToReference": T})


def session_variants(root: Path, plus: Path):
    """The frames of a simulated session's PLUS sweep three ways, for the causes of a miss:
    ``detected`` (the line detector's candidates, as ``planecal calibrate`` gets them),
    ``true candidate`` (only each frame's candidate on the true echo, within 3 px: no wrong
    candidate to choose), ``exact echo`` (the simulator's echo points of the floor, no
    segmentation; what remains is common to all frames: the image formation is not exactly the
    8-parameter model)."""
    import yaml

    from planecal.io.plus import read_sequence
    from planecal.unknown_plane.plus_recording import frames_from_plus

    gt = yaml.safe_load((root / "ground_truth.yaml").read_text())
    g = {f["id"]: f for f in gt["sequences"]["single_plane"]["frames"]}
    detected, _, _ = frames_from_plus(read_sequence(plus))
    true_cand, exact = [], []
    for k, f in enumerate(detected):
        fid = sorted(g)[f.id]
        line = np.asarray(g[fid]["lines"][0], float)
        line = line / np.hypot(line[0], line[1])
        dist = [np.abs(s @ line[:2] + line[2]).max() for s in f.segments]
        if dist and min(dist) < 3.0:
            c = int(np.argmin(dist))
            true_cand.append(PoseFrame(f.id, f.reference_from_marker, f.segments[c][None], [f.points[c]]))
        echo = g[fid].get("echo") or []
        if echo and len(echo[0]) >= 2:
            pts = np.asarray(echo[0], float).reshape(-1, 2)
            exact.append(PoseFrame(f.id, f.reference_from_marker, pts[[0, -1]][None], [pts]))
    return {"detected": detected, "true candidate": true_cand, "exact echo": exact}


def plus_rows(roots, *, refits=True, workdir=None, rot_deg=0.0, trans_mm=0.0) -> list[dict]:
    """Coverage rows of PLUS sweeps written from simulated session folders."""
    import tempfile

    import yaml

    from planecal.calibration import Calibration

    rows = []
    workdir = Path(workdir or tempfile.mkdtemp(prefix="planecal_coverage_"))
    for root in roots:
        root = Path(root)
        truth = Calibration.from_dict(yaml.safe_load((root / "ground_truth.yaml").read_text())["calibration"])
        plus = plus_from_session(root, workdir / f"{root.name}.igs.mha", rng=np.random.default_rng(0),
                                 rot_deg=rot_deg, trans_mm=trans_mm)
        for variant, frames in session_variants(root, plus).items():
            r = run_one(frames, truth, refits=refits, name=plus.name)
            r.update(session=root.name, variant=variant)
            rows.append(r)
            print(f"  {root.name} {variant}: {r.get('status')} {r.get('reason', '')} "
                  f"{ {k: round(v, 3) for k, v in r.items() if k.startswith(('gn_', 'refit_', 'motion', 'jk'))} }",
                  file=sys.stderr, flush=True)
    return rows


def summarise(rows, keys=("tilt", "n")) -> list[dict]:
    """One line per group: counts; pooled point coverage, median and largest true/stated ratio
    of the stated (one-step) jackknife over the trustworthy statements, the same of the
    full-refit jackknife, and the coverage of the statements flagged not trustworthy."""
    groups = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for g, rs in groups.items():
        ok = [r for r in rs if r["status"] == "ok"]
        good = [r for r in ok if r.get("trustworthy", True)]
        flagged = [r for r in ok if not r.get("trustworthy", True)]
        line = dict(zip(keys, g), sessions=len(rs), refused=len(rs) - len(ok), trustworthy=len(good),
                    confident=sum(r["confident"] for r in ok))
        for m in ("gn", "refit"):
            if good and f"{m}_cover" in good[0]:
                line[f"{m}_cover"] = float(np.mean([r[f"{m}_cover"] for r in good]))
                line[f"{m}_ratio_median"] = float(np.median([r[f"{m}_ratio"] for r in good]))
                line[f"{m}_ratio_max"] = float(np.max([r[f"{m}_ratio"] for r in good]))
        if flagged:
            line["flagged_cover"] = float(np.mean([r["gn_cover"] for r in flagged]))
            line["flagged_ratio_max"] = float(np.max([r["gn_ratio"] for r in flagged]))
        if good:
            line["stated_p95_median"] = float(np.median([r["gn_stated_p95"] for r in good]))
            line["true_p95_median"] = float(np.median([r["gn_true_p95"] for r in good]))
        out.append(line)
    return out


COLUMNS = ("sessions", "refused", "trustworthy", "confident", "gn_cover", "gn_ratio_median", "gn_ratio_max",
           "refit_cover", "refit_ratio_median", "refit_ratio_max", "stated_p95_median", "true_p95_median",
           "flagged_cover", "flagged_ratio_max")


def markdown(summary, keys=("tilt", "n")) -> str:
    cols = list(keys) + list(COLUMNS)
    L = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for s in summary:
        L.append("| " + " | ".join(f"{s[c]:.3g}" if isinstance(s.get(c), float) else str(s.get(c, "")) for c in cols) + " |")
    return "\n".join(L)


def per_session_markdown(rows) -> str:
    L = ["| session | variant | status | inlier frames | confident | trustworthy | stated p95 (mm) | true p95 (mm) | true/stated | cover |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["status"] != "ok":
            L.append(f"| {r['session']} | {r['variant']} | {r['status']}: {r.get('reason', '')[:60]} | | | | | | | |")
            continue
        L.append(f"| {r['session']} | {r['variant']} | ok | {r['frames']} | {r['confident']} | {r.get('trustworthy', '')} | "
                 f"{r['gn_stated_p95']:.2f} | {r['gn_true_p95']:.2f} | {r['gn_ratio']:.2f} | {r['gn_cover']:.2f} |")
    return "\n".join(L)


def parse_range(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0-11", help="synthetic sessions' seeds, e.g. 0-11 or 1,3,5")
    ap.add_argument("--frames", type=int, nargs="+", default=[15, 40])
    ap.add_argument("--tilts", type=float, nargs="+", default=[5.0, 10.0, 25.0], help="+- tilt range, deg")
    ap.add_argument("--outliers", type=float, default=0.25)
    ap.add_argument("--tracking-rot-deg", type=float, default=0.03)
    ap.add_argument("--tracking-mm", type=float, default=0.1)
    ap.add_argument("--no-refits", action="store_true", help="only the stated (one-step) jackknife")
    ap.add_argument("--plus", nargs="*", type=Path, help="simulated session folders: write and calibrate their PLUS sweeps")
    args = ap.parse_args(argv)
    if args.plus:
        rows = plus_rows(args.plus, refits=not args.no_refits)
        print(markdown(summarise(rows, ("variant",)), ("variant",)))
        print()
        print(per_session_markdown(rows))
        return 0
    rows = synthetic(parse_range(args.seeds), args.frames, args.tilts, outliers=args.outliers,
                     rot_deg=args.tracking_rot_deg, trans_mm=args.tracking_mm, refits=not args.no_refits)
    print(markdown(summarise(rows)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
