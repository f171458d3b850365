"""What the workflow decides before any job: dry runs (``snakemake -n``) on hand-written datasets.

No job runs here (the end-to-end run is tests/test_pipeline.py): each test sets up a working
directory with its own config and data, and reads what Snakemake would do.
"""

from __future__ import annotations

import yaml
from workflow_data import dry_run_jobs, known_plane_dataset, plus_dataset, snakemake, workdir

from planecal.pipeline.datasets import CALIBRATION_FILES

CALIBRATION_RULES = {"track", "segment", "wires", "measurements", "calibrate_all", "trust_report", "measurement_quality",
                     "rerun_stage", "debug_recording"}
STUDY_RULES = {"trials", "evaluate", "report", "methods", "methods_report", "uncertainty_coverage", "limit",
               "error_budget", "error_budget_base_trials"}


def rules_of(jobs: dict, dataset: str) -> set[str]:
    return {rule for rule, names in jobs.items() if dataset in names}


def test_a_drop_in_gets_its_calibration_and_report_and_the_study_when_asked(tmp_path):
    wd = workdir(tmp_path / "w")
    known_plane_dataset(wd / "data" / "mine")
    assert rules_of(dry_run_jobs(wd), "mine") == CALIBRATION_RULES
    (wd / "config" / "config.yaml").write_text(
        (wd / "config" / "config.yaml").read_text().replace("study: {}", "study: {mine: trials}"))
    got = rules_of(dry_run_jobs(wd), "mine")
    assert got >= CALIBRATION_RULES | {"trials", "evaluate", "report", "methods", "uncertainty_coverage"}
    assert not got & {"limit", "error_budget"}  # no ground truth


def test_a_dataset_with_a_wrong_transform_is_skipped_before_any_job_and_the_others_run(tmp_path):
    wd = workdir(tmp_path / "w")
    known_plane_dataset(wd / "data" / "mine")
    plus_dataset(wd / "data" / "sweep", "ProbeToRefrence")
    r = snakemake(wd, "-n")
    assert r.returncode == 0, r.stderr[-3000:]
    line = next(x for x in r.stderr.splitlines() if "'sweep'" in x)
    assert "skipped" in line and "sweep/dataset.yaml: sequences.sweep.plus.transform" in line
    assert "no transform 'ProbeToRefrence'" in line and "(available: ProbeToTracker, ReferenceToTracker)" in line
    assert "dataset=sweep" not in r.stdout and "dataset=mine" in r.stdout
    # nothing else to run: the dry run fails, with the line
    cfg = yaml.safe_load((wd / "config" / "config.yaml").read_text())
    cfg["exclude"] = ["mine"]
    (wd / "config" / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    r = snakemake(wd, "-n")
    assert r.returncode != 0 and "nothing to process" in r.stdout + r.stderr and "ProbeToRefrence" in r.stderr
    assert not (wd / "results").exists() and not (wd / "logs").exists()


def test_the_report_leaves_out_a_dataset_not_processed_yet(tmp_path):
    wd = workdir(tmp_path / "w")
    known_plane_dataset(wd / "data" / "mine")
    r = snakemake(wd, "--report", "report.html")
    out = r.stdout + r.stderr
    assert r.returncode != 0 and "nothing processed yet: run `snakemake --cores 2` first" in out
    assert "marked for report but does not exist" not in out
    known_plane_dataset(wd / "data" / "done")
    for f in CALIBRATION_FILES:  # as if processed
        p = wd / "reports" / "done" / f
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("# done\n")
    known_plane_dataset(wd / "data" / "refused")  # its last run's calibrate_all job refused it
    from planecal.pipeline.skips import SKIPPED, record

    why = "dataset 'refused' skipped: step 'calibrate_all' refused it: the probe's motion cannot determine the calibration"
    record(wd / "logs" / "refused" / "calibrate_all.log", SKIPPED, why)
    r = snakemake(wd, "--report", "report.html")
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    assert "planecal: mine is not processed yet: not in the report" in r.stderr
    assert f"planecal: refused is not in the report: {why}" in r.stderr and "refused is not processed yet" not in r.stderr
    assert (wd / "report.html").is_file()


def test_a_config_typo_gets_one_line_not_the_schema(tmp_path):
    wd = workdir(tmp_path / "w")
    known_plane_dataset(wd / "data" / "mine")
    cfg = (wd / "config" / "config.yaml").read_text()
    (wd / "config" / "config.yaml").write_text(cfg.replace("ransac:", "ransca:", 1))
    r = snakemake(wd, "-n")
    out = "\n".join(x for x in (r.stdout + r.stderr).strip().splitlines()
                    if not x.startswith("Using workflow specific profile"))  # Snakemake's line: profiles/default
    assert r.returncode != 0
    assert "config/config.yaml: unknown key 'ransca'; did you mean 'ransac'?" in out
    assert len(out.splitlines()) == 1 and "additionalProperties" not in out


def test_settings_in_a_configfile_of_their_own_are_used_and_a_refusal_names_its_source(tmp_path):
    wd = workdir(tmp_path / "w")
    known_plane_dataset(wd / "data" / "mine")
    known_plane_dataset(wd / "data" / "other")
    mine = tmp_path / "mine.yaml"  # a user's settings kept beside the shipped config
    mine.write_text("exclude: [other]\n")
    r = snakemake(wd, "-n", "--configfile", str(mine))
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    assert "dataset=mine" in r.stdout and "dataset=other" not in r.stdout
    # a value given on the command line is refused as coming from there too
    r = snakemake(wd, "-n", "--configfile", str(mine), "--config", "datasets=[nosuch]")
    assert r.returncode != 0
    assert f"config refused: {mine}, config/config.yaml, --config: datasets: 'nosuch' has no data/nosuch/dataset.yaml" \
        in r.stdout + r.stderr, (r.stdout + r.stderr)[-3000:]
