"""Support for the thin Snakemake scripts: logging to the rule's log file, failure context.

Every line a job logs names its dataset (``dataset=<name>``, the job's wildcards). A job
whose data are refused (a :class:`~planecal.errors.PlanecalError`) skips its dataset, not the
run (:mod:`planecal.pipeline.skips`). Nothing here imports Snakemake; the ``snakemake`` object
a script receives is only read for ``log`` and ``wildcards``.
"""

from __future__ import annotations

import logging
import sys
import time
import traceback
from contextlib import contextmanager

log = logging.getLogger("planecal")


def setup_logging(logfile=None, level=logging.INFO, context: str = "") -> None:
    """Log planecal's messages to ``logfile`` (and warnings and errors to stderr).

    Without a log file (the command line) INFO messages go to stderr too. The stderr handler
    clears a :class:`Progress` line drawn on a terminal before it writes, and redraws it after.
    ``context`` (e.g. ``"dataset=mine"``) is written in every line, after the logger's name.
    """
    root = logging.getLogger("planecal")
    root.setLevel(level)
    for h in list(root.handlers):
        root.removeHandler(h)
    where = f" [{context}]".replace("%", "%%") if context else ""
    fmt = logging.Formatter(f"%(asctime)s %(levelname)s %(name)s{where}: %(message)s", "%H:%M:%S")
    if logfile:
        fh = logging.FileHandler(logfile, mode="w")
        fh.setFormatter(fmt)
        root.addHandler(fh)
    sh = _ProgressAwareHandler(sys.stderr)
    sh.setLevel(logging.INFO if not logfile else logging.WARNING)
    sh.setFormatter(fmt)
    root.addHandler(sh)
    root.propagate = False


@contextmanager
def job(snakemake, step: str):
    """Run a pipeline step with logging; on failure say which dataset and step failed.

    Every line logged names the job's wildcards (its dataset). On failure the exception is
    logged with its traceback to the rule's log file, recorded beside it
    (:func:`planecal.pipeline.skips.record`: a :class:`~planecal.errors.PlanecalError` skips
    the dataset, anything else is a failure) and re-raised as a ``SystemExit`` whose message
    names the dataset, the step and the cause (the cause names the file or frame where the
    library knows it).
    """
    from planecal.errors import PlanecalError
    from planecal.pipeline import skips

    logfile = snakemake.log[0] if len(snakemake.log) else None
    wc = dict(snakemake.wildcards.items()) if hasattr(snakemake.wildcards, "items") else {}
    where = ", ".join(f"{k}={v}" for k, v in wc.items())
    setup_logging(logfile, context=where)
    if logfile:
        skips.clear(logfile)
    log.info("step %s started", step)
    t0 = time.perf_counter()
    try:
        yield log
    except Exception as exc:  # noqa: BLE001 - report every failure with its context
        name = wc.get("dataset", wc.get("name", where))
        cause = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        if isinstance(exc, PlanecalError):  # the data refused: this dataset is skipped, the others run
            line = f"dataset '{name}' skipped: step '{step}' refused it: {cause}"
            log.error("%s", line)
            log.info("the refusal's traceback:\n%s", traceback.format_exc())
            kind = skips.SKIPPED
        else:
            line = f"step '{step}' failed for {where}: {cause}"
            log.error("step %s failed: %s\n%s", step, exc, traceback.format_exc())
            kind = skips.FAILED
        if logfile:
            skips.record(logfile, kind, line)
        raise SystemExit(f"planecal: {line}") from exc
    log.info("step %s done in %.1f s", step, time.perf_counter() - t0)


class _ProgressAwareHandler(logging.StreamHandler):
    """A stderr handler that keeps a terminal progress line (:class:`Progress`) below the messages."""

    def emit(self, record) -> None:
        bar = Progress.active
        if bar is not None and bar.stream is self.stream:
            bar.clear()
        super().emit(record)
        if bar is not None and bar.stream is self.stream:
            bar.draw(force=True)


def _terminal_stream():
    """The stream of the planecal logger's INFO-level stderr handler when it is a terminal."""
    for h in logging.getLogger("planecal").handlers:
        if (isinstance(h, logging.StreamHandler) and not isinstance(h, logging.FileHandler)
                and h.level <= logging.INFO):
            stream = getattr(h, "stream", None)
            try:
                if stream is not None and not stream.closed and stream.isatty():
                    return stream
            except (AttributeError, ValueError):  # no isatty, or a closed stream: not a terminal
                continue
    return None


class Progress:
    """The progress of one stage of long work: the one reporter of the library, the command
    line and the pipeline.

    On a terminal (the planecal logger writes INFO to a tty, i.e. the command line run by a
    person) it draws one line, rewritten in place with a carriage return, and ends it with a
    newline when the stage is done. Otherwise (a pipeline log file, a redirected command) it
    logs a plain line at each quarter of the stage (and at least every ``every_s`` seconds):
    at most a handful of lines per stage.

    Call it as any of the library's progress callbacks:

    - ``prog()`` or ``prog(n)``: ``n`` (default 1) more items done;
    - ``prog(done, total)`` or ``prog(done, total, message)``: absolute count (the total may be
      learnt only then; ``message`` names the part of the stage, e.g. the sequence). A smaller
      ``done`` or another ``total`` starts a new line (a new stage).

    Parameters
    ----------
    total : int, optional
        Items in the stage (None or 0: not known yet).
    what : str
        The stage, e.g. ``"segment sim_default/single_plane"``.
    every_s : float
        Non-terminal: also a line after this many seconds without one.
    """

    active = None  # the Progress drawing on the terminal now, if any
    REDRAW_S = 0.1

    def __init__(self, total: int | None = None, what: str = "", *, every_s: float = 60.0):
        self.total = int(total) if total else 0
        self.what, self.message = what, ""
        self.every_s = float(every_s)
        self.done = 0
        self.t0 = self._last = time.perf_counter()
        self._logged_quarter = 0
        self._finished = False
        self.stream = _terminal_stream()

    # -- the callback
    def __call__(self, *args) -> None:
        if len(args) <= 1:
            self.update(self.done + (int(args[0]) if args else 1))
        else:
            self.update(int(args[0]), int(args[1]) if args[1] is not None else None,
                        str(args[2]) if len(args) > 2 and args[2] is not None else None)

    def update(self, done: int, total: int | None = None, message: str | None = None) -> None:
        """Set the count (and the total, the message); redraw or log as needed."""
        if (total is not None and self.total and total != self.total) or done < self.done:
            self.finish()
            self.t0 = time.perf_counter()
            self._logged_quarter, self._finished = 0, False
        if total is not None:
            self.total = int(total)
        if message is not None:
            self.message = message
        self.done = int(done)
        if self.stream is not None:
            Progress.active = self
            self.draw()
            if self.total and self.done >= self.total:
                self.finish()
            return
        quarter = (4 * self.done // self.total) if self.total else 0
        now = time.perf_counter()
        if (self.total and self.done >= self.total) or quarter > self._logged_quarter or now - self._last >= self.every_s:
            self._logged_quarter = max(quarter, self._logged_quarter)
            self._last = now
            log.info("%s", self.text())
            if self.total and self.done >= self.total:
                self._finished = True

    # -- output
    def text(self) -> str:
        """``what: done/total (pct %, message, elapsed s)``."""
        dt = time.perf_counter() - self.t0
        count = f"{self.done}/{self.total} ({100 * self.done / self.total:.0f} %" if self.total else f"{self.done} ("
        detail = f"{self.message}, " if self.message and self.message != self.what else ""
        return f"{self.what}: {count}{', ' if self.total else ''}{detail}{dt:.1f} s)"

    def draw(self, force: bool = False) -> None:
        if self.stream is None or self._finished:
            return
        now = time.perf_counter()
        if not force and now - self._last < self.REDRAW_S and not (self.total and self.done >= self.total):
            return
        self._last = now
        self.stream.write("\r\x1b[K" + self.text())
        self.stream.flush()

    def clear(self) -> None:
        """Erase the terminal line (before another message is written)."""
        if self.stream is not None and not self._finished:
            self.stream.write("\r\x1b[K")
            self.stream.flush()

    def finish(self) -> None:
        """End the stage: on a terminal, leave the last line with a newline."""
        if self._finished:
            return
        if self.stream is not None:
            if self.done:
                self.draw(force=True)
                self.stream.write("\n")
                self.stream.flush()
            if Progress.active is self:
                Progress.active = None
        elif self.done and not (self.total and self.done >= self.total):
            log.info("%s", self.text())
        self._finished = True


def finish_progress() -> None:
    """End the terminal progress line, if one is drawn (before an error or interruption message)."""
    if Progress.active is not None:
        Progress.active.clear()
        Progress.active._finished = True
        Progress.active = None
