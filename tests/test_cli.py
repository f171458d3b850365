"""The `planecal` command line: calibrate one dataset; errors are reported, not raised."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import calibration_options

from planecal.cli import main

# the command and the library's routes to the same data segment the same frames
pytestmark = pytest.mark.usefixtures("memoised_segmentation", "memoised_board_detection")


def test_calibrate_command_writes_calibration(tiny_session, tmp_path, capsys):
    ds = tmp_path / "ds"
    shutil.copytree(tiny_session, ds)
    assert main(["calibrate", str(ds), "--out", str(tmp_path / "cal.json")]) == 0
    printed = capsys.readouterr().out
    assert "rotation vector (deg)" in printed and "±" in printed
    d = json.loads((tmp_path / "cal.json").read_text())
    for key in ("rotation", "translation", "scale", "matrix", "covariance", "rms_px", "inlier_frames", "threshold_px", "version"):
        assert key in d
    # the command is the library's procedure: the same result through the API
    from planecal.dataset import load
    from planecal.estimation.procedure import calibrate_sequence
    from planecal.measurements import dataset_measurements
    from planecal.segmentation.driver import segment_dataset
    from planecal.tracking import track_dataset

    dset = load(ds)
    meas = dataset_measurements(dset, track_dataset(dset), segment_dataset(dset)["sequences"])
    ref = calibrate_sequence(meas["single_plane"], options=calibration_options(seed=0))
    np.testing.assert_allclose(d["matrix"], ref.calibration.matrix, rtol=1e-12, atol=1e-12)
    assert d["inlier_frames"] == ref.inlier_frames
    xml = (tmp_path / "cal_plus.xml").read_text()
    assert 'From="Image" To="Probe"' in xml
    assert np.asarray(d["covariance"]).shape == (8, 8)
    # the validation frames are in the verdict, and the summary says what the accuracy rests on
    val = d["diagnostics"]["validation"]
    assert val["made"] and val["n_frames"] == 3 and "validation (wire phantom): PRA" in printed
    assert "what the accuracy rests on" in printed and "markers.floor.square_mm 12" in printed
    assert {r["number"] for r in d["diagnostics"]["accuracy_basis"]["numbers"]} >= {"markers.floor.square_mm",
                                                                                  "markers.probe.square_mm"}


def test_calibrate_command_reports_bad_input(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert "planecal calibrate: error" in err and "nope" in err


def test_calibrate_command_routes_an_unknown_plane_folder(tmp_path, capsys):
    """A dataset folder whose phantom has 'pose: unknown' gets the unknown-plane calibration
    (it went to the known-plane path and failed with "ransac: 0 usable measurements")."""
    from pathlib import Path

    from planecal.dataset import load
    from planecal.io.plus import read_sequence
    from planecal.unknown_plane import calibrate_unknown_plane
    from planecal.unknown_plane.plus_recording import frames_from_plus

    folder = Path(__file__).resolve().parents[1] / "data" / "plus-single-wall"
    assert main(["calibrate", str(folder), "--out", str(tmp_path / "cal.json")]) == 0
    printed = capsys.readouterr().out
    assert "plane in the reference frame" in printed
    # the axial scale is information with a tracker (no boards): PLUS's nominal spacing is its
    # test's round field of view, 1.05 x what the estimate gives; no warning says so
    axial = next(line for line in printed.splitlines() if "axial scale vs" in line)
    assert "(information): 1.05" in axial and "a wrong nominal spacing does not" in axial
    assert not any("axial" in line for line in printed.splitlines() if "WARNING" in line)
    d = json.loads((tmp_path / "cal.json").read_text())
    assert d["method"] == "unknown_plane" and d["sequence"] == "floor_sweep"
    assert (tmp_path / "cal_plus.xml").exists()
    # the known-plane document's verdict keys: this sweep's tilts are small, so a weak direction
    # is warned about and the calibration is not confident
    dg = d["diagnostics"]
    assert dg["confident"] is False and any("weakly determined" in r for r in dg["reasons"])
    assert dg["warnings"] == d["warnings"] and set(d["uncertainty"]["point_error_mm"]) == {"p50", "p95", "max"}
    # a second route to the same data: the .mha itself through frames_from_plus (same poses, same
    # detector), the echoes moved to the scanner's display by hand (a linear probe, its face at the
    # image's top edge, row -0.5, as the document records: depth below it times 1482 / 1540), so the
    # two agree to the LM's convergence (seen: 1e-8 relative; tolerance 1e-5)
    from dataclasses import replace

    assert d["imaging_model"]["scan_geometry"]["face_row"] == -0.5
    assert d["imaging_model"]["scan_geometry"]["source"].startswith("assumed")
    k = 1482.0 / 1540.0

    def moved(uv):
        uv = np.array(uv, float)
        uv[..., 1] = -0.5 + k * (uv[..., 1] + 0.5)
        return uv

    ds = load(folder)
    frames = frames_from_plus(read_sequence(folder / "SingleWallCalibrationTest.mha"))[0]
    frames = [replace(f, segments=moved(f.segments), points=[moved(p) for p in f.points]) for f in frames]
    up = calibrate_unknown_plane(frames, image_size=tuple(ds.ultrasound.image_size))
    np.testing.assert_allclose(d["scale"], up.calibration.scale, rtol=1e-5)
    np.testing.assert_allclose(d["plane"]["normal"], up.plane[:3], atol=1e-5)


# --------------------------------------------------------------------------- the command line itself
def _parsers():
    """The top-level parser and every subcommand's."""
    import argparse

    from planecal.cli import build_parser

    top = build_parser()
    subs = [a for a in top._actions if isinstance(a, argparse._SubParsersAction)][0]
    return [("planecal", top)] + [(f"planecal {name}", p) for name, p in subs.choices.items()]


def test_version(capsys):
    import pytest

    from planecal import __version__

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"planecal {__version__}"


def test_help_has_no_markup_and_states_every_default():
    import argparse

    for name, p in _parsers():
        text = p.format_help()
        assert "``" not in text and ":mod:" not in text and ":func:" not in text, name
        for a in p._actions:
            if isinstance(a, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)) or not a.option_strings:
                continue
            assert a.help, f"{name} {a.option_strings[0]}: no help"
            assert "(default" in a.help or "(required)" in a.help, f"{name} {a.option_strings[0]}: help states no default"
            if a.default is not None and not isinstance(a.default, bool):
                assert f"{a.default:g}" in a.help if isinstance(a.default, float) else str(a.default) in a.help, \
                    f"{name} {a.option_strings[0]}: default {a.default!r} not the one stated"


def test_ctrl_c_exits_130_with_one_line(tmp_path):
    """Ctrl-C during a long command (a simulation, with its worker processes): exit status 130,
    one line on stderr, no traceback (from the workers either), no half-written output."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "sim"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    # as from a terminal: SIGINT unblocked and handled by Python's default, whatever the test
    # worker's process has (an ignored or blocked SIGINT is inherited; seen once under xdist, where
    # the simulation then ran to its end)
    code = ("import signal, sys; signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT}); "
            "signal.signal(signal.SIGINT, signal.default_int_handler); "
            "from planecal.cli import main; sys.exit(main())")
    proc = subprocess.Popen([sys.executable, "-c", code, "simulate", "--seed", "0", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
                            start_new_session=True)
    t0 = time.time()
    while not any(p.name.startswith(".sim.tmp") and any(p.rglob("*.png")) for p in tmp_path.iterdir()):
        assert proc.poll() is None and time.time() - t0 < 120, "the simulation did not start rendering"
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C: to the whole process group, the workers too
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines[-1] == "planecal simulate: interrupted (Ctrl-C)" and "Traceback" not in err, err
    assert len([ln for ln in lines if "INFO" not in ln]) == 1, err  # progress lines aside, one line
    assert not out.exists() and not any(p.name.startswith(".sim.") for p in tmp_path.iterdir())


def test_pipeline_config_typo_names_file_key_and_nearest(tmp_path):
    from pathlib import Path

    import pytest

    from planecal.errors import ConfigError
    from planecal.pipeline.config import check_config_file

    root = Path(__file__).resolve().parents[1]
    text = (root / "config" / "config.yaml").read_text()
    for typo, where, near in ((text.replace("\nransac:", "\nransca:"), "", "ransac"),
                              (text.replace("  threshold_px: 4.0", "  treshold_px: 4.0"), "ransac: ", "threshold_px")):
        cfg = tmp_path / "config.yaml"
        cfg.write_text(typo)
        with pytest.raises(ConfigError) as exc:
            check_config_file(cfg)
        msg = str(exc.value)
        assert msg.startswith(f"{cfg}: {where}unknown key") and f"did you mean '{near}'?" in msg and "\n" not in msg
    assert check_config_file(root / "config" / "config.yaml")["ransac"]["threshold_px"] == 4.0


def test_dataset_typo_names_file_field_and_nearest(tmp_path, capsys):
    folder = tmp_path / "ds"
    folder.mkdir()
    src = (__import__("pathlib").Path(__file__).resolve().parents[1] / "data" / "plus-single-wall" / "dataset.yaml")
    (folder / "dataset.yaml").write_text(src.read_text().replace("\nultrasound:", "\nultrasond:"))
    assert main(["calibrate", str(folder)]) == 2
    err = capsys.readouterr().err
    assert f"{folder / 'dataset.yaml'}: invalid dataset" in err
    assert "unknown field 'ultrasond' (did you mean 'ultrasound'?)" in err and len(err.splitlines()) <= 4
    # the misspelling is the problem: the field it leaves missing is not a second one
    assert "missing required field 'ultrasound'" not in err, err
    # a field missing without a misspelling still is, and the pipeline's one-line form keeps problems apart
    import yaml

    doc = yaml.safe_load(src.read_text())
    doc["ultrasond"] = doc.pop("ultrasound")
    del doc["speed_of_sound_m_s"]
    (folder / "dataset.yaml").write_text(yaml.safe_dump(doc))
    assert main(["calibrate", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "missing required field 'speed_of_sound_m_s'" in err and "missing required field 'ultrasound'" not in err, err


def test_progress_is_one_updating_line_on_a_terminal_and_few_lines_in_a_log(caplog, monkeypatch):
    import io
    import logging

    from planecal.pipeline.jobs import Progress, setup_logging

    class Tty(io.StringIO):
        def isatty(self):
            return True

    setup_logging(None)
    handler = logging.getLogger("planecal").handlers[-1]
    tty = Tty()
    handler.setStream(tty)
    monkeypatch.setattr(Progress, "REDRAW_S", 0.0)
    prog = Progress(what="segment x")
    for k in range(1, 301):
        prog(k, 300, "sequence a")
    prog.finish()
    text = tty.getvalue()
    assert text.count("\n") == 1 and text.count("\r") >= 300 and "segment x: 300/300 (100 %" in text
    # not a terminal (a pipeline log, a redirected command): a line per quarter, totals right
    handler.setStream(io.StringIO())
    monkeypatch.setattr(logging.getLogger("planecal"), "propagate", True)
    with caplog.at_level(logging.INFO, logger="planecal"):
        prog = Progress(200, "trials")
        for _ in range(200):
            prog()
        prog.finish()
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("trials")]
    assert [ln.split(" (")[0] for ln in lines] == ["trials: 50/200", "trials: 100/200", "trials: 150/200", "trials: 200/200"]


def test_people_read_degrees_and_mm():
    from planecal.cli.calibrate_plus import format_parameter_std

    text = format_parameter_std({"rx": 0.02403, "ty": 2.16, "ax": 0.000184})
    assert text == "rx 1.3768 deg, ty 2.1600 mm, ax 0.000184 mm/px"


def test_progress_totals_of_plus_sequences_come_from_the_header():
    """The segmentation's progress total for a PLUS source (it was 0, printed as '85/0'): the
    header's frame count, checked against the frames the full reader returns."""
    from pathlib import Path

    from planecal.dataset import load
    from planecal.dataset.frames import frame_count, plus_header_frame_count
    from planecal.io.plus import read_sequence

    data = Path(__file__).resolve().parents[1] / "data"
    assert frame_count(load(data / "plus-single-wall"), "floor_sweep") == 100
    for f in sorted(data.glob("plus-*/*.mha")):
        assert plus_header_frame_count(f) == read_sequence(f).n_frames, f.name


def test_an_inconsistent_calibration_is_written_and_exits_3(tiny_session, tmp_path, capsys):
    """A probe board declared 11 mm instead of its printed 10: the goodness of fit fails, the
    document is written for inspection, the exit status is 3; --accept-inconsistent gives 0.
    Switch: the right square exits 0 (the first test)."""
    import re

    ds = tmp_path / "ds"
    shutil.copytree(tiny_session, ds)
    text = (ds / "dataset.yaml").read_text()
    edited = re.sub(r"(\n  probe:\n(?:    \w+: \S+\n)*?    square_mm: )10\.0\n", r"\g<1>11.0\n", text, count=1)
    assert edited != text
    (ds / "dataset.yaml").write_text(edited)
    assert main(["calibrate", str(ds), "--out", str(tmp_path / "cal.json")]) == 3
    captured = capsys.readouterr()
    assert "INCONSISTENT" in captured.err and "--accept-inconsistent" in captured.err
    d = json.loads((tmp_path / "cal.json").read_text())
    assert d["diagnostics"]["consistent"] is False and d["diagnostics"]["confident"] is False
    assert d["diagnostics"]["inconsistencies"] and "sensitivity" in d
    assert "sensitivity to the declared numbers" in captured.out
    assert main(["calibrate", str(ds), "--out", str(tmp_path / "cal2.json"), "--accept-inconsistent"]) == 0


# --------------------------------------------------------------------------- frictions (issue 28)
def _numeric_options():
    """Every option of every subcommand that takes a number: (command, option, action)."""
    for name, p in _parsers():
        for a in p._actions:
            if a.option_strings and a.type is not None and a.type is not str:
                yield name, a.option_strings[0], a


def test_every_numeric_option_is_checked_when_parsed(capsys):
    """No numeric option is a bare int or float (which lets -3, nan or 1e12 through to the
    work): each refuses a value outside its range at parse time, in one line naming the option."""
    opts = list(_numeric_options())
    assert len(opts) >= 20, [o for _, o, _ in opts]
    for command, option, action in opts:
        assert action.type not in (int, float), (command, option)
        words = command.split()[1:]
        required = {"calibrate": ["x"], "temporal": ["a", "b", "--out", "c"], "export-plus": ["x", "--config", "a", "--out", "b"],
                    "live": ["--plane", "unknown", "--out", "o"], "serve": ["x"], "simulate": ["--out", "o"],
                    "transfer": ["x", "--to", "t", "--out", "o"]}[words[0]]
        values = ["nan"] * (action.nargs if isinstance(action.nargs, int) else 1)
        with pytest.raises(SystemExit) as exc:
            main([*words, *required, option, *values])
        err = capsys.readouterr().err.strip().splitlines()
        assert exc.value.code == 2 and len(err) == 1, (command, option, err)
        assert err[0].startswith(f"{command}: error: argument {option}") and "nan" in err[0], err


def test_a_negative_threshold_is_refused_before_any_work(monkeypatch, capsys):
    """`--threshold-px -3` ran the tracking and the segmentation, then blamed the data."""
    import planecal.cli.calibrate as calibrate

    monkeypatch.setattr(calibrate, "main_calibrate", lambda args: pytest.fail("the work started"))
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", "data/plus-single-wall", "--threshold-px", "-3"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and err == ["planecal calibrate: error: argument --threshold-px: expected a number > 0 (px), "
                                           "got -3 (see planecal calibrate --help)"]
    for args, words in ((["--nominal-spacing", "50", "0.1"], "given in um/px"), (["--seed", "-1"], ">= 0"),
                        (["--seed", "1.5"], "an integer")):
        with pytest.raises(SystemExit):
            main(["calibrate", "x.mha", *args])
        err = capsys.readouterr().err
        assert words in err and args[0] in err, err
    with pytest.raises(SystemExit):
        main(["serve", "x.mha", "--port", "65536"])
    assert "argument --port: expected an integer >= 0 and <= 65535, got 65536" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["live", "--plane", "unknown", "--out", "o", "--tracker-lag-s", "80"])
    assert "given in ms? 80 ms = 0.08 s" in capsys.readouterr().err


def test_the_transform_hint_proposes_a_transform_the_file_has(tmp_path, capsys):
    """`--transform ProbeToTracker` on a file with only ProbeToReference proposed ProbeToTracker."""
    from pathlib import Path

    real = Path(__file__).resolve().parents[1] / "data" / "plus-single-wall" / "SingleWallCalibrationTest.mha"
    assert main(["calibrate", str(real), "--transform", "ProbeToTracker", "--out", str(tmp_path / "c.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "no transform 'ProbeToTracker'" in err and "(available: ProbeToReference)" in err
    assert err.endswith("e.g. --transform ProbeToReference"), err
    from planecal.io.plus_transforms import suggested_transform

    assert suggested_transform("ProbeToTracker", ["ProbeToTracker", "StylusToTracker"]) == "StylusToTracker"
    assert suggested_transform("ProbeToRefrence", ["ReferenceToTracker", "ProbeToTracker"]) == "ProbeToTracker"
    assert suggested_transform("ProbeToReference", []) is None


def test_a_video_only_buffer_is_pointed_to_its_tracker_file(tmp_path, capsys):
    """A PLUS video buffer has no transform at all (the poses are in the tracker's file): the
    message says so and where to name that file, not "pass the name of the probe's pose"."""
    from planecal.io.plus import write_sequence

    video = tmp_path / "VideoBuffer.igs.mha"
    write_sequence(video, np.zeros((3, 24, 32), np.uint8), {})
    assert main(["calibrate", str(video), "--out", str(tmp_path / "c.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "(available: none)" in err and "video-only buffer" in err and "plus.tracker beside plus.file" in err, err
    assert "pass the name of the probe's pose" not in err and not list(tmp_path.glob("c*")), err


@pytest.mark.parametrize("text", ["", "# only a comment\n", "\n\n"])
def test_an_empty_dataset_file_says_it_is_empty_and_what_it_must_hold(tmp_path, capsys, text):
    (tmp_path / "dataset.yaml").write_text(text)
    assert main(["calibrate", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dataset.yaml: the file is empty" in err[0], err
    for field in ("format_version", "tracking", "ultrasound", "speed_of_sound_m_s", "phantoms", "sequences"):
        assert field in err[0]
    assert "got None" not in err[0]


def test_a_file_that_is_no_recording_nor_dataset_is_named_for_what_it_is(tmp_path, capsys):
    """A PLUS device set given to calibrate was read as a dataset.yaml ("not valid YAML")."""
    device_set = tmp_path / "PlusDeviceSet_fCal_Sim_VolumeReconstruction.xml"
    shutil.copy(Path(__file__).parent / "data" / "plus" / device_set.name, device_set)
    notes = tmp_path / "notes.txt"
    notes.write_text("calibration session, 25 December\n")
    for path, hint in ((device_set, "planecal export-plus writes a calibration into it"), (notes, None)):
        assert main(["calibrate", str(path), "--out", str(tmp_path / "cal.json")]) == 2
        err = capsys.readouterr().err
        assert f"{path}: not a PLUS sequence file (.mha, .igs.mha, .nrrd), a dataset folder or its dataset.yaml" in err, err
        assert "YAML" not in err and (hint is None or hint in err), err
    assert not list(tmp_path.glob("cal*"))
