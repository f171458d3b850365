"""``planecal simulate --seed S --out data/<name>``: a simulated session, with progress."""

from __future__ import annotations

import time


def main_simulate(args) -> int:
    from planecal.pipeline.jobs import Progress, setup_logging
    from planecal.simulate import simulate_session

    setup_logging(None)
    t0 = time.perf_counter()
    prog = Progress(what=f"simulate {args.out}")
    path = simulate_session(args.out, seed=args.seed, config=args.config, force=args.force, progress=prog)
    prog.finish()
    print(f"planecal simulate: wrote {path} (seed {args.seed}) in {time.perf_counter() - t0:.1f} s")
    return 0
