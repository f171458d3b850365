"""Dataset discovery and classification (planecal.pipeline.datasets) and the checks a dry run
makes before any job (planecal.pipeline.preflight)."""

from __future__ import annotations

import copy
import functools
import shutil

import pytest
import yaml
from workflow_data import REPO, known_plane_dataset, plus_dataset, plus_file, shipped_config, validated

from planecal.errors import ConfigError, DatasetError
from planecal.pipeline.datasets import (
    CALIBRATION_FILES,
    GROUND_TRUTH_STUDY_FILES,
    STUDY_FILES,
    UNKNOWN_PLANE_FILES,
    TemporalOptions,
    discover,
    discover_temporal,
    processed,
)
from planecal.pipeline.preflight import check_plus_sources, temporal_problem


@functools.cache
def _base() -> dict:
    cfg = shipped_config()
    cfg.update(simulate=[], temporal=[])
    return validated(cfg)


def config(**changes) -> dict:
    """The validated shipped config without its simulated session and temporal calibration,
    with ``changes`` (list entries are completed by their options classes)."""
    return {**copy.deepcopy(_base()), **changes}


def test_a_drop_in_gets_its_calibration_and_report_not_the_study(tmp_path):
    known_plane_dataset(tmp_path / "data" / "mine")
    d = discover(config(), tmp_path)
    p = d.plans["mine"]
    assert (p.unknown_plane, p.study, p.ground_truth, p.simulated) == (False, "none", False, False)
    assert p.outputs() == [f"reports/mine/{f}" for f in CALIBRATION_FILES]
    assert not d.skipped


def test_the_study_is_asked_for_by_the_dataset_or_the_config(tmp_path):
    known_plane_dataset(tmp_path / "data" / "asks", study="trials")
    known_plane_dataset(tmp_path / "data" / "told")
    known_plane_dataset(tmp_path / "data" / "paper", study="paper")
    (tmp_path / "data" / "paper" / "ground_truth.yaml").write_text("format_version: 1\n")
    d = discover(config(study={"told": "trials", "paper": "none"}), tmp_path)
    assert d.plans["asks"].study == "trials" and not d.plans["asks"].paper
    assert d.plans["asks"].report_files == CALIBRATION_FILES + STUDY_FILES  # no ground truth: no limit, no budget
    assert d.plans["told"].study == "trials"  # the config's mapping
    assert d.plans["paper"].study == "none"  # ... overrides the dataset's own key
    d = discover(config(), tmp_path)
    assert d.plans["paper"].paper and d.plans["paper"].report_files == CALIBRATION_FILES + STUDY_FILES + GROUND_TRUTH_STUDY_FILES


def test_a_simulated_session_keeps_the_papers_study(tmp_path):
    """Not written yet (the acquire rule will): classified from its ``simulate`` entry."""
    d = discover(config(simulate=[{"name": "sim_a", "seed": 1}, {"name": "sim_b", "seed": 2, "study": "none"}]), tmp_path)
    a, b = d.plans["sim_a"], d.plans["sim_b"]
    assert (a.study, a.ground_truth, a.simulated, a.unknown_plane) == ("paper", True, True, False)
    assert "reports/sim_a/table1_pra_by_depth.csv" in a.outputs() and "reports/sim_a/error_budget.csv" in a.outputs()
    assert b.outputs() == [f"reports/sim_b/{f}" for f in CALIBRATION_FILES]


def test_the_default_configuration_is_the_papers_study_and_the_unknown_plane_branch():
    d = discover(validated(shipped_config()), REPO)
    assert d.plans["sim_default"].paper and d.plans["sim_default"].simulated
    assert d.unknown_plane == ["plus-single-wall"]
    assert d.plans["plus-single-wall"].outputs() == [f"reports/plus-single-wall/{f}" for f in UNKNOWN_PLANE_FILES]
    entries, skipped = discover_temporal(validated(shipped_config()), REPO)
    assert list(entries) == ["plus-water-tank"] and not skipped


def test_an_invalid_dataset_is_skipped_with_one_line_and_the_others_kept(tmp_path):
    known_plane_dataset(tmp_path / "data" / "good")
    bad = known_plane_dataset(tmp_path / "data" / "bad")
    (bad / "us" / "0003.png").unlink()
    known_plane_dataset(tmp_path / "data" / "bad name")
    known_plane_dataset(tmp_path / "data" / "good__variant")  # a session rendered for a study: no dataset
    d = discover(config(), tmp_path)
    assert list(d.plans) == ["good"]
    line = d.skipped["bad"]
    assert "\n" not in line and "bad/dataset.yaml" in line and "sequences.single_plane.frames[3].ultrasound" in line
    assert "file not found" in line
    assert "rename the folder" in d.skipped["bad name"]


def test_config_problems_are_refused(tmp_path):
    known_plane_dataset(tmp_path / "data" / "mine")
    with pytest.raises(ConfigError, match="datasets: 'nope' has no data/nope/dataset.yaml"):
        discover(config(datasets=["nope"]), tmp_path, where="config/config.yaml")
    with pytest.raises(ConfigError, match=r"config/config.yaml: study: unknown key 'mnie'; did you mean 'mine'\?"):
        discover(config(study={"mnie": "trials"}), tmp_path, where="config/config.yaml")
    with pytest.raises(ConfigError, match="config: error_budget.paper_tracking: file not found: 'nope.yaml'"):
        discover(config(error_budget={**_base()["error_budget"], "full": True, "paper_tracking": "nope.yaml"}), tmp_path)
    d = discover(config(exclude=["mine"]), tmp_path)
    assert not d.plans


def test_a_dataset_with_several_problems_is_one_skip_line_that_keeps_them_apart(tmp_path):
    root = known_plane_dataset(tmp_path / "data" / "two")
    doc = yaml.safe_load((root / "dataset.yaml").read_text())
    doc["ultrasund"] = doc.pop("ultrasound")  # misspelt: said once, not also as missing
    del doc["speed_of_sound_m_s"]  # missing, no misspelling of it
    (root / "dataset.yaml").write_text(yaml.safe_dump(doc))
    line = discover(config(), tmp_path).skipped["two"]
    assert "\n" not in line and line.count(" | ") == 1, line
    problems = line.split("invalid dataset: ", 1)[1].split(" | ")
    assert "did you mean 'ultrasound'" in problems[0] and "missing required field 'speed_of_sound_m_s'" in problems[1], problems
    assert "missing required field 'ultrasound'" not in line, line


def test_a_listed_simulated_session_without_its_overrides_file_is_skipped(tmp_path):
    d = discover(config(simulate=[{"name": "sim_x", "seed": 0, "config": "config/missing.yaml"}]), tmp_path, where="cfg.yaml")
    assert not d.plans and "cfg.yaml: simulate[0].config: file not found: 'config/missing.yaml'" in d.skipped["sim_x"]


# --------------------------------------------------------------------------- PLUS sources
def test_a_stored_or_composed_transform_passes(tmp_path):
    from planecal.dataset import load

    check_plus_sources(load(plus_dataset(tmp_path / "a", "ProbeToTracker")))
    check_plus_sources(load(plus_dataset(tmp_path / "b", "ProbeToReference")))  # inv(ReferenceToTracker) @ ProbeToTracker


def test_a_wrong_transform_name_is_named_with_the_files_transforms(tmp_path):
    from planecal.dataset import load

    with pytest.raises(DatasetError) as exc:
        check_plus_sources(load(plus_dataset(tmp_path / "c", "ProbeToRefrence")))
    msg = str(exc.value)
    assert "c/dataset.yaml: sequences.sweep.plus.transform: sweep.mha: no transform 'ProbeToRefrence'" in msg
    assert "(available: ProbeToTracker, ReferenceToTracker)" in msg
    with pytest.raises(DatasetError, match="drop the 'Transform' suffix"):
        check_plus_sources(load(plus_dataset(tmp_path / "d", "ProbeToTrackerTransform")))


def test_a_frame_index_beyond_the_recording_is_named(tmp_path):
    from planecal.dataset import load

    with pytest.raises(DatasetError, match=r"sequences.sweep.plus.frames: frame index 7 is out of range: sweep.mha has 5 frame"):
        check_plus_sources(load(plus_dataset(tmp_path / "e", "ProbeToTracker", frames=[0, 2, 7])))


def test_the_header_is_read_without_the_pixels(tmp_path):
    """A recording whose pixel block is cut short: the full reader refuses it, the check
    (header only) still reads its transforms."""
    from planecal.io.plus import read_sequence
    from planecal.io.plus_header import read_header, transform_names

    p = plus_file(tmp_path / "cut.mha")
    raw = p.read_bytes()
    p.write_bytes(raw[: len(raw) - 20])
    with pytest.raises(DatasetError):
        read_sequence(p)
    h = read_header(p)
    assert h.pixels is None and h.n_frames == 5 and transform_names(h.frames) == ["ProbeToTracker", "ReferenceToTracker"]


def _cuts(tmp_path):
    """PLUS files whose pixel block is not what the header announces, beside intact ones: the
    vendored recording cut in half and short by a byte, tiny MetaImage and NRRD files (zlib, gzip,
    raw) cut short or one byte too long. Yields (path, intact)."""
    import numpy as np

    from planecal.io.plus import write_sequence

    real = (REPO / "data" / "plus-single-wall" / "SingleWallCalibrationTest.mha").read_bytes()
    images = np.random.default_rng(0).integers(0, 255, (4, 8, 10), dtype=np.uint8)
    poses = {"ProbeToReference": np.tile(np.eye(4), (4, 1, 1))}
    files = {"real.mha": real}
    for name, compress in (("z.mha", True), ("raw.mha", False), ("g.seq.nrrd", True), ("raw.nrrd", False)):
        files[name] = write_sequence(tmp_path / f"src_{name}", images, poses, compress=compress).read_bytes()
    for name, raw in files.items():
        for tag, data in (("intact", raw), ("half", raw[: len(raw) // 2]), ("short", raw[:-1]), ("long", raw + b"\0")):
            if tag == "half" and name != "real.mha":
                continue  # a tiny file's half cuts its header: read_header refuses it
            path = tmp_path / f"{tag}_{name}"
            path.write_bytes(data)
            yield path, tag == "intact" or (tag == "long" and name in ("z.mha", "real.mha", "g.seq.nrrd"))


def test_a_file_cut_short_is_found_from_its_header_and_size(tmp_path):
    """The pre-run check of the pixel block (header and file size only) agrees with the full
    reader, which decodes every pixel: both pass the intact files, both refuse the cut ones
    (a compressed block followed by a stray byte passes both: the decoder stops at the
    stream's end)."""
    from planecal.io.plus import read_sequence
    from planecal.io.plus_header import read_header
    from planecal.pipeline.preflight import pixel_block_problem

    seen = 0
    for path, intact in _cuts(tmp_path):
        why = pixel_block_problem(path, read_header(path))
        try:
            read_sequence(path)
            decoded = True
        except DatasetError:
            decoded = False
        assert decoded == intact, (path.name, decoded)
        assert (why == "") == intact, (path.name, why)
        if not intact:
            assert str(path) in why and ("truncated" in why or "size mismatch" in why), why
        seen += 1
    assert seen == 16
    whole = (REPO / "data" / "plus-single-wall" / "SingleWallCalibrationTest.mha").read_bytes()
    why = pixel_block_problem(tmp_path / "half_real.mha", read_header(tmp_path / "half_real.mha"))
    assert f"truncated: CompressedDataSize = 208348 bytes but only {len(whole) // 2 - 35866} follow the header" in why


def test_a_dataset_with_a_truncated_recording_is_skipped_before_any_job(tmp_path):
    from planecal.dataset import load

    folder = tmp_path / "cut"
    shutil.copytree(REPO / "data" / "plus-single-wall", folder)
    mha = folder / "SingleWallCalibrationTest.mha"
    mha.write_bytes(mha.read_bytes()[:100000])
    with pytest.raises(DatasetError, match=r"dataset.yaml: sequences.floor_sweep.plus.file: .*SingleWallCalibrationTest.mha: "
                                           r"truncated: CompressedDataSize = 208348 bytes but only 64134 follow"):
        check_plus_sources(load(folder))


def test_the_vendored_recordings_pass_the_checks():
    from planecal.dataset import load

    check_plus_sources(load(REPO / "data" / "plus-single-wall"))
    entry = TemporalOptions.from_config(shipped_config()["temporal"][0])
    assert temporal_problem(entry, "temporal[0]", REPO) == ""


def test_a_temporal_entry_with_a_wrong_transform_or_file_is_skipped(tmp_path):
    src = REPO / "data" / "plus-water-tank"
    shutil.copytree(src, tmp_path / "data" / "plus-water-tank")
    entry = dict(shipped_config()["temporal"][0])
    cfg = config(temporal=[{**entry, "name": "ok"}, {**entry, "name": "typo", "transform": "ProbeToRefrence"},
                           {**entry, "name": "gone", "video": "data/nowhere.mha"}])
    entries, skipped = discover_temporal(cfg, tmp_path, where="config/config.yaml")
    assert list(entries) == ["ok"]
    assert "config/config.yaml: temporal[1].transform: WaterTankBottomTranslationTrackerBuffer-trimmed.igs.mha: no transform " \
           "'ProbeToRefrence'" in skipped["typo"] and "available: " in skipped["typo"]
    assert "temporal[2].video: file not found: 'data/nowhere.mha'" in skipped["gone"]


def test_processed_means_every_target_exists(tmp_path):
    (tmp_path / "reports" / "x").mkdir(parents=True)
    (tmp_path / "reports" / "x" / "a").write_text("")
    assert processed(["reports/x/a"], tmp_path) and not processed(["reports/x/a", "reports/x/b"], tmp_path)


def test_the_dataset_schema_documents_the_study_key():
    schema = yaml.safe_load((REPO / "src" / "planecal" / "schemas" / "dataset.schema.json").read_text())
    assert schema["properties"]["study"]["enum"] == ["none", "trials", "paper"]
    assert schema["properties"]["study"]["default"] == "none"
    assert "study:" in (REPO / "docs" / "dataset_format.md").read_text()


def test_the_docs_name_the_written_slicer_and_plus_files_as_written():
    """Every per-dataset PLUS and Slicer file name the docs give (a name, not the naming scheme's
    ``X_...`` or a ``*_...`` pattern) is one the pipeline writes: the docs had ``ImageToProbe.tfm`` for
    ``calibration_ImageToProbe.tfm``."""
    import re

    planned = set(CALIBRATION_FILES) | set(UNKNOWN_PLANE_FILES)
    for doc in sorted((REPO / "docs").glob("*.md")) + [REPO / "README.md"]:
        for name in re.findall(r"`([A-Za-z0-9_.]+\.tfm|calibration[A-Za-z0-9_.]*_plus\.xml)`", doc.read_text()):
            if not name.lower().startswith("x_"):  # the scheme's X_plus.xml, the CLI's x_ImageToProbe.tfm
                assert name in planned, f"{doc.name}: `{name}` is no file the pipeline writes ({sorted(planned)})"


def test_the_readmes_outputs_table_is_what_each_kind_of_dataset_gets():
    """The README's table of reports/<dataset>/ files against what the pipeline plans for each
    kind: the first five rows are every calibrated dataset's (known plane and plane unknown), and
    every file a known-plane or unknown-plane dataset gets is in the table (tests/test_pipeline.py
    checks that a run writes them)."""
    import fnmatch
    import re

    text = (REPO / "README.md").read_text()
    table = text[text.index("| file in `reports/<dataset>/` |"):].split("\n\n", 1)[0].splitlines()[2:]
    rows = []
    for line in table:
        names = re.findall(r"`([^`]+)`", line.split("|")[1])
        expanded = []
        for n in names:
            m = re.fullmatch(r"(.*)\{([^}]+)\}(.*)", n)
            expanded += [f"{m.group(1)}{e}{m.group(3)}" for e in m.group(2).split(",")] if m else [n]
        rows.append(expanded)
    assert "first five files" in text
    for files in rows[:5]:
        for f in files:
            assert f in CALIBRATION_FILES and f in UNKNOWN_PLANE_FILES, f
    listed = [f for files in rows for f in files]
    for f in set(CALIBRATION_FILES) | set(UNKNOWN_PLANE_FILES):
        assert any(fnmatch.fnmatch(f, pat) for pat in listed), f"{f} is not in the README's outputs table"
    planned = set(CALIBRATION_FILES) | set(UNKNOWN_PLANE_FILES) | set(STUDY_FILES) | set(GROUND_TRUTH_STUDY_FILES)
    for pat in listed:
        assert pat in ("lag.json", "lag.png") or any(fnmatch.fnmatch(f, pat) for f in planned), pat


# --------------------------------------------------------------------------- the run's summary
def test_a_dataset_refused_by_several_jobs_is_one_skipped_dataset_in_the_summary(tmp_path):
    import os
    import time

    from planecal.pipeline.skips import EXIT_SKIPPED, record, run_summary

    start = time.time() - 1
    why = "sweep.mha: compressed pixel data is corrupt"
    for k, rule in enumerate(("track", "segment")):  # both read the same broken file
        p = record(tmp_path / "logs" / "corrupt" / f"{rule}.log", "skipped",
                   f"dataset 'corrupt' skipped: step '{rule}' refused it: DatasetError: {why}")
        os.utime(p, (start + 1 + k, start + 1 + k))  # track first, as the run wrote them
    record(tmp_path / "logs" / "flat" / "calibrate_all.log", "skipped", "dataset 'flat' skipped: step 'calibrate_all' refused it: ...")
    old = record(tmp_path / "logs" / "earlier" / "track.log", "skipped", "dataset 'earlier' skipped: an earlier run's")
    os.utime(old, (start - 100, start - 100))
    lines, status = run_summary({"typo": "dataset 'typo' skipped: did you mean 'ultrasound'?"}, since=start,
                                failed_jobs=True, root=tmp_path)
    assert status == EXIT_SKIPPED
    assert lines[0].startswith("planecal: 3 skipped, the others processed"), lines
    body = lines[1:]
    assert len(body) == 3 and sum("'corrupt'" in x for x in body) == 1 and not any("earlier" in x for x in body), body
    corrupt = next(x for x in body if "'corrupt'" in x)
    assert "step 'track' refused it" in corrupt and why in corrupt and corrupt.endswith("(step(s) 'segment' refused it too)")
