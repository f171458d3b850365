"""The workflow run through a cluster-style executor, not planned only.

Snakemake's generic cluster executor (``snakemake-executor-plugin-cluster-generic``) submits
every job script to a batch system's submit command and learns the job's end from marker files
on the shared file system. Here the "batch system" is a submit script written by the test: it
queues the job (its rule, threads, memory and time limit, as ``sbatch`` would get them), starts
the job script in the background, detached, with its output in a file of its own, and prints a
job id. So each job runs in a Snakemake process of its own that re-reads the Snakefile and the
dataset discovery, writes its log and its outputs to the working folder the main process reads,
and a job that refuses its dataset leaves the record the main process's summary reads: what a
cluster user depends on (docs/pipeline.md, "On a cluster").

Three jobs on the suite's tiny session as a tracker's recording (its tracking and segmentation)
and a copy of it with one undecodable frame (its segmentation fails: that dataset is skipped),
beside a dataset the checks before any job skip.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys

import pytest
import yaml
from builders import REPO, tiny_config, tracked_single_plane, undecodable_png, write_config

pytestmark = [pytest.mark.slow]

SUBMIT = """#!/bin/sh
# A batch system's submit command, as sbatch is: queue the job, print its id, return at once.
# $1 rule, $2 threads, $3 mem_mb, $4 runtime (min), $5 the job script.
q="{queue}"
id="job$(date +%s%N)"
echo "$id $1 $2 $3 $4" >> "$q/queue.txt"
cp "$5" "$q/$id.sh"
nohup sh "$5" > "$q/$id.out" 2>&1 < /dev/null &
echo "$id"
"""


def _declared(rule: str) -> tuple[int, int, int]:
    """(threads, mem_mb, runtime) of a rule as its .smk file declares them."""
    text = "\n".join((REPO / "workflow" / "rules" / f).read_text() for f in ("track.smk", "segment.smk"))
    body = text.split(f"rule {rule}:", 1)[1].split("\nrule ", 1)[0]
    grab = lambda key: int(re.search(rf"{key}\s*[:=]\s*(\d+)", body).group(1))  # noqa: E731
    return grab("threads"), grab("mem_mb"), grab("runtime")


def test_the_workflow_runs_through_a_cluster_executor(tmp_path, tiny_session):
    from planecal.dataset import load
    from planecal.segmentation.driver import segment_dataset

    wd = tmp_path / "wd"
    write_config(wd, {**tiny_config(wd), "simulate": []})
    tracked_single_plane(tiny_session, wd / "data" / "good")
    tracked_single_plane(tiny_session, wd / "data" / "bad")
    frames = yaml.safe_load((wd / "data" / "bad" / "dataset.yaml").read_text())["sequences"]["single_plane"]["frames"]
    victim = wd / "data" / "bad" / frames[1]["ultrasound"]
    victim.write_bytes(undecodable_png(victim.read_bytes()))
    (wd / "data" / "typo").mkdir()  # skipped before any job: the summary of the main process has both kinds
    (wd / "data" / "typo" / "dataset.yaml").write_text(
        (wd / "data" / "good" / "dataset.yaml").read_text().replace("ultrasound:", "ultrasund:", 1))
    queue = tmp_path / "queue"
    queue.mkdir()
    (tmp_path / "submit.sh").write_text(SUBMIT.format(queue=queue))
    profile = tmp_path / "profile"
    profile.mkdir()
    # what a cluster user writes instead of workflow/profiles/slurm (docs/pipeline.md)
    (profile / "config.yaml").write_text(yaml.safe_dump({
        "executor": "cluster-generic",
        "cluster-generic-submit-cmd": f"sh {tmp_path / 'submit.sh'} {{rule}} {{threads}} {{resources.mem_mb}} {{resources.runtime}}",
        "jobs": 4,
        "keep-going": True,
        "latency-wait": 10,
        "seconds-between-status-checks": 1,
        "default-resources": ["mem_mb=1000", "runtime=20"],
    }))
    targets = ["results/good/tracking.json", "results/good/segments.json", "results/bad/segments.json"]
    r = subprocess.run([sys.executable, "-m", "snakemake", "--snakefile", str(REPO / "Snakefile"), "--directory", str(wd),
                        "--workflow-profile", str(profile), *targets],
                       capture_output=True, text=True, env=dict(os.environ, PYTHONHASHSEED="0"), timeout=600)
    out = r.stdout + r.stderr
    # the bad dataset is skipped (recorded by its job on the "node", read by the main process), the run says so
    assert r.returncode == 3, out[-4000:]
    tail = r.stderr[r.stderr.rindex("2 skipped, the others processed"):].splitlines()
    bad = [x for x in tail if "dataset 'bad' skipped" in x]
    assert bad and "step 'segment' refused it" in bad[0] and victim.name in bad[0], out[-3000:]
    assert any("dataset 'typo' skipped" in x and "did you mean 'ultrasound'" in x for x in tail), tail
    assert (wd / "logs" / "bad" / "segment.skipped").is_file()
    assert not (wd / "results" / "bad" / "segments.json").exists()
    # every job went through the submit script, with the resources its rule declares, and ran
    # in a process of its own (the job script runs Snakemake on the one job)
    submitted = [line.split() for line in (queue / "queue.txt").read_text().splitlines()]
    assert sorted(s[1] for s in submitted) == ["segment", "segment", "track"], submitted
    for jid, rule, threads, mem_mb, runtime in submitted:
        assert (int(threads), int(mem_mb), int(runtime)) == _declared(rule), (rule, threads, mem_mb, runtime)
        script = (queue / f"{jid}.sh").read_text()
        assert "snakemake" in script and f"--allowed-rules {rule}" in script.replace("'", ""), script[-800:]
        assert (queue / f"{jid}.out").is_file()
    # the outputs and logs are on the shared folder: the good dataset's segmentation is the one the
    # library gives in this process, and every line of its log names the dataset
    seg = json.loads((wd / "results" / "good" / "segments.json").read_text())
    assert seg == json.loads(json.dumps(segment_dataset(load(wd / "data" / "good"))))
    track = json.loads((wd / "results" / "good" / "tracking.json").read_text())
    assert len(track["sequences"]["single_plane"]["frames"]) == len(frames)
    lines = (wd / "logs" / "good" / "segment.log").read_text().splitlines()
    assert lines and all("dataset=good" in x for x in lines if re.match(r"\d\d:\d\d:\d\d ", x)), lines[:5]
    shutil.rmtree(queue)
