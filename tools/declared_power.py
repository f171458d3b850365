"""The plane test's false alarms, catches and power: docs/trust.md's table "Where the power ends".

Usage::

    python tools/declared_power.py                 # the table (about a minute)
    python tools/declared_power.py --out power.csv # and one row per calibration

Motion-level sessions (``tests/declared_session.py``: the simulator's set-up, motion and truth,
echo points on the true lines, no images), on seeds not used to design the test:

- 20 frames, right numbers: seeds 600-639;
- 30 frames, right numbers: seeds 700-729;
- 30 frames, a board declared 1 % off (the floor's or the probe's, either sign): seeds 800-819.

Each is calibrated as ``planecal calibrate`` does with the declared numbers
(``calibrate_sequence(meas, declared=...)``). Counted: the declared plane contradicted (a false
alarm with right numbers, a catch with a wrong board), the warnings other than the power line
("this motion cannot check ..."), and the smallest offset the test catches at 95 %
(``diagnostics.consistency.power``) with the board errors that give it.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

CASES = [  # (label, frames, seeds, declared-session keywords)
    ("20 frames, right numbers", 20, range(600, 640), [{}]),
    ("30 frames, right numbers", 30, range(700, 730), [{}]),
    ("30 frames, a board 1 % off", 30, range(800, 820),
     [{"phantom": 1.01}, {"phantom": 0.99}, {"probe": 1.01}, {"probe": 0.99}]),
]
POWER_LINE = "this motion cannot check"


def one(n: int, seed: int, kw: dict) -> dict:
    """One calibration's plane test: contradicted, other warnings, power and board equivalents."""
    from declared_session import declared_session

    from planecal.estimation.procedure import calibrate_sequence

    meas, decl, _ = declared_session(n, seed, **kw)
    out = calibrate_sequence(meas, declared=decl)
    cons = out.diagnostics["consistency"]
    plane = cons["planes"]["planes"][0]
    power = (cons.get("power") or [{}])[0]
    boards = {b["number"].split(".")[1]: b for b in power.get("boards", [])}
    return {"frames": n, "seed": seed, "case": ",".join(f"{k}={v}" for k, v in kw.items()) or "right",
            "contradicted": bool(plane["contradicted"]), "confident": bool(out.diagnostics["confident"]),
            "other_warnings": sum(not w.startswith(POWER_LINE) for w in out.warnings),
            "power_line": any(w.startswith(POWER_LINE) for w in out.warnings),
            "detectable_offset_mm": power.get("detectable_offset_mm"),
            **{f"{k}_board_pct": 100 * boards[k]["relative"] if k in boards else None for k in ("floor", "probe")},
            **{f"{k}_board_moves_mm": boards[k]["moves_mm"] if k in boards else None for k in ("floor", "probe")}}


def table(rows: list) -> str:
    """docs/trust.md's table from :func:`one`'s rows."""
    out = ["| sessions | plane contradicted | other warnings | the power line | smallest offset caught at 95 %: "
           "median (floor board; probe board) | 90th percentile | such an unseen board error moves the calibration: "
           "median (floor; probe) |", "|---|---|---|---|---|---|---|"]
    for label, n, seeds, kws in CASES:
        rs = [r for r in rows if r["frames"] == n and r["seed"] in seeds]
        if not rs:
            continue
        off = np.array([r["detectable_offset_mm"] for r in rs], float)
        fl = np.array([r["floor_board_pct"] for r in rs], float)
        pr = np.array([r["probe_board_pct"] for r in rs], float)
        mf = np.array([r["floor_board_moves_mm"] for r in rs], float)
        mp = np.array([r["probe_board_moves_mm"] for r in rs], float)

        def q(x, p):
            return float(np.nanpercentile(x, p))

        out.append(f"| {label} ({len({r['seed'] for r in rs})} motions, {len(rs)} calibrations) | {sum(r['contradicted'] for r in rs)} of {len(rs)} "
                   f"| {sum(r['other_warnings'] > 0 for r in rs)} of {len(rs)} | {sum(r['power_line'] for r in rs)} of {len(rs)} "
                   f"| {q(off, 50):.1f} mm ({q(fl, 50):.2f} %; {q(pr, 50):.2f} %) "
                   f"| {q(off, 90):.1f} mm ({q(fl, 90):.2f} %; {q(pr, 90):.2f} %) | {q(mf, 50):.1f} mm; {q(mp, 50):.1f} mm |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", help="also write one CSV row per calibration here")
    a = p.parse_args(argv)
    rows = []
    for label, n, seeds, kws in CASES:
        for seed in seeds:
            for kw in kws:
                rows.append(one(n, seed, kw))
        print(f"# {label}: done", file=sys.stderr, flush=True)
    if a.out:
        with open(a.out, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    print(table(rows), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
