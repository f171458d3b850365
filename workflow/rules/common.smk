# Dataset discovery and validation, before any job runs.
import glob
import os

from snakemake.exceptions import WorkflowError

from planecal.dataset import load as load_dataset
from planecal.errors import DatasetError

SIMULATED = {s["name"]: s for s in config["simulate"]}


def _discover():
    found = sorted(os.path.basename(os.path.dirname(p)) for p in glob.glob("data/*/dataset.yaml"))
    if config["datasets"] == "auto":
        names = sorted(set(found) | set(SIMULATED))
    else:
        names = list(config["datasets"])
        for n in names:
            if n not in found and n not in SIMULATED:
                raise WorkflowError(
                    f"config/config.yaml: datasets: '{n}' has no data/{n}/dataset.yaml and is not in 'simulate'"
                )
    return [n for n in names if n not in set(config.get("exclude", []))]


DATASETS = _discover()

# A drop-in dataset is refused here, before any job runs; a simulated one is validated by
# the track rule once the acquire rule has written it (and here, if it already exists).
for _name in DATASETS:
    if os.path.exists(f"data/{_name}/dataset.yaml"):
        try:
            load_dataset(f"data/{_name}")
        except DatasetError as _exc:
            raise WorkflowError(f"dataset '{_name}' refused: {_exc}") from None


wildcard_constraints:
    dataset="[A-Za-z0-9_.-]+",
    n=r"\d+",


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
    "trials.csv",
    "measurement_quality.md",
    "debug.rrd",
    "methods.csv",
    "fig_methods.png",
]


def all_outputs():
    return [f"reports/{d}/{f}" for d in DATASETS for f in REPORT_FILES]
