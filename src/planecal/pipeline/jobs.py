"""Support for the thin Snakemake scripts: logging to the rule's log file, failure context.

Nothing here imports Snakemake; the ``snakemake`` object a script receives is only read
for ``log``, ``wildcards`` and ``rule``.
"""

from __future__ import annotations

import logging
import sys
import time
import traceback
from contextlib import contextmanager

log = logging.getLogger("planecal")


def setup_logging(logfile=None, level=logging.INFO) -> None:
    """Log planecal's messages to ``logfile`` (and warnings and errors to stderr)."""
    root = logging.getLogger("planecal")
    root.setLevel(level)
    for h in list(root.handlers):
        root.removeHandler(h)
    fmt = logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S")
    if logfile:
        fh = logging.FileHandler(logfile, mode="w")
        fh.setFormatter(fmt)
        root.addHandler(fh)
    sh = logging.StreamHandler(sys.stderr)
    sh.setLevel(logging.INFO if not logfile else logging.WARNING)
    sh.setFormatter(fmt)
    root.addHandler(sh)
    root.propagate = False


@contextmanager
def job(snakemake, step: str):
    """Run a pipeline step with logging; on failure say which dataset and step failed.

    The exception is logged with its traceback to the rule's log file, and re-raised as
    a ``SystemExit`` whose message names the dataset, the step and the cause (the cause
    names the file or frame where the library knows it).
    """
    logfile = snakemake.log[0] if len(snakemake.log) else None
    setup_logging(logfile)
    wc = dict(snakemake.wildcards.items()) if hasattr(snakemake.wildcards, "items") else {}
    where = ", ".join(f"{k}={v}" for k, v in wc.items())
    log.info("step %s (%s) started", step, where)
    t0 = time.perf_counter()
    try:
        yield log
    except Exception as exc:  # noqa: BLE001 - report every failure with its context
        log.error("step %s (%s) failed: %s\n%s", step, where, exc, traceback.format_exc())
        raise SystemExit(f"planecal: step '{step}' failed for {where}: {type(exc).__name__}: {exc}") from exc
    log.info("step %s (%s) done in %.1f s", step, where, time.perf_counter() - t0)


class Progress:
    """Log progress of a long loop every ``every`` items and at the end."""

    def __init__(self, total: int, what: str, every: int | None = None):
        self.total, self.what = total, what
        self.every = every or max(1, total // 10)
        self.done = 0
        self.t0 = time.perf_counter()

    def __call__(self, n: int = 1) -> None:
        self.done += n
        if self.done % self.every == 0 or self.done == self.total:
            dt = time.perf_counter() - self.t0
            log.info("%s: %d/%d (%.1f s)", self.what, self.done, self.total, dt)
