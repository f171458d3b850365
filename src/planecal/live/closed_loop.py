"""The guided operator through the whole path: images streamed over OpenIGTLink in real time,
``planecal live`` receiving them, a simulated operator following the advice it prints.

``python -m planecal.live.closed_loop [--seeds 0 1 2 3 4] [--rate-hz 30] [--guided-s 90]
[--careless-s 60] [--json FILE]``: per seed and operator, one run of:

- the scene: :class:`planecal.simulate.operator.FloorScene` (a flat floor at a random pose in the
  tracker's frame, the realistic calibration: the ground truth);
- the operator: :func:`~planecal.simulate.operator.careless_operator` or
  :func:`~planecal.simulate.operator.guided_operator`, one step every 1 / :data:`OPERATOR_HZ` s
  of stream time (each step a decision: where the probe goes next), the probe's pose linearly
  between steps; the guided operator reads the motion from the status lines ``planecal live``
  prints on its stderr ("next: tilt front-to-back 15-30 deg"), at each step;
- the stream: this process is the OpenIGTLink server (planecal's messages, as ``planecal serve``
  sends them: per frame an IMAGE and a TRANSFORM with the same time stamp), at ``rate_hz`` on the
  wall clock (times ``--clock``: below 1 the stream's clock runs slower than the wall's), each
  frame rendered when it is due (:meth:`FloorScene.image`, 640 x 480: Rayleigh speckle from a
  bank of fields drawn once, the floor's bright band and its shadow), the pose with tracker
  jitter (0.15 mm, 0.05 deg RMS per axis);
- ``planecal live --plane unknown`` in its own process, with its defaults, receiving it; the run
  ends when live stops by itself (the stop rule) or after the scanning time (then the end of the
  stream is announced).

Reported per run, from the ``live.json`` and ``calibration.json`` live wrote: the stream seconds
until the first confident recalibration reached live (its ``frames_received`` / rate), the true
error then and at the end (RMS over a 9 x 9 image grid of the mapped points' distance to the
truth), the stated Error and p95 at the end, the largest true error of any confident
recalibration, the share of the frames live processed, and how late the stream was on the wall
clock. The table is in docs/live.md.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

__all__ = ["run", "main", "OPERATOR_HZ"]

#: The operator's decisions per second of stream (one operator step of planecal.simulate.operator).
OPERATOR_HZ = 5.0


class _AdviceReader:
    """Reads ``planecal live``'s stderr in a thread: the last motion advised, and every line."""

    def __init__(self, stream):
        from planecal.live.display import SHORT_MOTION

        self.by_text = {v: k for k, v in SHORT_MOTION.items()}
        self.key, self.done, self.lines = None, False, []
        self.thread = threading.Thread(target=self._run, args=(stream,), daemon=True)
        self.thread.start()

    def _run(self, stream):
        for line in stream:
            self.lines.append(line.rstrip("\n"))
            m = re.search(r"next: (.+?)\s*$", line)
            if " kept of " in line:
                self.key = self.by_text.get(m.group(1)) if m else None
            if "DONE" in line or line.startswith("planecal live: stopped"):
                self.done = True

    def __call__(self):
        return self.key


def _interpolate(a, b, f: float):
    from planecal.simulate.operator import ProbeState

    va = np.array([a.heading_deg, a.sideways_deg, a.front_back_deg, a.depth_px, a.x_mm, a.y_mm])
    vb = np.array([b.heading_deg, b.sideways_deg, b.front_back_deg, b.depth_px, b.x_mm, b.y_mm])
    return ProbeState(*((1 - f) * va + f * vb))


def true_error_of_matrix(M, truth, image_size) -> float:
    """RMS over a 9 x 9 image grid of the distance (mm) between the points mapped by the
    ``marker_from_image`` matrix ``M`` (4, 4) and by the true calibration."""
    from planecal.trust.metric import image_grid

    g = image_grid(image_size)
    M = np.asarray(M, float)
    X = g[:, :1] * M[:3, 0] + g[:, 1:2] * M[:3, 1] + M[:3, 3]
    return float(np.sqrt(np.mean(np.sum((X - truth.image_to_marker(g)) ** 2, axis=1))))


def run(operator: str, seed: int, *, max_scan_s: float, rate_hz: float = 30.0, clock: float = 1.0,
        image_size=(640, 480), out_dir=None, live_args=()) -> dict:
    """One closed-loop run (see the module docstring); returns its row."""
    from planecal.geometry import make_transform, rotvec_to_matrix
    from planecal.live.igtl import END_PREFIX, image_message, send_message, string_message, transform_message
    from planecal.simulate.operator import FloorScene, careless_operator, guided_operator

    rng = np.random.default_rng(seed)
    scene = FloorScene.random(rng, image_size)
    w, h = image_size
    bank = [rng.rayleigh(7.0, size=(h, w)).astype(np.float32) for _ in range(16)]
    tmp = tempfile.TemporaryDirectory() if out_dir is None else None
    out = Path(out_dir if out_dir is not None else tmp.name) / f"{operator}_{seed}"
    lst = socket.create_server(("127.0.0.1", 0))
    port = lst.getsockname()[1]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    proc = subprocess.Popen([sys.executable, "-m", "planecal", "live", "--port", str(port), "--plane", "unknown",
                             "--out", str(out), "--force", "--timeout", "60", *live_args],
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
    advice = _AdviceReader(proc.stderr)
    lst.settimeout(120)
    conn, _ = lst.accept()
    lst.close()
    conn.settimeout(5.0)
    states = guided_operator(scene, rng, advice) if operator == "guided" else careless_operator(scene, rng)
    prev, nxt, step = next(states), next(states), 0
    k, late, t0 = 0, 0.0, time.perf_counter()
    render_s = []
    try:
        while not advice.done and proc.poll() is None:
            t = k / rate_hz
            if t >= max_scan_s:
                break
            while t * OPERATOR_HZ >= step + 1:
                prev, nxt, step = nxt, next(states), step + 1
            s = _interpolate(prev, nxt, t * OPERATOR_HZ - step)
            c0 = time.perf_counter()
            J = make_transform(rotvec_to_matrix(np.radians(rng.normal(0, 0.05, 3))), rng.normal(0, 0.15, 3))
            img = scene.image(s, rng, speckle=np.roll(bank[rng.integers(len(bank))], rng.integers(w), axis=1))
            render_s.append(time.perf_counter() - c0)
            due = t0 + t / clock
            now = time.perf_counter()
            if now < due:
                time.sleep(due - now)
            else:
                late = max(late, now - due)
            send_message(conn, image_message(img, t))
            send_message(conn, transform_message(scene.pose(s) @ J, t))
            k += 1
        if proc.poll() is None and not advice.done:
            send_message(conn, string_message(f"{END_PREFIX} {k} frames", timestamp=k / rate_hz))
    except OSError:
        pass  # live stopped reading (it stopped by itself)
    finally:
        conn.close()
    wall = time.perf_counter() - t0
    code = proc.wait(timeout=600)
    advice.thread.join(10)
    row = _row(operator, seed, out, scene, image_size, rate_hz, code, k, late, render_s, advice, tmp)
    row["stream_wall_s"] = wall
    return row


def _row(operator, seed, out, scene, image_size, rate_hz, code, sent, late, render_s, advice, tmp) -> dict:
    log = json.loads((out / "live.json").read_text())
    seg = log["segments"][0]
    hist = seg["recalibrations"]
    conf = [h for h in hist if h["confident"]]
    err_of = (lambda h: true_error_of_matrix(h["matrix"], scene.calibration, image_size))
    row = {"operator": operator, "seed": int(seed), "exit": code, "ending": log["stop_reason"],
           "scan_s": sent / rate_hz, "frames_sent": sent, "frames_received": seg["frames_received"],
           "frames_kept": seg["frames_kept"],
           "share_processed": (seg["latency_receive_to_status"] or {}).get("frames", 0) / max(seg["frames_received"], 1),
           "latency_median_ms": 1e3 * ((seg["latency_receive_to_status"] or {}).get("median_s") or np.nan),
           "late_max_s": late, "render_median_ms": 1e3 * float(np.median(render_s)) if render_s else None,
           "confident_at_s": conf[0]["frames_received"] / rate_hz if conf else None,
           "true_error_at_confident_mm": err_of(conf[0]) if conf else None,
           "max_true_error_while_confident_mm": max(err_of(h) for h in conf) if conf else None,
           "recalibrations": len(hist)}
    cal = out / "calibration.json"
    fin = seg["final"]
    row["final_confident"] = bool(fin["confident"])
    row["stated"] = fin["stated"]
    if cal.exists():
        row["true_error_mm"] = true_error_of_matrix(json.loads(cal.read_text())["matrix"], scene.calibration,
                                                    image_size)
    if tmp is not None:
        tmp.cleanup()
    return row


def _fmt(v, f="{:.2f}"):
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f.format(v)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m planecal.live.closed_loop", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--operators", nargs="+", default=["guided", "careless"], choices=["guided", "careless"])
    p.add_argument("--rate-hz", type=float, default=30.0)
    p.add_argument("--clock", type=float, default=1.0, help="stream clock / wall clock (default 1: real time)")
    p.add_argument("--guided-s", type=float, default=90.0, help="scanning time limit of a guided run, s of stream")
    p.add_argument("--careless-s", type=float, default=60.0, help="scanning time limit of a careless run")
    p.add_argument("--out", default=None, help="keep each run's live outputs here (default: a temporary folder)")
    p.add_argument("--json", default=None, help="also write the rows to this JSON file")
    a = p.parse_args(argv)
    rows = []
    print("| seed | operator | scan s | ending | confident at (s) | true error then (mm) | final: stated Error / p95 "
          "(mm) | true error (mm) | within p95 | max true error while confident (mm) | processed | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for seed in a.seeds:
        for op in a.operators:
            r = run(op, seed, max_scan_s=a.guided_s if op == "guided" else a.careless_s, rate_hz=a.rate_hz,
                    clock=a.clock, out_dir=a.out)
            rows.append(r)
            st = r["stated"] or {}
            within = (None if r.get("true_error_mm") is None or st.get("p95_mm") is None
                      else r["true_error_mm"] <= st["p95_mm"])
            r["within_p95"] = within
            print(f"| {seed} | {op} | {r['scan_s']:.1f} | {r['ending']} | {_fmt(r['confident_at_s'], '{:.1f}')} | "
                  f"{_fmt(r['true_error_at_confident_mm'])} | {_fmt(st.get('error_mm'))} / {_fmt(st.get('p95_mm'))} | "
                  f"{_fmt(r.get('true_error_mm'))} | {'-' if within is None else ('yes' if within else 'no')} | "
                  f"{_fmt(r['max_true_error_while_confident_mm'])} | {100 * r['share_processed']:.0f} % | "
                  f"{r['stream_wall_s']:.1f} |", flush=True)
    if a.json:
        from planecal.io.atomic import write_json

        write_json(a.json, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
