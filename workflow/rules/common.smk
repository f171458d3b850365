# Which datasets run and what each gets, decided before any job (planecal.pipeline.datasets):
# every data/*/dataset.yaml and simulated session is loaded and checked; one that fails is
# skipped with one line naming its file and field, and the others run. The input functions
# of the rules are here too.
import re
import sys

from snakemake.exceptions import WorkflowError

from planecal.errors import ConfigError
from planecal.pipeline.datasets import discover, discover_temporal, processed
from planecal.pipeline.rerun_log import STAGES
from planecal.study.options import ErrorBudgetOptions, TrialsOptions

CONFIG_NAME = ", ".join(workflow.configfiles) or "config"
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
    ready = [n for n in names if processed(files(n))]
    for n in names:
        if n not in ready:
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


def rerun_inputs(wildcards):
    d = f"results/{wildcards.dataset}"
    base = {"dataset": dataset_yaml(wildcards), "tracking": f"{d}/tracking.json"}
    calibration = {"calibration": f"{d}/calibration_all.json"}
    study = {"trials": f"reports/{wildcards.dataset}/trials.csv"} if plan(wildcards).trials else {}
    extra = {
        "tracking": {},
        "segmentation": {"segments": f"{d}/segments.json", "wires": f"{d}/wires.json", **calibration},
        "calibration": calibration,
        "evaluation": {"wires": f"{d}/wires.json", **calibration, **study},
    }[wildcards.stage]
    return {**base, **extra}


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
