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
from builders import snakemake, tiny_config, write_config

pytestmark = [pytest.mark.xdist_group("pipeline"), pytest.mark.slow]


def tracked_single_plane(src: Path, dst: Path) -> None:
    """A drop-in variant of a simulated session, as a user with a tracker and only a plane
    phantom has it: ``tracking: tracker``, the single-plane sequence's ultrasound images with
    their marker poses (the simulation's true ones, in the camera's frame as the tracker's
    reference) and the floor's pose; no camera images, no validation, no ground truth."""
    d = yaml.safe_load((src / "dataset.yaml").read_text())
    gt = yaml.safe_load((src / "ground_truth.yaml").read_text())
    poses = {f["id"]: f["camera_from_marker"] for f in gt["sequences"]["single_plane"]["frames"]}
    frames = [{"id": f["id"], "ultrasound": f["ultrasound"], "pose": poses[f["id"]]} for f in d["sequences"]["single_plane"]["frames"]]
    doc = {
        "format_version": 1, "name": dst.name, "tracking": "tracker", "ultrasound": d["ultrasound"],
        "speed_of_sound_m_s": {k: d["speed_of_sound_m_s"][k] for k in ("scanner", "calibration_medium")},
        "phantoms": {"floor": {"pose": gt["phantoms"]["floor"]["camera_from_phantom"], "planes": d["phantoms"]["floor"]["planes"]}},
        "sequences": {"single_plane": {"phantom": "floor", "frames": frames}},
    }
    for rel in [d["ultrasound"]["mask"]] + [f["ultrasound"] for f in frames]:
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src / rel, dst / rel)
    (dst / "dataset.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))


@pytest.fixture(scope="module")
def run(tmp_path_factory, tiny_session):
    """One full run of the tiny configuration from an empty results folder, shared by the
    tests of this module: the simulated session ``sim_tiny`` (made by the ``acquire`` rule)
    and ``dropped_in``, the suite's tiny session (another seed) as a tracker's single-plane
    recording, dropped into data/ beforehand (no validation, no ground truth).

    Returns (working folder, the run's log).
    """
    wd = tmp_path_factory.mktemp("pipeline")
    write_config(wd, tiny_config(wd))
    tracked_single_plane(tiny_session, wd / "data" / "dropped_in")
    r = snakemake(wd)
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
    wd, _ = run
    r = snakemake(wd, "-n")
    assert "Nothing to be done" in (r.stdout + r.stderr)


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
    ]
    missing = [p for p in expected if p not in paths]
    assert not missing, f"missing {missing}; have {sorted(paths)[:60]}"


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
    results, write the same bytes. (Table 1 and the figures are drawn from that table.)"""
    wd, _ = run
    wd2 = copy_of(wd, tmp_path / "again")
    before = {f: (wd / f).read_bytes() for f in DETERMINISTIC}
    forced = ("segment", "measurements", "calibrate_all", "trials", "evaluate")
    r = snakemake(wd2, "reports/sim_tiny/trials.csv", "--forcerun", *forced)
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

    cal = Calibration.from_dict(json.loads((wd / "reports" / "dropped_in" / "calibration.json").read_text()))
    truth = Calibration.from_dict(load_ground_truth(tiny_session)["calibration"])
    e = calibration_error(cal, truth)
    # 6 frames with their true poses: the echoes' detection and the 8-DOF model's fit are the
    # error left (measured: 0.24 deg, 0.73 mm, 0.45 %); a wrong solution or wrong inliers are
    # degrees and millimetres off
    assert e.rotation_deg < 1.0 and e.translation_mm < 2.0 and np.abs(e.scale_pct).max() < 2.0, e
    assert json.loads((wd / "results" / "dropped_in" / "tracking.json").read_text())["tracking"] == "tracker"


def test_invalid_dataset_is_skipped_before_any_job(run, tmp_path):
    """An invalid dataset is reported in one line (its file and field) and skipped; the
    simulated session still runs."""
    wd, _ = run
    wd3 = tmp_path / "bad"
    shutil.copytree(wd / "config", wd3 / "config")
    bad = wd3 / "data" / "broken"
    shutil.copytree(wd / "data" / "sim_tiny", bad)
    text = (bad / "dataset.yaml").read_text()
    (bad / "dataset.yaml").write_text(text.replace("ultrasound:\n", "ultrasound:\n  colour_depth: 8\n", 1))
    r = snakemake(wd3, "-n")
    line = next(x for x in r.stderr.splitlines() if "broken" in x)
    assert "skipped" in line and "dataset.yaml" in line and "colour_depth" in line
    assert "dataset=broken" not in r.stdout and "dataset=sim_tiny" in r.stdout
    assert not (wd3 / "results").exists()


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


def _undecodable_png(png: bytes) -> bytes:
    import struct
    import zlib

    out, pos = [png[:8]], 8
    while pos < len(png):
        (n,) = struct.unpack(">I", png[pos : pos + 4])
        kind, body = png[pos + 4 : pos + 8], png[pos + 8 : pos + 8 + n]
        if kind == b"IDAT":
            body = bytes(len(body))
        out.append(struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body)))
        pos += 12 + n
    return b"".join(out)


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
    victim.write_bytes(_undecodable_png(victim.read_bytes()))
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
