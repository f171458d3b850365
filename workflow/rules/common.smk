# Dataset discovery and validation, before any job runs.
import glob
import os
import sys

from snakemake.exceptions import WorkflowError

from planecal.dataset import load as load_dataset
from planecal.dataset.names import plain_name_problem
from planecal.errors import ConfigError, DatasetError
from planecal.pipeline.config import check_config_file

# Snakemake keeps the last of two equal keys and lets .nan pass the schema: check each file.
for _f in workflow.configfiles:
    try:
        check_config_file(_f)
    except ConfigError as _exc:
        raise WorkflowError(f"config refused: {_exc}") from None

SIMULATED = {s["name"]: s for s in config["simulate"]}
_names = list(SIMULATED) + ([] if config["datasets"] == "auto" else list(config["datasets"]))
for _n in _names + [t["name"] for t in config.get("temporal", [])]:
    if plain_name_problem(_n):  # the schema's pattern lets '.' and '..' through
        raise WorkflowError(f"config: dataset name {plain_name_problem(_n)}")


def _discover():
    found = sorted(os.path.basename(os.path.dirname(p)) for p in glob.glob("data/*/dataset.yaml"))
    # A folder name becomes part of every output path: refuse the ones that are not plain
    # names (spaces, non-ASCII letters, ...) by name, and run the others.
    for n in [n for n in found if plain_name_problem(n)]:
        print(f"planecal: data/{n}/ skipped: folder name {plain_name_problem(n)}; rename the folder to process it",
              file=sys.stderr)
    found = [n for n in found if not plain_name_problem(n)]
    found = [n for n in found if "__" not in n]  # <dataset>__<variant>: inputs of the error budget
    if config["datasets"] == "auto":
        names = sorted(set(found) | set(SIMULATED))
    else:
        names = list(config["datasets"])
        for n in names:
            if n not in found and n not in SIMULATED:
                raise WorkflowError(
                    f"config/config.yaml: datasets: '{n}' has no data/{n}/dataset.yaml and is not in 'simulate'"
                )
    return [n for n in names if n not in set(config["exclude"])]


DATASETS = _discover()

# A drop-in dataset is refused here, before any job runs; a simulated one is validated by
# the track rule once the acquire rule has written it (and here, if it already exists).
UNKNOWN_PLANE_DATASETS = []  # a sequence on a 'pose: unknown' plane and no validation frames
for _name in DATASETS:
    if os.path.exists(f"data/{_name}/dataset.yaml"):
        try:
            _ds = load_dataset(f"data/{_name}")
        except DatasetError as _exc:
            raise WorkflowError(f"dataset '{_name}' refused: {_exc}") from None
        if _ds.validation is None and any(_ds.sequence_kind(k) == "unknown_plane" for k in _ds.sequences):
            UNKNOWN_PLANE_DATASETS.append(_name)


wildcard_constraints:
    dataset="[A-Za-z0-9_.-]+",
    n=r"\d+",


def calibration_config():
    """The configuration sections every known-plane calibration reads (planecal.estimation.options)."""
    return {k: config[k] for k in ("ransac", "refine", "competing_models", "diagnostics")}


def plane_unknown_config():
    """The configuration sections the unknown-plane calibration reads (planecal.unknown_plane.options)."""
    return {k: config[k] for k in ("ransac", "refine", "unknown_plane")}


def dataset_yaml(wildcards):
    return f"data/{wildcards.dataset}/dataset.yaml"


def trial_outputs(wildcards):
    return [f"results/{wildcards.dataset}/trials/N{n}.csv" for n in config["trials"]["n_frames"]]


REPORT_FILES = [
    "table1_pra_by_depth.csv",
    "table1_pra_by_depth.md",
    "fig09_parameters.png",
    "fig11_pra_reprojection.png",
    "fig12_single_vs_multi_plane.png",
    "calibration.json",
    "calibration_plus.xml",
    "ImageToProbe.tfm",
    "trials.csv",
    "measurement_quality.md",
    "diagnostics.md",
    "uncertainty_coverage.md",
    "uncertainty_coverage.csv",
    "debug.rrd",
    "methods.csv",
    "fig_methods.png",
]


UNKNOWN_PLANE_REPORT_FILES = [
    "calibration.json",
    "calibration_plus.xml",
    "ImageToProbe.tfm",
    "residuals.csv",
    "repeatability.json",
    "repeatability.png",
    "spacing.json",
    "summary.md",
]

# reports of datasets with ground truth (simulated) only
GT_REPORT_FILES = ["limit.csv", "fig_limit.png", "error_budget.csv", "fig_error_budget.png"]


def has_ground_truth(d):
    return d in SIMULATED or os.path.exists(f"data/{d}/ground_truth.yaml")


def all_outputs():
    return [f"reports/{d}/{f}" for d in DATASETS
            for f in (UNKNOWN_PLANE_REPORT_FILES if d in UNKNOWN_PLANE_DATASETS else REPORT_FILES)] + [
        f"reports/{d}/{f}" for d in DATASETS if d not in UNKNOWN_PLANE_DATASETS and has_ground_truth(d)
        for f in GT_REPORT_FILES
    ]
