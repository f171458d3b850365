"""Careless against guided: frames until the live session stops, and the true error then.

``python -m planecal.live.operator_study [--seeds 0 1 2 3 4] [--max-frames 200]`` runs, per seed,
one simulated water-bath session (plane unknown, :class:`planecal.simulate.operator.FloorScene`)
per operator: :func:`~planecal.simulate.operator.careless_operator` (random freehand motion) and
:func:`~planecal.simulate.operator.guided_operator` (each next pose drawn toward the motion the
session advised last). Each frame goes through :class:`planecal.live.session.LiveSession`
(in-line recalibration every ``--every`` kept frames, so the result does not depend on timing);
the session stops when the calibration is ``confident`` and every direction is determined to the
target. Reported per run: frames until it stopped (or ``--max-frames``), whether it stopped, and
the true error of the calibration then (RMS over the image of the mapped points' distance to
the truth, marker frame). The numbers are in docs/live.md.
"""

from __future__ import annotations

import argparse

import numpy as np

from planecal.live.modes import UnknownPlaneMode
from planecal.live.session import DEFAULT_TARGET_MM, LiveSession
from planecal.simulate.operator import FloorScene, careless_operator, guided_operator
from planecal.trust.metric import image_grid


def true_error_mm(calibration, truth, image_size) -> float:
    """RMS over a 9 x 9 image grid of the distance between the mapped points of two calibrations (mm)."""
    g = image_grid(image_size)
    return float(np.sqrt(np.mean(np.sum((calibration.image_to_marker(g) - truth.image_to_marker(g)) ** 2, axis=1))))


def run(operator: str, seed: int, *, max_frames: int = 200, every: int = 5, target_mm: float = DEFAULT_TARGET_MM,
        image_size=(640, 480)) -> dict:
    """One simulated session; see the module docstring."""
    rng = np.random.default_rng(seed)
    scene = FloorScene.random(rng, image_size)
    session = LiveSession(UnknownPlaneMode(image_size), target_mm=target_mm, background=False, recalibrate_every=every)

    def advice():
        a = session.advice
        return None if a is None or a.motion is None else a.motion.key

    states = careless_operator(scene, rng) if operator == "careless" else guided_operator(scene, rng, advice)
    motions = []
    for i in range(max_frames):
        s = next(states)
        pose, segs, pts = scene.measure(s, rng)
        session.add_measured(pose, segs, pts, float(i))
        motions.append(advice())
        if session.done:
            break
    final = session.finish()
    out = {"operator": operator, "seed": int(seed), "frames": session.received, "stopped": session.done,
           "confident": final.confident, "error": final.error}
    if final.calibration is not None:
        out["true_error_mm"] = true_error_mm(final.calibration, scene.calibration, image_size)
    if session.advice is not None:
        out["worst_direction_mm"] = session.advice.determinacy.worst_mm
    out["stated"] = final.stated()
    out["advised"] = {k: motions.count(k) for k in sorted({m for m in motions if m})}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m planecal.live.operator_study", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--max-frames", type=int, default=200)
    p.add_argument("--every", type=int, default=5)
    p.add_argument("--target-mm", type=float, default=DEFAULT_TARGET_MM)
    p.add_argument("--json", default=None, help="also write the runs to this JSON file")
    a = p.parse_args(argv)
    rows = []
    print("| seed | operator | frames | stopped | confident | true error (mm) | worst direction (mm) | advised |")
    print("|---|---|---|---|---|---|---|---|")
    for seed in a.seeds:
        for op in ("careless", "guided"):
            r = run(op, seed, max_frames=a.max_frames, every=a.every, target_mm=a.target_mm)
            rows.append(r)
            err = r.get("true_error_mm")
            print(f"| {seed} | {op} | {r['frames']} | {'yes' if r['stopped'] else 'no'} | "
                  f"{'yes' if r['confident'] else 'no'} | {'-' if err is None else f'{err:.2f}'} | "
                  f"{r.get('worst_direction_mm', float('nan')):.2f} | "
                  f"{', '.join(f'{k} {v}' for k, v in r['advised'].items())} |", flush=True)
    if a.json:
        from planecal.io.atomic import write_json

        write_json(a.json, rows)
    for op in ("careless", "guided"):
        sel = [r for r in rows if r["operator"] == op]
        print(f"{op}: stopped {sum(r['stopped'] for r in sel)}/{len(sel)}, median frames "
              f"{np.median([r['frames'] for r in sel]):.0f}, median true error "
              f"{np.median([r.get('true_error_mm', np.nan) for r in sel]):.2f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
