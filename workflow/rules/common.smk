# Which datasets run and what each gets, decided before any job (planecal.pipeline.datasets):
# every data/*/dataset.yaml and simulated session is loaded and checked; one that fails is
# skipped with one line naming its file and field, and the others run. The input functions
# of the rules are here too.
import re
import sys
import time

from snakemake.exceptions import WorkflowError

from planecal.errors import ConfigError
from planecal.pipeline.config import config_sources
from planecal.pipeline.datasets import discover, discover_temporal, processed
from planecal.pipeline.rerun_log import STAGES
from planecal.study.options import ErrorBudgetOptions, TrialsOptions

RUN_START = time.time()  # a job's record of a skipped dataset counts when written after this (pipeline.skips)
CONFIG_NAME = config_sources(workflow.configfiles, workflow.config_settings.config)
try:
    DISCOVERY = discover(config, ".", where=CONFIG_NAME)
    TEMPORAL, TEMPORAL_SKIPPED = discover_temporal(config, ".", where=CONFIG_NAME)
except ConfigError as _exc:
    raise WorkflowError(f"config refused: {_exc}") from None
PLANS = DISCOVERY.plans
SKIPPED = {**DISCOVERY.skipped, **TEMPORAL_SKIPPED}
SIMULATED = {s["name"]: s for s in config["simulate"]}
UNKNOWN_PLANE_RE = "|".join(re.escape(n) for n in DISCOVERY.unknown_plane) or "(?!)"
TRIALS = TrialsOptions.from_config(config["trials"])
EB = ErrorBudgetOptions.from_config(config["error_budget"])


def print_skipped():
    for line in SKIPPED.values():
        print(f"planecal: {line}", file=sys.stderr)


def finish_run(failed_jobs):
    """The run's last lines: every dataset skipped (before any job, or refused by a job) with
    its reason; exit status 3 when datasets were skipped and nothing else failed."""
    from planecal.pipeline.skips import run_summary

    lines, status = run_summary(SKIPPED, since=RUN_START, failed_jobs=failed_jobs)
    for line in lines:
        print(line, file=sys.stderr)
    if status is not None:
        raise SystemExit(status)


print_skipped()
if SKIPPED and not PLANS and not TEMPORAL:
    raise WorkflowError("nothing to process: every dataset was skipped (see above)")

# `snakemake --report` reads what a run wrote: a dataset not processed yet is left out of it.
REPORTING = any(a == "--report" or a.startswith("--report=") for a in sys.argv)


def temporal_files(name):
    return [f"reports/{name}/{f}" for f in ("lag.json", "lag.png")]


def reported(names, files):
    if not REPORTING:
        return list(names)
    from planecal.pipeline.skips import skipped_by_jobs

    ready = [n for n in names if processed(files(n))]
    refusals = skipped_by_jobs(0.0) if len(ready) < len(names) else {}  # the last run's, whenever it was
    for n in names:
        if n in ready:
            continue
        if n in refusals:  # run again it is refused again: say why instead of "run the pipeline"
            print(f"planecal: {n} is not in the report: {refusals[n]}", file=sys.stderr)
        else:
            print(f"planecal: {n} is not processed yet: not in the report (run `snakemake --cores 2` first)", file=sys.stderr)
    return ready


REPORTED = reported(PLANS, lambda n: PLANS[n].outputs())
REPORTED_TEMPORAL = reported(TEMPORAL, temporal_files)
if REPORTING and not REPORTED and not REPORTED_TEMPORAL:
    raise WorkflowError("nothing processed yet: run `snakemake --cores 2` first, then `snakemake --report report.html`")


wildcard_constraints:
    dataset="[A-Za-z0-9_.-]+",
    n=r"\d+",


def dataset_targets():
    return [f for n in REPORTED for f in PLANS[n].outputs()]


def temporal_targets():
    return [f for n in REPORTED_TEMPORAL for f in temporal_files(n)]


def plan(wildcards):
    if wildcards.dataset not in PLANS:
        raise WorkflowError(f"dataset '{wildcards.dataset}' is not processed: not under data/, excluded or skipped")
    return PLANS[wildcards.dataset]


def calibration_config():
    """The configuration sections every known-plane calibration reads (planecal.estimation.options)."""
    return {k: config[k] for k in ("ransac", "refine", "competing_models", "diagnostics", "imaging_model")}


def plane_unknown_config():
    """The configuration sections the unknown-plane calibration reads (planecal.unknown_plane.options)."""
    return {k: config[k] for k in ("ransac", "refine", "unknown_plane", "imaging_model")}


def dataset_yaml(wildcards):
    return f"data/{wildcards.dataset}/dataset.yaml"


def trial_outputs(wildcards):
    return [f"results/{wildcards.dataset}/trials/N{n}.csv" for n in TRIALS.n_frames]


def method_outputs(wildcards):
    return [f"results/{wildcards.dataset}/methods/N{n}.csv" for n in TRIALS.n_frames]


def calibration_input(wildcards):
    """A dataset's calibrations: every sequence's (known plane), or the document (plane unknown)."""
    if plan(wildcards).unknown_plane:
        return f"reports/{wildcards.dataset}/calibration.json"
    return f"results/{wildcards.dataset}/calibration_all.json"


def rerun_inputs(wildcards):
    d = f"results/{wildcards.dataset}"
    p = plan(wildcards)
    if wildcards.stage not in p.rerun_stages:
        raise WorkflowError(f"dataset '{wildcards.dataset}' has no Rerun stage '{wildcards.stage}' (its stages: {', '.join(p.rerun_stages)})")
    base = {"dataset": dataset_yaml(wildcards), "tracking": f"{d}/tracking.json"}
    calibration = {"calibration": calibration_input(wildcards)}
    wires = {} if p.unknown_plane else {"wires": f"{d}/wires.json"}
    measurements = {} if p.unknown_plane else {"measurements": f"{d}/measurements.json"}
    study = {"trials": f"reports/{wildcards.dataset}/trials.csv"} if p.trials else {}
    extra = {
        "tracking": {},
        "segmentation": {"segments": f"{d}/segments.json", **wires},
        "calibration": {"segments": f"{d}/segments.json", **calibration, **measurements},
        "evaluation": {**wires, **calibration, **study},
    }[wildcards.stage]
    return {**base, **extra}


def rerun_stage_files(wildcards):
    return [f"results/{wildcards.dataset}/rerun/{stage}.rrd" for stage in plan(wildcards).rerun_stages]


def error_budget_inputs(wildcards):
    d = wildcards.dataset
    out = {
        "dataset": f"data/{d}/dataset.yaml",
        "tracking": f"results/{d}/tracking.json",
        "wires": f"results/{d}/wires.json",
        "segments": f"results/{d}/segments.json",
        "measurements": f"results/{d}/measurements.json",
        "trials": f"results/{d}/error_budget/trials.csv",
    }
    if EB.full:
        p = f"{d}__paper_tracking"
        out.update(pt_dataset=f"data/{p}/dataset.yaml", pt_tracking=f"results/{p}/tracking.json",
                   pt_wires=f"results/{p}/wires.json", pt_segments=f"results/{p}/segments.json",
                   pt_measurements=f"results/{p}/measurements.json")
    return out


def budget_main_trials(wildcards):
    # the main study's trial files at the budget's N, where it has them (reused, not rerun)
    return [f"results/{wildcards.dataset}/trials/N{n}.csv" for n in EB.n_frames if n in set(TRIALS.n_frames)]
