"""Which datasets the pipeline processes and what each one gets, decided before any job runs.

:func:`discover` reads the configuration (``datasets``, ``exclude``, ``simulate``, ``study``)
and the folders ``data/*/dataset.yaml``, loads and checks every dataset
(:func:`planecal.dataset.load`, then :func:`planecal.pipeline.preflight.check_plus_sources`),
and returns a :class:`DatasetPlan` per dataset to process. A dataset that fails is *skipped*:
one line naming its file and field, and the others run.

What a dataset gets (docs/pipeline.md):

- a plane of unknown pose (``pose: unknown``, no validation frames): its calibration with the
  plane, the split-half repeatability, the summary, the diagnostics and the debug recording
  (:data:`UNKNOWN_PLANE_FILES`);
- any other dataset: its all-frame calibration (JSON, PLUS XML), diagnostics, measurement
  quality and debug recording (:data:`CALIBRATION_FILES`); with a ``study`` of ``trials`` or
  ``paper`` also the paper's trial study (:data:`STUDY_FILES`; with ground truth
  :data:`GROUND_TRUTH_STUDY_FILES` too); ``paper`` puts the paper's Table 1 beside ours.

A dataset's study comes from the configuration's ``study`` mapping, else (a simulated session)
its ``simulate`` entry, else its ``dataset.yaml``'s ``study``, else the dataset schema's default
(``none``: a user's acquisition gets its calibration and report, not the study).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from planecal.dataset import load as load_dataset
from planecal.dataset import schema as dataset_schema
from planecal.dataset.model import DATASET_FILE, GROUND_TRUTH_FILE
from planecal.dataset.names import plain_name_problem
from planecal.errors import ConfigError, DatasetError
from planecal.options import Options, section, unknown_key_message
from planecal.pipeline.preflight import check_plus_sources, temporal_problem

__all__ = ["CALIBRATION_FILES", "GROUND_TRUTH_STUDY_FILES", "STUDY_FILES", "STUDY_LEVELS", "UNKNOWN_PLANE_FILES",
           "DatasetPlan", "Discovery", "SimulatedSession", "TemporalOptions", "discover", "discover_temporal", "processed"]

STUDY_LEVELS = ("none", "trials", "paper")

#: Every known-plane dataset's reports: its calibration and what tells whether to trust it.
CALIBRATION_FILES = (
    "calibration.json",
    "calibration_plus.xml",
    "calibration_ImageToProbe.tfm",
    "diagnostics.md",
    "measurement_quality.md",
    "debug.rrd",
)

#: The paper's trial study (``study: trials`` or ``paper``).
STUDY_FILES = (
    "table1_pra_by_depth.csv",
    "table1_pra_by_depth.md",
    "fig09_parameters.png",
    "fig11_pra_reprojection.png",
    "fig12_single_vs_multi_plane.png",
    "trials.csv",
    "uncertainty_coverage.md",
    "uncertainty_coverage.csv",
    "methods.csv",
    "fig_methods.png",
)

#: The study's parts that need ground truth (simulated datasets): the accuracy limit, the error budget.
GROUND_TRUTH_STUDY_FILES = ("limit.csv", "fig_limit.png", "error_budget.csv", "fig_error_budget.png")

#: A dataset on a plane of unknown pose (docs/unknown_plane.md).
UNKNOWN_PLANE_FILES = (
    "calibration.json",
    "calibration_plus.xml",
    "calibration_ImageToProbe.tfm",
    "diagnostics.md",
    "debug.rrd",
    "residuals.csv",
    "repeatability.json",
    "repeatability.png",
    "spacing.json",
    "summary.md",
)

VARIANT_SEPARATOR = "__"
"""``data/<dataset>__<variant>/``: a session the pipeline renders for a dataset's study (the
error budget's paper-like tracking), not a dataset of its own."""


@section("simulate[]")
class SimulatedSession(Options):
    """A simulated session of the configuration's ``simulate`` list (descriptions in the schema).

    Attributes
    ----------
    name : str
        Folder under ``data/``.
    seed : int
        The simulator's seed.
    config : str or None
        A YAML of simulation overrides.
    study : {"none", "trials", "paper"}
    """

    name: str
    seed: int
    config: str | None
    study: str


@section("temporal[]")
class TemporalOptions(Options):
    """An entry of the configuration's ``temporal`` list: one pair of PLUS streams whose tracker lag
    the pipeline estimates (descriptions in the schema).

    Attributes
    ----------
    name : str
        Report folder name (``reports/<name>/lag.json``).
    video, tracker : str
        PLUS files with the images and with the poses (may be the same file).
    transform : str or None
        The probe's pose (``<From>To<To>``); None: ``ProbeToReference``.
    max_lag_s : float
        Lags searched: ``[-max_lag_s, max_lag_s]``.
    """

    name: str
    video: str
    tracker: str
    transform: str | None
    max_lag_s: float


@dataclass(frozen=True)
class DatasetPlan:
    """What the pipeline makes of one dataset.

    Attributes
    ----------
    name : str
        The folder under ``data/`` (and under ``reports/``, ``results/``).
    unknown_plane : bool
        A sequence on a plane of unknown pose and no validation frames: the unknown-plane outputs.
    study : {"none", "trials", "paper"}
        The trial study, and whether Table 1 shows the paper's values ("none" for an
        unknown-plane dataset).
    ground_truth : bool
        A simulated session (its ``ground_truth.yaml``): the study's limit and error budget.
    simulated : bool
        Generated by the ``acquire`` rule (a ``simulate`` entry).
    """

    name: str
    unknown_plane: bool
    study: str
    ground_truth: bool
    simulated: bool

    @property
    def trials(self) -> bool:
        """Whether the dataset gets the trial study."""
        return self.study != "none"

    @property
    def paper(self) -> bool:
        """Whether its Table 1 (and error budget) shows the paper's values."""
        return self.study == "paper"

    @property
    def report_files(self) -> tuple[str, ...]:
        """The files the dataset gets under ``reports/<name>/``."""
        if self.unknown_plane:
            return UNKNOWN_PLANE_FILES
        files = CALIBRATION_FILES
        if self.trials:
            files += STUDY_FILES + (GROUND_TRUTH_STUDY_FILES if self.ground_truth else ())
        return files

    @property
    def rerun_stages(self) -> tuple[str, ...]:
        """The stages of its debug recording (:mod:`planecal.pipeline.rerun_log`)."""
        from planecal.pipeline.rerun_log import STAGES, UNKNOWN_PLANE_STAGES

        return UNKNOWN_PLANE_STAGES if self.unknown_plane else STAGES

    def outputs(self) -> list[str]:
        """The dataset's targets, ``reports/<name>/<file>``."""
        return [f"reports/{self.name}/{f}" for f in self.report_files]


@dataclass(frozen=True)
class Discovery:
    """The outcome of :func:`discover`.

    Attributes
    ----------
    plans : dict of str to DatasetPlan
        The datasets to process, in order.
    skipped : dict of str to str
        Datasets left out, each with one line saying why (the file and the field).
    """

    plans: dict = field(default_factory=dict)
    skipped: dict = field(default_factory=dict)

    @property
    def unknown_plane(self) -> list[str]:
        """The names of the unknown-plane datasets."""
        return [n for n, p in self.plans.items() if p.unknown_plane]

    def outputs(self) -> list[str]:
        """Every dataset's targets."""
        return [f for p in self.plans.values() for f in p.outputs()]


def _one_line(text: str) -> str:
    """``text`` on one line; the problems of a multi-line message (each on a line of its own after
    the first) kept apart by " | "."""
    head, *rest = str(text).splitlines() or [""]
    parts = [" ".join(p.split()) for p in rest if p.strip()]
    return " ".join(head.split()) + (" " + " | ".join(parts) if parts else "")


def dataset_study_default() -> str:
    """The dataset schema's default ``study`` of a ``dataset.yaml`` without one."""
    return dataset_schema()["properties"]["study"]["default"]


def found_datasets(data_dir) -> tuple[list[str], dict[str, str]]:
    """The folders ``<data_dir>/*/dataset.yaml`` (sorted), and those skipped for their name.

    A folder whose name is not plain (spaces, non-ASCII letters, ...) is skipped, with a line
    saying how to fix it; a ``<dataset>__<variant>`` folder is no dataset (see
    :data:`VARIANT_SEPARATOR`).
    """
    data_dir = Path(data_dir)
    names = sorted(p.parent.name for p in data_dir.glob(f"*/{DATASET_FILE}"))
    skipped = {n: f"{data_dir / n}/ skipped: folder name {plain_name_problem(n)}; rename the folder to process it"
               for n in names if plain_name_problem(n)}
    return [n for n in names if n not in skipped and VARIANT_SEPARATOR not in n], skipped


def check_config(config: dict, root=".", where: str = "config") -> None:
    """Refuse what the schema cannot: a dataset or temporal name of the configuration that is
    not plain (the schema's pattern lets ``.`` and ``..`` through), and a missing
    ``error_budget.paper_tracking`` file when ``error_budget.full`` renders it.

    Raises
    ------
    ConfigError
    """
    listed = [] if config["datasets"] == "auto" else list(config["datasets"])
    names = [s["name"] for s in config["simulate"]] + listed + [t["name"] for t in config["temporal"]]
    for n in names:
        if plain_name_problem(n):
            raise ConfigError(f"{where}: dataset name {plain_name_problem(n)}")
    from planecal.study.options import ErrorBudgetOptions

    budget = ErrorBudgetOptions.from_config(config["error_budget"], where=f"{where}: error_budget")
    path = Path(budget.paper_tracking)
    if budget.full and not (path if path.is_absolute() else Path(root) / path).is_file():
        raise ConfigError(f"{where}: error_budget.paper_tracking: file not found: {budget.paper_tracking!r} "
                          "(the simulation overrides of the paper-like tracking, needed with error_budget.full)")


def study_level(name: str, config: dict, raw: dict | None, simulated: SimulatedSession | None) -> str:
    """A dataset's study: the configuration's ``study`` mapping, else its ``simulate`` entry,
    else its ``dataset.yaml`` (``raw``), else the dataset schema's default."""
    if name in config["study"]:
        return config["study"][name]
    if simulated is not None:
        return simulated.study
    if raw is not None and "study" in raw:
        return raw["study"]
    return dataset_study_default()


def _simulated_problem(session: SimulatedSession, k: int, where: str, root: Path) -> str:
    if session.config is not None:
        p = Path(session.config)
        if not (p if p.is_absolute() else root / p).is_file():
            return f"{where}: simulate[{k}].config: file not found: {session.config!r} (a YAML of simulation overrides)"
    return ""


def discover(config: dict, root=".", *, where: str = "config") -> Discovery:
    """The datasets to process and what each one gets.

    Parameters
    ----------
    config : dict
        The pipeline's configuration, validated (every key present: the schema's defaults
        filled in).
    root : path-like
        The working directory (holding ``data/``).
    where : str
        How to name the configuration in messages (e.g. ``"config/config.yaml"``).

    Returns
    -------
    Discovery

    Raises
    ------
    ConfigError
        A dataset name of the configuration is not plain, a listed dataset has no
        ``data/<name>/dataset.yaml`` and is not simulated, or the ``study`` mapping names a
        dataset that is neither.
    """
    root = Path(root)
    data = root / "data"
    check_config(config, root, where)
    sessions = {s["name"]: (k, SimulatedSession.from_config(s, where=f"{where}: simulate[{k}]"))
                for k, s in enumerate(config["simulate"])}
    found, skipped = found_datasets(data)
    if config["datasets"] == "auto":
        names = sorted(set(found) | set(sessions))
    else:
        names = list(config["datasets"])
        for n in names:
            if n not in found and n not in sessions:
                raise ConfigError(f"{where}: datasets: '{n}' has no data/{n}/{DATASET_FILE} and is not in 'simulate'")
    known = sorted(set(found) | set(sessions))
    for n in config["study"]:
        if n not in known:
            raise ConfigError(unknown_key_message(f"{where}: study", n, known))
    excluded = set(config["exclude"])
    plans = {}
    for name in [n for n in names if n not in excluded]:
        k, session = sessions.get(name, (None, None))
        if session is not None:
            why = _simulated_problem(session, k, where, root)
            if why:
                skipped[name] = why
                continue
        plan = _plan(name, data / name, config, session)
        if isinstance(plan, str):
            skipped[name] = plan
        else:
            plans[name] = plan
    return Discovery(plans, skipped)


def _plan(name: str, folder: Path, config: dict, session: SimulatedSession | None) -> DatasetPlan | str:
    """The plan of one dataset, or the line saying why it is skipped."""
    if not (folder / DATASET_FILE).exists():  # a simulated session the acquire rule will write
        return DatasetPlan(name, unknown_plane=False, study=study_level(name, config, None, session), ground_truth=True,
                           simulated=True)
    try:
        ds = load_dataset(folder)
        check_plus_sources(ds)
    except DatasetError as exc:
        return f"dataset '{name}' skipped: {_one_line(exc)}"
    unknown = ds.validation is None and any(ds.sequence_kind(k) == "unknown_plane" for k in ds.sequences)
    return DatasetPlan(name, unknown_plane=unknown,
                       study="none" if unknown else study_level(name, config, ds.raw, session),
                       ground_truth=session is not None or (folder / GROUND_TRUTH_FILE).exists(),
                       simulated=session is not None)


def processed(paths, root=".") -> bool:
    """Whether every one of ``paths`` (relative to ``root``) exists (a dataset's targets:
    whether it can be in ``snakemake --report``)."""
    root = Path(root)
    return all(os.path.exists(root / p) for p in paths)


def discover_temporal(config: dict, root=".", *, where: str = "config") -> tuple[dict, dict]:
    """The entries of the configuration's ``temporal`` list that can run, and those skipped.

    Returns
    -------
    entries : dict of str to TemporalOptions
        By name, in order.
    skipped : dict of str to str
        By name, one line naming the entry, the field and what was expected
        (:func:`planecal.pipeline.preflight.temporal_problem`).
    """
    entries, skipped = {}, {}
    for k, t in enumerate(config["temporal"]):
        entry = TemporalOptions.from_config(t, where=f"{where}: temporal[{k}]")
        why = temporal_problem(entry, f"{where}: temporal[{k}]", root)
        if why:
            skipped[entry.name] = f"temporal calibration '{entry.name}' skipped: {_one_line(why)}"
        else:
            entries[entry.name] = entry
    return entries, skipped
