"""The scan lines' firing times through ``planecal calibrate``: simulated freehand sweeps
(``planecal.simulate.streams``, 85 ms sweep right to left, 92 frames of 320 x 240 px) against
their true calibration.

A moving sweep (rocking with a 4 s period) and the same poses 25 times slower (each frame
sees the same pose; only the motion during a sweep differs). The lag document is built from
the simulation's truth (the lag, the sweep and its direction) on the central scan line that
``planecal temporal`` finds from the frames, as its ``lag.json`` holds it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from planecal.cli import main

# two simulated sweeps and seven calibrations; the calibrations of `moving` segment the same frames
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("line_timing_cli"), pytest.mark.usefixtures("memoised_segmentation")]

SCANNER = {"n_beams": 128, "sample_mm": 0.2, "image_size": [320, 240], "display_spacing_mm": 0.6}
MOVING = {"motion": "freehand", "duration_s": 8.0, "freehand_period_s": 4.0}
SLOW = {"motion": "freehand", "duration_s": 200.0, "freehand_period_s": 100.0, "video_hz": 0.46,
        "tracker_hz": 1.84, "margin_s": 40.0}  # the same poses at the frames, 25 x slower
DATASET = """format_version: 1
name: {name}
tracking: tracker
ultrasound: {{image_size: [320, 240], nominal_spacing_mm: [0.6, 0.6], depth_mm: 130}}
speed_of_sound_m_s: {{scanner: 1540, calibration_medium: 1482}}
phantoms:
  floor:
    pose: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    planes: [[0.0, 0.0, 1.0, {d}]]
sequences:
  sweep:
    phantom: floor
    plus: {{file: video.igs.mha, tracker: tracker.igs.mha, transform: ProbeToReference, {timing}}}
"""


def _simulate(folder, streams):
    from planecal.simulate.streams import simulate_streams

    simulate_streams(folder, seed=0, config={"scanner": SCANNER, "streams": streams})
    return folder


def _lag_document(folder, path, *, detected=True):
    """lag.json as planecal temporal writes it, with the simulation's true lag and sweep."""
    from planecal.io.plus import read_sequence
    from planecal.temporal.scanline import central_scan_line

    truth = yaml.safe_load((folder / "streams_truth.yaml").read_text())
    sl = central_scan_line(images=read_sequence(folder / "video.igs.mha").images)
    k = truth["line_sweep_s"] / sl.extent * (1.0 if truth["first_line"] == "left" else -1.0)
    path.write_text(json.dumps({
        "format_version": 1, "tracker_lag_s": truth["tracker_lag_s"], "scan_line": sl.to_dict(),
        "scan_line_timing": {"detected": detected, "sweep_s": truth["line_sweep_s"], "first_line": truth["first_line"],
                             "seconds_per_lateral": k}}))
    return path


def _dataset(folder, name, timing, *, unknown_plane=False):
    truth = yaml.safe_load((folder / "streams_truth.yaml").read_text())
    text = DATASET.format(name=name, d=truth["plane_reference"][3], timing=timing)
    if unknown_plane:
        text = text.split("phantoms:")[0] + "phantoms:\n  floor: {pose: unknown}\nsequences:" + text.split("sequences:")[1]
    (folder / "dataset.yaml").write_text(text)
    return folder


def _combined(folder):
    """One PLUS recording of the frames with the tracker's poses at the frames' stamps, paired
    without the lag (as PLUS records when its device set has no time offset)."""
    from planecal.io.plus import read_sequence, write_sequence
    from planecal.tracking.interpolate import interpolate_poses

    v, t = read_sequence(folder / "video.igs.mha"), read_sequence(folder / "tracker.igs.mha")
    T, ok, _ = interpolate_poses(t.timestamps, t.transforms["ProbeToReference"], v.timestamps)
    assert ok.all()
    out = folder / "combined.mha"
    write_sequence(out, v.images, timestamps=v.timestamps, transforms={"ProbeToReference": T})
    return out


def _error_mm(folder, doc):
    """RMS over the image of the mapped points' distance to the true calibration's, mm: the
    document's calibration for the medium the sweep was simulated in (water, 1482 m/s) against
    the truth in that medium."""
    M = np.array(yaml.safe_load((folder / "streams_truth.yaml").read_text())["calibration"]["matrix"])
    doc = doc["media"]["calibration_medium"]
    assert doc["speed_m_s"] == 1482.0
    g = np.stack(np.meshgrid(np.linspace(0, 319, 9), np.linspace(0, 239, 7)), -1).reshape(-1, 2)
    G = np.c_[g, np.zeros(len(g)), np.ones(len(g))]
    d = (G @ (np.array(doc["matrix"]) - M).T)[:, :3]
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def _calibrate(args, out):
    status = main(["calibrate", *[str(a) for a in args], "--out", str(out), "--accept-inconsistent"])
    return status, json.loads(out.read_text())


def _motion_warnings(doc):
    return [w for w in doc["warnings"] if "during their sweep" in w]


@pytest.fixture(scope="module")
def moving(tmp_path_factory):
    return _simulate(tmp_path_factory.mktemp("timing") / "moving", MOVING)


@pytest.fixture(scope="module")
def slow(tmp_path_factory):
    return _simulate(tmp_path_factory.mktemp("timing") / "slow", SLOW)


def test_dataset_with_a_lag_document_models_the_firing_times(moving, tmp_path):
    """Measured: 2.87 mm uncorrected (the tracker lag applied), 0.28 mm with plus.lag_document."""
    _dataset(moving, "moving", "tracker_lag_s: -0.065")
    _, plain = _calibrate([moving], tmp_path / "plain.json")
    _lag_document(moving, moving / "lag.json")
    _dataset(moving, "moving", "lag_document: lag.json")
    _, fixed = _calibrate([moving], tmp_path / "fixed.json")
    e_plain, e_fixed = _error_mm(moving, plain), _error_mm(moving, fixed)
    assert e_plain > 1.5 and e_fixed < 0.5 and e_fixed < 0.2 * e_plain, (e_plain, e_fixed)
    lt = fixed["line_timing"]
    assert lt["correction"] == "applied" and lt["lag_document"] == "lag.json"
    assert lt["tracker_lag_s"] == pytest.approx(-0.065) and lt["tracker_lag_source"] == "lag document"
    assert lt["first_line"] == "right" and lt["sweep_s"] == pytest.approx(0.085) and len(lt["passes"]) == 3
    assert lt["frames_over_tolerance"] > 0.8 * lt["frames"]
    assert not _motion_warnings(fixed)
    # uncorrected: the warning, with the cause and the remedy, and the calibration is not confident
    w = _motion_warnings(plain)
    assert len(w) == 1 and "planecal temporal" in w[0] and "lag.json" in w[0], plain["warnings"]
    assert plain["diagnostics"]["confident"] is False and w[0] in plain["diagnostics"]["reasons"]
    um = plain["line_timing"]["unmodelled_motion"]
    assert um["judgement"] == "warning" and um["bias_bound_mm"] > um["uncertainty_mm"]


def test_no_warning_when_the_frames_are_slow(slow, tmp_path):
    """The same poses 25 x slower: no frame moves 0.2 mm during a worst-case 100 ms sweep."""
    _dataset(slow, "slow", "tracker_lag_s: -0.065")
    _, doc = _calibrate([slow], tmp_path / "slow.json")
    assert not _motion_warnings(doc), doc["warnings"]
    um = doc["line_timing"]["unmodelled_motion"]
    assert um["frames_over_tolerance"] == 0 and um["frames"] > 80 and um["worst_case_sweep_s"] == pytest.approx(0.1)
    assert _error_mm(slow, doc) < 0.4


def test_plus_recording_with_lag(moving, tmp_path):
    """planecal calibrate RECORDING.mha --lag: the lag and the firing times (measured 0.78 mm);
    a lag document without a detected sweep: the lag only, said so, and the warning (4.7 mm)."""
    rec = _combined(moving)
    _, fixed = _calibrate([rec, "--lag", _lag_document(moving, tmp_path / "lag.json")], tmp_path / "fixed.json")
    _, lag_only = _calibrate([rec, "--lag", _lag_document(moving, tmp_path / "nodet.json", detected=False)],
                             tmp_path / "lag_only.json")
    e_fixed, e_lag = _error_mm(moving, fixed), _error_mm(moving, lag_only)
    assert e_fixed < 1.2 and e_lag > 3 * e_fixed, (e_fixed, e_lag)
    assert fixed["line_timing"]["correction"] == "applied" and not _motion_warnings(fixed)
    lt = lag_only["line_timing"]
    assert lt["correction"] == "not applied" and "the tracker lag only" in lt["correction_note"]
    assert lt["tracker_lag_s"] == pytest.approx(-0.065)
    w = _motion_warnings(lag_only)
    assert len(w) == 1 and "nodet.json has no detected sweep" in w[0]


def test_unknown_plane_dataset_with_a_lag_document(moving, tmp_path):
    """A dataset whose plane's pose is unknown (the pipeline's unknown-plane path) with
    plus.lag_document: corrected as the PLUS recording is."""
    _lag_document(moving, moving / "lag.json")
    _dataset(moving, "moving_up", "lag_document: lag.json", unknown_plane=True)
    _, doc = _calibrate([moving], tmp_path / "up.json")
    assert doc["kind"] == "unknown_plane" and doc["line_timing"]["correction"] == "applied"
    assert doc["line_timing"]["tracker_lag_source"] == "lag document"
    assert _error_mm(moving, doc) < 1.2 and not _motion_warnings(doc)


@pytest.mark.parametrize("doc, field", [
    (None, "no such file"),
    ({"correlation": 0.99}, "missing field 'tracker_lag_s'"),
    ({"tracker_lag_s": "fast"}, "tracker_lag_s = 'fast'"),
    ({"tracker_lag_s": -0.06, "scan_line_timing": {"detected": True, "seconds_per_lateral": -1e-4}},
     "missing field 'scan_line.kind'"),
])
def test_a_bad_lag_document_is_refused(moving, tmp_path, capsys, doc, field):
    path = tmp_path / "lag.json"
    if doc is not None:
        path.write_text(json.dumps(doc))
    status = main(["calibrate", str(moving / "video.igs.mha"), "--lag", str(path), "--out", str(tmp_path / "c.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and not (tmp_path / "c.json").exists()
    assert str(path) in err[-1] and field in err[-1], err


def test_a_bad_lag_document_in_a_dataset_is_refused(moving, tmp_path, capsys):
    import shutil

    folder = tmp_path / "bad"
    folder.mkdir()
    for f in ("video.igs.mha", "tracker.igs.mha", "streams_truth.yaml"):
        shutil.copy(moving / f, folder / f)
    (folder / "lag.json").write_text(json.dumps({"tracker_lag_s": -0.06, "scan_line_timing": {"detected": "yes"}}))
    _dataset(folder, "bad", "lag_document: lag.json")
    status = main(["calibrate", str(folder), "--out", str(tmp_path / "c.json")])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert status == 2 and not (tmp_path / "c.json").exists()
    assert "plus.lag_document" in err and str(folder / "lag.json") in err and "scan_line_timing.detected" in err, err
    # the pipeline's check before any job says the same
    from planecal.dataset import load
    from planecal.errors import DatasetError
    from planecal.pipeline.preflight import check_plus_sources

    with pytest.raises(DatasetError, match=r"sequences\.sweep\.plus\.lag_document: .*scan_line_timing\.detected"):
        check_plus_sources(load(folder))


def test_lag_in_poses_needs_a_lag(moving, tmp_path, capsys):
    status = main(["calibrate", str(moving / "video.igs.mha"), "--lag-in-poses", "--out", str(tmp_path / "c.json")])
    assert status == 2 and "--lag-in-poses needs --lag" in capsys.readouterr().err
