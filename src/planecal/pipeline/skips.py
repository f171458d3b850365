"""Datasets the pipeline skipped, before any job or by a job that refused its dataset, and the
run's summary of both with its exit status.

A job that raises a :class:`~planecal.errors.PlanecalError` (a file the dry run could not check,
a calibration the data do not determine) refuses its *dataset*, not the run: the job fails
(nothing half-written) and leaves one line beside its log (:func:`record`,
``logs/<dataset>/<rule>.skipped``); the other datasets run to the end (the workflow profile
``profiles/default`` sets ``keep-going``). A job that fails any other way (a defect) leaves
``logs/<dataset>/<rule>.failed``. At the end :func:`run_summary` lists every skipped dataset
with its line and gives the run's exit status: :data:`EXIT_SKIPPED` when datasets were skipped
and nothing else failed, so that a script sees it; Snakemake's own (1) when a job failed
otherwise.

Only this run's records count: those written since the run started (their modification time;
on a cluster, a shared file system whose clock agrees with the submitting machine's). A job
removes its own records when it starts.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["EXIT_SKIPPED", "FAILED", "SKIPPED", "clear", "record", "record_path", "recorded", "run_summary",
           "skipped_by_jobs"]

EXIT_SKIPPED = 3
"""The exit status of a run (``snakemake``) in which datasets were skipped and everything else
was done."""

SKIPPED, FAILED = "skipped", "failed"


def record_path(logfile, kind: str) -> Path:
    """The record beside a job's log: ``logs/<dataset>/<rule>.log`` -> ``<rule>.<kind>``."""
    return Path(logfile).with_suffix(f".{kind}")


def record(logfile, kind: str, line: str) -> Path:
    """Write a job's one-line outcome (``kind``: :data:`SKIPPED` or :data:`FAILED`) beside its
    log; returns its path."""
    from planecal.io.atomic import write_text

    path = record_path(logfile, kind)
    write_text(path, " ".join(str(line).split()) + "\n")
    return path


def clear(logfile) -> None:
    """Remove a job's records of an earlier run (it runs again)."""
    for kind in (SKIPPED, FAILED):
        try:
            os.remove(record_path(logfile, kind))
        except FileNotFoundError:
            pass


def recorded(kind: str, since: float, root=".", logs: str = "logs") -> list[str]:
    """The lines of the records of ``kind`` written at or after ``since`` (seconds since the
    epoch), sorted by file."""
    return [line for _, _, line in _records(kind, since, root, logs)]


def _records(kind, since, root=".", logs="logs") -> list[tuple[str, str, str]]:
    """``(dataset, rule, line)`` of this run's records of ``kind``, the first written first."""
    out = []
    for p in sorted((Path(root) / logs).glob(f"*/*.{kind}")):
        try:
            t = p.stat().st_mtime
            if t >= since:
                out.append((t, p.parent.name, p.stem, p.read_text().strip()))
        except FileNotFoundError:
            continue
    return [(ds, rule, line) for _, ds, rule, line in sorted(out, key=lambda r: r[0])]


def skipped_by_jobs(since: float, root=".", logs: str = "logs") -> dict[str, str]:
    """The datasets jobs refused in records written at or after ``since`` (0: any run's; a record
    stays until its job runs again), one line each: the first refusal's, and the other steps that
    refused the same dataset (``{dataset: line}``)."""
    first: dict[str, str] = {}
    others: dict[str, list[str]] = {}
    for ds, rule, line in _records(SKIPPED, since, root, logs):
        if ds in first:
            others[ds].append(rule)
        else:
            first[ds], others[ds] = line, []
    return {ds: line + (f" (step(s) {', '.join(repr(r) for r in others[ds])} refused it too)" if others[ds] else "")
            for ds, line in first.items()}


def run_summary(before: dict, *, since: float, failed_jobs: bool, root=".") -> tuple[list[str], int | None]:
    """The lines that end a run and its exit status.

    Parameters
    ----------
    before : dict of str to str
        Datasets (and temporal entries) skipped before any job, with their lines
        (:class:`~planecal.pipeline.datasets.Discovery`).
    since : float
        When the run started (``time.time()``): older records are not this run's.
    failed_jobs : bool
        Whether Snakemake reports a failed job (its ``onerror`` hook).

    Returns
    -------
    lines : list of str
        ``planecal: ...`` lines for stderr: every skipped dataset with its reason, one line a
        dataset however many of its jobs refused it (:func:`skipped_by_jobs`), then the jobs
        that failed otherwise.
    status : int or None
        :data:`EXIT_SKIPPED` when datasets were skipped and nothing else failed; None to leave
        Snakemake's status (0, or 1 when a job failed, not by refusing its data).
    """
    during = list(skipped_by_jobs(since, root).values()) if failed_jobs else []
    failed = recorded(FAILED, since, root) if failed_jobs else []
    n = len(before) + len(during)
    lines = []
    if n:
        lines.append(f"planecal: {n} skipped, the others processed (exit status {EXIT_SKIPPED}; "
                     "list a dataset under `exclude:` in the config to leave it out):")
        lines += [f"planecal:   {line}" for line in list(before.values()) + during]
    lines += [f"planecal: {line}" for line in failed]
    if failed or (failed_jobs and not during):
        return lines, None  # a defect, or a failure no job recorded (killed, missing output)
    return lines, (EXIT_SKIPPED if n else None)
