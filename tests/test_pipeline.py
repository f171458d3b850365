"""End-to-end tests of the Snakemake workflow on a tiny configuration.

A working directory is set up in a temporary folder (its own config/ and data/); the
repository's Snakefile runs there with ``--directory``. The simulated session is tiny (few
frames), N in {8, 10} with 3 trials each. The workflow runs once per test session: every
test of this module is in one xdist group (``--dist loadgroup``), so one worker builds the
module's ``run`` fixture and runs them all; tests that change a working folder work on a copy.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from builders import REPO, plus_subset, snakemake, tiny_config, tracked_single_plane, undecodable_png, write_config

pytestmark = [pytest.mark.xdist_group("pipeline"), pytest.mark.slow]


def bad_datasets(data: Path, good: Path) -> dict:
    """Datasets that cannot be used, beside the good ones: the faults the pre-run checks find (a
    key typo, an unknown field, a wrong transform, a missing file, a speed given in km/s, an empty
    .mha, a .mha that is no image, a dataset.yaml that is no YAML, a .mha cut in half) and one only
    a job finds (an image whose pixel data do not decode). Returns ``{name: what its skip line says}``."""
    from workflow_data import plus_dataset

    def copy(name):
        shutil.copytree(good, data / name)
        return data / name, yaml.safe_load((data / name / "dataset.yaml").read_text())

    out = {}
    folder, doc = copy("unknown_field")
    doc["ultrasound"]["colour_depth"] = 8
    (folder / "dataset.yaml").write_text(yaml.safe_dump(doc))
    out["unknown_field"] = "unknown_field/dataset.yaml: invalid dataset: ultrasound: unknown field 'colour_depth'"
    folder, doc = copy("key_typo")
    doc["ultrasund"] = doc.pop("ultrasound")
    (folder / "dataset.yaml").write_text(yaml.safe_dump(doc))
    out["key_typo"] = "did you mean 'ultrasound'"
    plus_dataset(data / "wrong_transform", "ProbeToRefrence", transforms=("ProbeToTracker", "ReferenceToTracker"))
    out["wrong_transform"] = "no transform 'ProbeToRefrence'"
    folder, doc = copy("missing_file")
    (folder / doc["sequences"]["single_plane"]["frames"][3]["ultrasound"]).unlink()
    out["missing_file"] = "file not found: '" + doc["sequences"]["single_plane"]["frames"][3]["ultrasound"]
    folder, doc = copy("km_s")
    doc["speed_of_sound_m_s"]["scanner"] = 1.54
    (folder / "dataset.yaml").write_text(yaml.safe_dump(doc))
    out["km_s"] = "given in km/s?"
    plus_dataset(data / "empty_mha", "ProbeToReference").joinpath("sweep.mha").write_bytes(b"")
    out["empty_mha"] = "sweep.mha: empty file"
    plus_dataset(data / "not_an_image", "ProbeToReference").joinpath("sweep.mha").write_bytes(
        (good / doc["ultrasound"]["mask"]).read_bytes())  # a PNG named .mha
    out["not_an_image"] = "sweep.mha: header"
    (data / "not_yaml").mkdir()
    (data / "not_yaml" / "dataset.yaml").write_text("sequences: [unclosed\n  - {a: \n")
    out["not_yaml"] = "not_yaml/dataset.yaml"
    src = REPO / "data" / "plus-single-wall"
    (data / "truncated").mkdir()
    shutil.copy2(src / "dataset.yaml", data / "truncated" / "dataset.yaml")
    whole = (src / "SingleWallCalibrationTest.mha").read_bytes()
    (data / "truncated" / "SingleWallCalibrationTest.mha").write_bytes(whole[: len(whole) // 2])
    out["truncated"] = "truncated: CompressedDataSize = 208348 bytes but only 86241 follow the header"
    folder, doc = copy("undecodable")
    victim = folder / doc["sequences"]["single_plane"]["frames"][2]["ultrasound"]
    victim.write_bytes(undecodable_png(victim.read_bytes()))
    out["undecodable"] = f"step 'segment' refused it: DatasetError: {victim}"
    return out


@pytest.fixture(scope="module")
def built(tmp_path_factory, tiny_session):
    """One full run of the tiny configuration from an empty results folder, shared by the
    tests of this module: the simulated session ``sim_tiny`` (made by the ``acquire`` rule),
    ``dropped_in``, the suite's tiny session (another seed) as a tracker's single-plane
    recording, dropped into data/ beforehand (no validation, no ground truth), and
    ``plus_subset``, 34 frames of the real PLUS single-wall sweep on a plane of unknown pose
    (one frame without a line, one pose INVALID; not confident: a 6.7 mm jackknife spread):
    every kind of dataset the pipeline calibrates; and beside them the datasets of
    :func:`bad_datasets`, which are skipped.

    Returns ``(working folder, the completed snakemake process, {bad dataset: its skip line's text})``.
    """
    wd = tmp_path_factory.mktemp("pipeline")
    write_config(wd, tiny_config(wd))
    tracked_single_plane(tiny_session, wd / "data" / "dropped_in")
    plus_subset(wd / "data" / "plus_subset")
    bad = bad_datasets(wd / "data", wd / "data" / "dropped_in")
    r = snakemake(wd, check=False)
    if r.returncode not in (0, 3):
        raise AssertionError(f"snakemake failed ({r.returncode}):\n{r.stdout[-4000:]}\n{r.stderr[-6000:]}")
    return wd, r, bad


@pytest.fixture(scope="module")
def run(built):
    """(working folder, the run's log) of :func:`built`."""
    wd, r, _ = built
    return wd, r.stdout + r.stderr


def copy_of(wd: Path, dst: Path) -> Path:
    """A copy of a built working folder (times kept, so that Snakemake sees it up to date)."""
    shutil.copytree(wd, dst, symlinks=True)
    return dst


REPORT_FILES = [
    "table1_pra_by_depth.csv",
    "table1_pra_by_depth.md",
    "fig09_parameters.png",
    "fig11_pra_reprojection.png",
    "fig12_single_vs_multi_plane.png",
    "calibration.json",
    "calibration_plus.xml",
    "calibration_ImageToProbe.tfm",
    "trials.csv",
    "measurement_quality.md",
    "diagnostics.md",
    "uncertainty_coverage.md",
    "uncertainty_coverage.csv",
    "debug.rrd",
    "methods.csv",
    "fig_methods.png",
]
GT_REPORT_FILES = ["limit.csv", "fig_limit.png", "error_budget.csv", "fig_error_budget.png"]  # with ground truth only


def test_full_run_writes_every_output(run):
    wd, log = run
    assert "rule acquire:" in log and "rule trials:" in log
    for f in REPORT_FILES + GT_REPORT_FILES:
        p = wd / "reports" / "sim_tiny" / f
        assert p.is_file() and p.stat().st_size > 0, f
    import json

    cal = json.loads((wd / "reports" / "sim_tiny" / "calibration.json").read_text())
    for key in ("rotation", "translation", "scale", "matrix", "covariance", "rms_px", "inlier_frames", "threshold_px", "version"):
        assert key in cal, key
    assert np.asarray(cal["covariance"]).shape == (8, 8)
    M = np.asarray(cal["matrix"])
    from planecal import Calibration
    from planecal.io.plus_xml import read_plus_transform

    np.testing.assert_allclose(Calibration.from_dict(cal).matrix, M, atol=1e-12)
    xml = (wd / "reports" / "sim_tiny" / "calibration_plus.xml").read_text()
    np.testing.assert_allclose(read_plus_transform(xml), M, rtol=1e-8, atol=1e-8)


def test_all_frame_calibration_is_close_to_truth(run):
    """The fully automatic calibration of the tiny session, against its ground truth."""
    wd, _ = run
    import json

    from planecal import Calibration
    from planecal.dataset import load_ground_truth
    from planecal.evaluation import calibration_error

    cal = Calibration.from_dict(json.loads((wd / "reports" / "sim_tiny" / "calibration.json").read_text()))
    truth = Calibration.from_dict(load_ground_truth(wd / "data" / "sim_tiny")["calibration"])
    e = calibration_error(cal, truth)
    # 12 frames only: a loose bound that still catches a wrong solution or wrong inliers
    assert e.rotation_deg < 3.0 and e.translation_mm < 5.0 and np.abs(e.scale_pct).max() < 5.0, e


def test_second_run_has_nothing_to_do(run):
    """Only the dataset a job refused is tried again; everything else is up to date."""
    from workflow_data import dry_run_jobs

    wd, _ = run
    jobs = dry_run_jobs(wd)
    assert jobs.pop("all", None) is not None and jobs and all(names == {"undecodable"} for names in jobs.values()), jobs


def test_debug_recording_holds_the_expected_entities(run):
    wd, _ = run
    import rerun.chunk as rc

    reader = rc.RrdReader(str(wd / "reports" / "sim_tiny" / "debug.rrd"))
    assert reader.blueprints(), "no default blueprint"
    paths = set(reader.store().schema().entity_paths())
    expected = [
        "/world/camera",
        "/world/single_plane/marker",
        "/world/single_plane/marker/ultrasound",
        "/camera/single_plane/image",
        "/camera/single_plane/corners",
        "/ultrasound/single_plane/image",
        "/ultrasound/single_plane/candidates/inlier",
        "/ultrasound/single_plane/candidates/outlier",
        "/ultrasound/single_plane/reprojected_plane",
        "/ultrasound/validation/matched",
        "/world/validation/reconstructed",
        "/world/validation/wire_crossings",
        "/study/single_plane/pra_mm/median",
        "/calibration/single_plane/diagnostics",
        "/calibration/single_plane/verdict",
        "/ultrasound/single_plane/candidates/detected",
        "/residuals/single_plane/rms_px",
        "/world/single_plane/path",
        "/world/single_plane/marker/weak_direction/plus_1_sigma",
        "/world/single_plane/marker/weak_direction/minus_1_sigma",
    ]
    missing = [p for p in expected if p not in paths]
    assert not missing, f"missing {missing}; have {sorted(paths)[:60]}"


def _outline_sigma_mm(base, moved, size, n=9) -> float:
    """RMS over an n x n grid of the image of how far the image moved between two outlines
    (closed strips of its corners (0,0), (w-1,0), (w-1,h-1), (0,h-1) in the marker frame): the
    map is affine in the pixel, so three corners give it everywhere."""
    base, moved = np.asarray(base)[:4], np.asarray(moved)[:4]
    w, h = size
    d0, du, dv = moved[0] - base[0], (moved[1] - base[1]) - (moved[0] - base[0]), (moved[3] - base[3]) - (moved[0] - base[0])
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n)), -1).reshape(-1, 2)
    D = d0 + g[:, :1] * du + g[:, 1:] * dv
    return float(np.sqrt(np.mean(np.sum(D**2, axis=1))))


def _weak_outlines(cols, seq):
    base = cols[f"/world/{seq}/marker/scan_plane_outline"]["LineStrips3D:strips"][0][0]
    plus = cols[f"/world/{seq}/marker/weak_direction/plus_1_sigma"]["LineStrips3D:strips"][0][0]
    minus = cols[f"/world/{seq}/marker/weak_direction/minus_1_sigma"]["LineStrips3D:strips"][0][0]
    return base, plus, minus


def test_the_weak_direction_is_drawn_at_the_documented_sigma(run):
    """The +-1 sigma outlines of the known-plane recording move the image by the jackknife's worst
    direction, as the diagnostics (trust.observability's misfit_directions) state it."""
    import json

    from builders import rrd_columns

    from planecal.dataset import load

    wd, _ = run
    cols = rrd_columns(wd / "reports" / "sim_tiny" / "debug.rrd")
    doc = json.loads((wd / "results" / "sim_tiny" / "calibration_all.json").read_text())["sequences"]["single_plane"]
    stated = doc["diagnostics"]["observability"]["misfit_directions"][0]["std_mm"]
    size = load(wd / "data" / "sim_tiny").ultrasound.image_size
    base, plus, minus = _weak_outlines(cols, "single_plane")
    for moved in (plus, minus):
        assert _outline_sigma_mm(base, moved, size) == pytest.approx(stated, rel=0.02)
    text = cols["/world/single_plane/marker/weak_direction/what"]["TextDocument:text"][0]
    assert f"{stated:.3g} mm" in text


def test_an_unknown_plane_dataset_gets_its_diagnostics_and_recording(run):
    """plus_subset (a PLUS recording, plane unknown, not confident) gets diagnostics.md from the
    trust report's writer and a debug recording with what a user debugging it needs: every
    frame's image, its candidates, the predicted line and residual, the frames dropped and why
    (no candidate; an INVALID pose), the probe's path and the estimated plane in 3D, the weak
    direction at +-1 sigma, and the verdict's reasons beside what they concern. Checked against
    the calibration document, whose numbers come from the estimator (the residuals, the plane,
    the jackknife's worst direction), not from the recording's code."""
    import json

    from builders import rrd_columns

    from planecal.pipeline.datasets import UNKNOWN_PLANE_FILES

    wd, _ = run
    rep = wd / "reports" / "plus_subset"
    for f in UNKNOWN_PLANE_FILES:
        assert (rep / f).is_file() and (rep / f).stat().st_size > 0, f
    doc = json.loads((rep / "calibration.json").read_text())
    assert doc["diagnostics"]["confident"] is False and doc["warnings"]
    md = (rep / "diagnostics.md").read_text()
    assert md.index("## Verdict") < md.index("## sweep") and "**sweep: not confident**" in md
    assert "plane (estimated with the calibration" in md and "frames dropped: 2 of" in md
    assert all(w in md for w in doc["warnings"])

    cols = rrd_columns(rep / "debug.rrd")
    n = 34
    image = cols["/ultrasound/sweep/image"]
    assert sorted(image["frame"]) == list(range(n)) and set(image["EncodedImage:media_type"]) == {"image/jpeg"}
    for e in ("candidates/detected", "candidates/inlier", "candidates/outlier", "reprojected_plane"):
        assert len(cols[f"/ultrasound/sweep/{e}"]["frame"]) >= n - 1, e
    dropped: dict = {}
    for f, text in zip(cols["/ultrasound/sweep/dropped"]["frame"], cols["/ultrasound/sweep/dropped"]["TextLog:text"]):
        dropped.setdefault(f, []).append(text)
    assert "frame 1: no candidate line found" in dropped[1] and any("INVALID" in t for t in dropped[2]), dropped
    assert "INVALID" in cols["/world/sweep/path/dropped"]["TextLog:text"][0]
    # the residual of each inlier frame, from its echo points and the predicted line, is the refinement's
    res = dict(zip(cols["/residuals/sweep/rms_px"]["frame"], cols["/residuals/sweep/rms_px"]["Scalars:scalars"]))
    truth = {r["frame"]: r["rms_px"] for r in doc["frame_residuals"]}
    assert set(res) == set(truth)
    for f, v in truth.items():
        assert np.ravel(res[f])[0] == pytest.approx(v, rel=1e-3, abs=1e-4), f
    # the path, the marker poses of every tracked frame, and the plane estimated with the calibration
    assert len(cols["/world/sweep/path"]["LineStrips3D:strips"][0][0]) == n - 1
    plane = np.array(doc["plane"]["normal"] + [doc["plane"]["d_mm"]])
    quad = np.asarray(cols["/world/sweep/estimated_plane"]["Mesh3D:vertex_positions"][0])
    assert np.abs(quad @ plane[:3] + plane[3]).max() < 1e-3
    # the weak direction at the jackknife's worst-direction std of the document
    base, plus, minus = _weak_outlines(cols, "sweep")
    for moved in (plus, minus):
        assert _outline_sigma_mm(base, moved, (488, 356)) == pytest.approx(doc["uncertainty"]["worst_direction_std_mm"], rel=0.02)
    assert "/world/sweep/estimated_plane/plus_1_sigma" in cols
    # every reason beside its entity, and all of them in the verdict
    beside = {p: c["TextDocument:text"][0] for p, c in cols.items() if p.endswith("/reasons")}
    for w in doc["warnings"]:
        assert sum(w in t for t in beside.values()) == 1, w
        assert w in cols["/calibration/sweep/verdict"]["TextDocument:text"][0]
    poorly = next(w for w in doc["warnings"] if w.startswith("poorly determined"))
    assert poorly in beside["/world/sweep/marker/weak_direction/reasons"]


def test_a_bad_dataset_skips_only_itself(built):
    """Each of the faults of :func:`bad_datasets` skips its own dataset, found before any job or
    by the job that refused it, while the good datasets run to the end and get their reports; the
    run's summary lists each skipped dataset with its reason and the run exits with status 3;
    every line of a dataset's logs names it."""
    from planecal.pipeline.datasets import CALIBRATION_FILES, UNKNOWN_PLANE_FILES
    from planecal.pipeline.skips import EXIT_SKIPPED

    wd, r, bad = built
    assert r.returncode == EXIT_SKIPPED
    tail = r.stderr[r.stderr.rindex("skipped, the others processed"):]
    summary = [x for x in tail.splitlines() if x.startswith("planecal:   ")]
    assert len(summary) == len(bad), summary
    for name, text in bad.items():
        line = next((x for x in summary if f"'{name}' skipped" in x), None)
        assert line is not None and text in line, (name, text, line)
    for name, files in (("dropped_in", CALIBRATION_FILES), ("plus_subset", UNKNOWN_PLANE_FILES), ("sim_tiny", REPORT_FILES)):
        for f in files:
            assert (wd / "reports" / name / f).is_file(), (name, f)
    assert not (wd / "results" / "undecodable" / "segments.json").exists()
    assert not any((wd / "logs" / name).exists() for name in bad if name != "undecodable")
    for log in (wd / "logs").glob("*/*.log"):
        stamped = [x for x in log.read_text().splitlines() if x[:2].isdigit() and x[2:3] == ":"]
        assert stamped and all(f"dataset={log.parent.name}" in x for x in stamped), log


DETERMINISTIC = [  # outputs of the forced rules below, compared byte for byte
    "results/sim_tiny/segments.json",
    "results/sim_tiny/measurements.json",
    "results/sim_tiny/calibration_all.json",
    "results/sim_tiny/trials/N8.csv",
    "results/sim_tiny/trials/N10.csv",
    "results/sim_tiny/pra_points.csv",
    "reports/sim_tiny/calibration.json",
    "reports/sim_tiny/trials.csv",
]


def test_rerun_is_deterministic(run, tmp_path):
    """The rules that draw random numbers or split work over processes (segmentation,
    RANSAC of the all-frame calibration and of every trial) and those that evaluate their
    results into the trial table, forced to run again in another working folder on the built
    results and with another hash seed (a user's runs each get their own), write the same bytes.
    (Table 1 and the figures are drawn from that table.)"""
    wd, _ = run
    wd2 = copy_of(wd, tmp_path / "again")
    for folder in (wd2 / "data").iterdir():  # the session alone: no dataset skipped (the run would exit 3)
        if folder.is_dir() and folder.name != "sim_tiny":
            shutil.rmtree(folder)
    before = {f: (wd / f).read_bytes() for f in DETERMINISTIC}
    forced = ("segment", "measurements", "calibrate_all", "trials", "evaluate")
    r = snakemake(wd2, "reports/sim_tiny/trials.csv", "--forcerun", *forced, hash_seed="123")
    log = r.stdout + r.stderr
    for rule in forced:
        assert f"rule {rule}:" in log, f"{rule} did not run again:\n{log[-3000:]}"
    for f in DETERMINISTIC:
        assert (wd2 / f).stat().st_mtime > (wd / f).stat().st_mtime, f"{f} was not rewritten"
        assert (wd2 / f).read_bytes() == before[f], f


def test_dropped_in_dataset_is_processed(run, tiny_session):
    """A dataset dropped in beside the session (a tracker's poses, single plane, no validation,
    no ground truth, no ``study`` key) is found and gets its calibration and report, not the
    trial study, and its calibration is close to the truth of the session it was made from."""
    from planecal import Calibration
    from planecal.dataset import load_ground_truth
    from planecal.evaluation import calibration_error
    from planecal.pipeline.datasets import CALIBRATION_FILES, GROUND_TRUTH_STUDY_FILES, STUDY_FILES

    wd, log = run
    assert "dataset=dropped_in" in log
    for f in CALIBRATION_FILES:
        assert (wd / "reports" / "dropped_in" / f).is_file(), f
    for f in STUDY_FILES + GROUND_TRUTH_STUDY_FILES:  # no study asked for: no trials, no Table 1
        assert not (wd / "reports" / "dropped_in" / f).exists(), f
    assert not (wd / "results" / "dropped_in" / "trials").exists()
    import json

    from planecal.dataset.truth import truth_for_speed

    doc = json.loads((wd / "reports" / "dropped_in" / "calibration.json").read_text())
    cal = Calibration.from_dict(doc)  # the estimate, for the speed it records (the scanner's own)
    truth = truth_for_speed(load_ground_truth(tiny_session), doc["imaging_model"]["estimated_for_speed_m_s"])
    e = calibration_error(cal, truth)
    # 6 frames with their true poses: the echoes' detection and the 8-DOF model's fit are the
    # error left (measured: 0.24 deg, 0.73 mm, 0.45 %); a wrong solution or wrong inliers are
    # degrees and millimetres off
    assert e.rotation_deg < 1.0 and e.translation_mm < 2.0 and np.abs(e.scale_pct).max() < 2.0, e
    assert json.loads((wd / "results" / "dropped_in" / "tracking.json").read_text())["tracking"] == "tracker"


def test_invalid_config_is_refused(run, tmp_path):
    wd, _ = run
    wd4 = tmp_path / "badcfg"
    shutil.copytree(wd / "config", wd4 / "config")
    cfg = yaml.safe_load((wd4 / "config" / "config.yaml").read_text())
    cfg["trials"]["count"] = 0
    write_config(wd4, cfg)
    r = snakemake(wd4, "-n", check=False)
    assert r.returncode != 0
    assert "count" in (r.stdout + r.stderr)


def test_failing_job_names_dataset_frame_and_step_and_leaves_nothing(run, tmp_path):
    wd, _ = run
    wd5 = tmp_path / "corrupt"
    shutil.copytree(wd / "config", wd5 / "config")
    ds = wd5 / "data" / "corrupt_ds"
    shutil.copytree(wd / "data" / "sim_tiny", ds)
    cfg = yaml.safe_load((wd5 / "config" / "config.yaml").read_text())
    cfg["simulate"] = []
    write_config(wd5, cfg)
    frames = yaml.safe_load((ds / "dataset.yaml").read_text())["sequences"]["single_plane"]["frames"]
    victim = ds / frames[2]["ultrasound"]
    # Header and chunk checksums right, pixel data not a zlib stream: the loader's header check
    # passes it (a file it sees as broken is dropped as a bad frame), the decoder does not.
    victim.write_bytes(undecodable_png(victim.read_bytes()))
    r = snakemake(wd5, "results/corrupt_ds/segments.json", check=False)
    assert r.returncode != 0
    msg = r.stdout + r.stderr
    log = (wd5 / "logs" / "corrupt_ds" / "segment.log").read_text()
    assert "segment" in msg and "corrupt_ds" in msg
    assert victim.name in log and f"frame {frames[2]['id']}" in log
    assert not (wd5 / "results" / "corrupt_ds" / "segments.json").exists()


def test_measurement_quality_against_ground_truth(run):
    """The measurement stages of the run, against the simulation's truth.

    Bounds: corner noise of ~0.06 px on a board 8-10 squares wide at 600-900 mm gives pose
    errors of a few hundredths of a degree and a few tenths of a mm, mostly along the line
    of sight (intrinsics error); the target for line candidates is a candidate within
    2 px RMS of the true echo in >= 95 % of the frames where the plane is visible; wire blobs
    are found to a fraction of a pixel and must never be assigned to the wrong wire.
    """
    wd, _ = run
    import json

    from planecal.dataset import load_ground_truth
    from planecal.evaluation.quality import measurement_quality
    from planecal.tracking import TrackingResult

    res = wd / "results" / "sim_tiny"
    q = measurement_quality(
        TrackingResult.load(res / "tracking.json"),
        json.loads((res / "segments.json").read_text()),
        json.loads((res / "wires.json").read_text()),
        json.loads((res / "calibration_all.json").read_text()),
        load_ground_truth(wd / "data" / "sim_tiny"),
        json.loads((res / "measurements.json").read_text()),
    )
    for name in ("single_plane", "multi_plane"):
        t = q["tracking"][name]
        assert t["pose_rotation_deg"]["median"] < 0.1 and t["pose_rotation_deg"]["p95"] < 0.3, t
        assert t["pose_translation_mm"]["median"] < 0.5 and t["pose_translation_mm"]["p95"] < 1.0, t
    s = q["segmentation"]["single_plane"]
    assert s["recall"] >= 0.95, s
    assert s["wrong_candidates_per_frame"] < 4, s
    # the physics prior ran and demoted no true echo (its counts are in the report)
    assert s["prior"]["applied"] and s["prior"]["demoted_on_true_echo"] == 0, s
    w = q["wires"]
    assert w["wrong_assignments"] == 0, w
    assert w["recall"] >= 0.9 and w["centre_error_px"]["median"] < 0.5 and w["centre_error_px"]["p95"] < 1.0, w
    md = (wd / "reports" / "sim_tiny" / "measurement_quality.md").read_text()
    assert "candidate within 2 px of the true echo" in md
    assert "Physics prior" in md and "on the true echo" in md


def test_trust_report_and_per_trial_uncertainty(run):
    """Every ok trial records its jackknife uncertainty; the coverage table is computed from
    them against the simulated ground truth; the diagnostics report names its checks."""
    import csv

    wd, _ = run
    rows = list(csv.DictReader(open(wd / "reports/sim_tiny/trials.csv")))
    ok = [r for r in rows if r["status"] == "ok"]
    assert ok and all(r["unc_cov_local"].strip() and float(r["unc_point_p95_mm"]) > 0 for r in ok)
    for r in rows:
        if r["status"] == "skipped" and r["trial"] != "":
            assert r["reason"].startswith("degenerate draw:")
        if r["status"] == "refused":
            assert r["reason"].startswith("refused: ")
    cov = list(csv.DictReader(open(wd / "reports/sim_tiny/uncertainty_coverage.csv")))
    assert {int(r["n_frames"]) for r in cov} >= {8, 10}
    for r in cov:
        if r["point_coverage_2sigma"]:
            assert 0.0 <= float(r["point_coverage_2sigma"]) <= 1.0
    md = (wd / "reports/sim_tiny/diagnostics.md").read_text()
    assert "section 4.3" in md and "goodness of fit" in md and "confident" in md
    doc = __import__("json").loads((wd / "reports/sim_tiny/calibration.json").read_text())
    assert {"observability", "section_4_3", "goodness_of_fit", "confident"} <= set(doc["diagnostics"])
    assert doc["uncertainty"]["point_error_mm"]["p95"] > 0
    # the all-frame calibration carries the checks of the declared numbers (from tracking.json),
    # and the page opens with the verdict
    assert doc["sensitivity"]["numbers"] and "consistent" in doc["diagnostics"]
    assert "consistency" in doc["diagnostics"]
    assert md.index("## Verdict") < md.index("## single_plane")
