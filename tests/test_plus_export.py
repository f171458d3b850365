"""Writing planecal's calibration into real PLUS device-set files (tests/data/plus/, PLUS's own
configuration files): only the intended element and attributes change, byte for byte; the
time offset's sign follows PLUS's definitions; Error is in mm and Date in fCal's format."""

import json
import re
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from planecal.errors import DatasetError
from planecal.io.plus_config import export_to_device_set, video_local_time_offset_sec
from planecal.io.plus_xml import plus_date, read_plus_transform

HERE = Path(__file__).resolve().parent
VOLREC = HERE / "data" / "plus" / "PlusDeviceSet_fCal_Sim_VolumeReconstruction.xml"  # has ImageToProbe
TEMPORAL = HERE / "data" / "plus" / "PlusDeviceSet_fCal_Sim_TemporalCalibration.xml"  # none; video + tracker devices
SINGLE_WALL = HERE.parent / "data" / "plus-single-wall" / "PlusConfiguration_File_SingleWallCalibrationAlgoTest.xml"
M = np.array([[0.119172, 0.008613, 0.010208, -9.987878], [-0.009101, 0.113188, 0.035568, 107.224558],
              [-0.000893, -0.004117, 0.999315, -24.910785], [0, 0, 0, 1.0]])


def elements(raw: bytes) -> list:
    """Every element in document order: (tag, attributes) with the attribute order kept."""
    return [(e.tag, list(e.attrib.items())) for e in ET.fromstring(raw).iter()]


def matrix_of(raw: bytes, frm="Image", to="Probe") -> np.ndarray:
    return read_plus_transform(raw.decode(), frm, to)


def test_replacing_the_calibration_changes_only_its_matrix_error_and_date():
    raw = VOLREC.read_bytes()
    out, rep = export_to_device_set(VOLREC, M, error_mm=2.179, date="121726_100428")
    assert rep.action == "replaced" and rep.transform == "ImageToProbe"
    np.testing.assert_allclose(matrix_of(out), M, rtol=1e-9, atol=1e-12)
    before, after = elements(raw), elements(out)
    assert len(before) == len(after)
    changed = [(a, b) for a, b in zip(before, after) if a != b]
    assert len(changed) == 1  # one element differs ...
    (tag0, att0), (tag1, att1) = changed[0]
    assert tag0 == tag1 == "Transform" and [k for k, _ in att0] == [k for k, _ in att1]  # ... same attributes, order
    diff = {k for (k, v0), (_, v1) in zip(att0, att1) if v0 != v1}
    assert diff == {"Matrix", "Error", "Date"}
    assert dict(att1)["Error"] == "2.179" and dict(att1)["Date"] == "121726_100428"
    # byte for byte outside the edited start tag (comments, layout, the other matrices' tabs)
    start = raw.index(b'<Transform From="Image" To="Probe"')
    end = raw.index(b"/>", start) + 2
    tail = raw[end:]
    assert out.startswith(raw[:start]) and out.endswith(tail)


@pytest.mark.parametrize("path", [TEMPORAL, SINGLE_WALL], ids=["no ImageToProbe", "no CoordinateDefinitions"])
def test_adding_the_calibration_keeps_every_other_element(path):
    raw = path.read_bytes()
    out, rep = export_to_device_set(path, M, error_mm=None, date="121726_100428")
    assert rep.action == "added"
    np.testing.assert_allclose(matrix_of(out), M, rtol=1e-9, atol=1e-12)
    new = [e for e in elements(out) if e not in elements(raw)]
    tags = [t for t, _ in new]
    assert tags in (["Transform"], ["CoordinateDefinitions", "Transform"])
    assert dict(new[-1][1]).keys() == {"From", "To", "Matrix", "Date"}  # no Error when none is known
    assert [e for e in elements(out) if e in elements(raw)] == elements(raw)  # the rest, in order
    # inserted, not rewritten: deleting the inserted lines gives the original bytes back
    added = [ln for ln in out.decode().splitlines() if ln not in raw.decode().splitlines()]
    assert "\n".join(ln for ln in out.decode().splitlines() if ln not in added) == "\n".join(raw.decode().splitlines())


CLARIUS = HERE / "data" / "plus" / "PlusDeviceSet_Server_ClariusOEMVideoCapture.xml"  # LF line ends


@pytest.mark.parametrize("path, crlf", [(VOLREC, True), (TEMPORAL, True), (CLARIUS, False)],
                         ids=["replaced, CRLF", "added, CRLF", "added, LF"])
def test_written_lines_end_as_the_files_own_do(path, crlf):
    """A device set saved on Windows (CRLF, as PLUS's own) gets CRLF in what planecal writes into
    it (the verdict's comment, the inserted element), a LF file LF: no file with mixed line ends."""
    raw = path.read_bytes()
    assert (raw.count(b"\r\n") == raw.count(b"\n")) == crlf  # the premise: the file's own line ends
    out, _ = export_to_device_set(path, M, error_mm=2.2, date="121726_100428",
                                  comment="planecal: not confident (accepted with --accept-not-confident): ...\nsecond line")
    assert out.count(b"\n") > raw.count(b"\n")  # lines were written
    assert out.count(b"\r\n") == (out.count(b"\n") if crlf else 0), (out.count(b"\r\n"), out.count(b"\n"))
    assert b"\r\r" not in out


def test_lag_sets_the_video_devices_offset_and_nothing_else():
    raw = TEMPORAL.read_bytes()
    out, rep = export_to_device_set(TEMPORAL, M, error_mm=1.5, date="121726_100428", tracker_lag_s=0.0123)
    assert rep.offset == {"device": "VideoDeviceSavedDataset", "old": 0.0, "new": pytest.approx(0.0123),
                          "tracker_lag_s": 0.0123}
    dev = {e.get("Id"): e for e in ET.fromstring(out).iter("Device")}
    assert float(dev["VideoDeviceSavedDataset"].get("LocalTimeOffsetSec")) == pytest.approx(0.0123)
    assert dev["TrackerDeviceSavedDataset"].get("LocalTimeOffsetSec") == "0.0"
    kept = [e for e in elements(out) if not (e[0] == "Transform" and dict(e[1])["To"] == "Probe")]  # minus the added one
    changed = [(a, b) for a, b in zip(elements(raw), kept, strict=True) if a != b]
    assert [(a[0], dict(a[1])["Id"]) for a, _ in changed] == [("Device", "VideoDeviceSavedDataset")]
    assert {k for (k, v0), (_, v1) in zip(*(c[1] for c in changed[0])) if v0 != v1} == {"LocalTimeOffsetSec"}


def test_lag_is_refused_where_one_device_delivers_video_and_poses():
    with pytest.raises(DatasetError, match="TrackedVideoDevice.*both the video and the poses"):
        export_to_device_set(VOLREC, M, error_mm=None, date="x", tracker_lag_s=0.01)


def test_frame_names_as_the_file_spells_them(tmp_path):
    """PLUS capitalises frame names (igsioTransformName::Capitalize): 'image'/'probe' is the
    same transform, replaced in place with the file's spelling; a ProbeToImage element is
    replaced by the inverse matrix rather than duplicated."""
    raw = VOLREC.read_text()
    lower = tmp_path / "lower.xml"
    lower.write_text(raw.replace('From="Image" To="Probe"', 'From="image" To="probe"'))
    out, rep = export_to_device_set(lower, M, error_mm=None, date="d")
    assert rep.action == "replaced" and out.decode().count('From="image" To="probe"') == 1
    np.testing.assert_allclose(matrix_of(out, "image", "probe"), M, rtol=1e-9, atol=1e-12)
    inverse = tmp_path / "inverse.xml"
    inverse.write_text(raw.replace('From="Image" To="Probe"', 'From="Probe" To="Image"'))
    out, rep = export_to_device_set(inverse, M, error_mm=None, date="d")
    assert "inverse" in rep.action and b'From="Image" To="Probe"' not in out
    np.testing.assert_allclose(matrix_of(out, "Probe", "Image") @ M, np.eye(4), atol=1e-8)


def test_video_offset_sign_follows_plus_definitions():
    """An independent model of PLUS's clocks: the tracker stamps each event ``lag`` later than
    the video; PLUS places a device's data at ``local + LocalTimeOffsetSec``. With the video
    offset from video_local_time_offset_sec (tracker offset kept), both streams put every event
    at the same global time; the opposite sign doubles the misalignment."""
    events = np.linspace(0.0, 10.0, 11)
    video_clock, lag = 3.25, 0.0871
    tracker_clock = video_clock + lag  # tracker_lag_s > 0: the tracker's stamps are late
    for tracker_offset, video_offset in ((0.0, 0.0), (-0.2, 0.05)):  # offsets already in the file
        # recordings hold global times: the lag is measured on them (with the file's offsets)
        measured = (events + tracker_clock + tracker_offset) - (events + video_clock + video_offset)
        new_video = video_local_time_offset_sec(measured[0], video_offset)
        np.testing.assert_allclose(events + video_clock + new_video, events + tracker_clock + tracker_offset, atol=1e-12)
    with pytest.raises(ValueError):
        video_local_time_offset_sec(float("nan"))


def test_planecal_lag_estimate_and_the_offset_align_the_streams():
    """planecal's own estimator on a tracker that lags by 40 ms, then the offset: the tracker
    signal read at the video's global times matches the video (second implementation: the
    synthetic delay itself)."""
    from planecal.temporal.lag import estimate_lag
    from planecal.temporal.signals import PositionSignal

    t_tr = np.arange(0.0, 20.0, 1 / 60)
    motion = lambda t: 10 * np.sin(2 * np.pi * 0.4 * t) + 3 * np.sin(2 * np.pi * 0.93 * t)  # noqa: E731
    lag = 0.040
    t_v = np.arange(2.0, 18.0, 1 / 10)
    video = PositionSignal(t_v, 100 + 5 * motion(t_v), "px", np.arange(len(t_v)))
    tracker = PositionSignal(t_tr, motion(t_tr - lag), "mm", np.arange(len(t_tr)))  # events stamped lag later
    est = estimate_lag(video, tracker)
    assert est.tracker_lag_s == pytest.approx(lag, abs=2e-3)
    off = video_local_time_offset_sec(est.tracker_lag_s)
    aligned = np.interp(t_v + off, t_tr, tracker.values)  # tracker at each video frame's global time
    np.testing.assert_allclose(100 + 5 * aligned, video.values, atol=0.2)


def test_export_plus_command(tmp_path, capsys, monkeypatch):
    from planecal.cli import main

    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"matrix": M.tolist(), "uncertainty": {"point_error_mm": {"p50": 2.179, "p95": 2.3}},
                               "diagnostics": {"confident": True, "consistent": True, "reasons": []}}))
    lag = tmp_path / "lag.json"
    lag.write_text(json.dumps({"tracker_lag_s": -0.0123}))
    out = tmp_path / "new.xml"
    assert main(["export-plus", str(cal), "--config", str(TEMPORAL), "--out", str(out), "--lag", str(lag)]) == 0
    printed = capsys.readouterr().out
    assert "Error 2.179 mm" in printed and "LocalTimeOffsetSec +0.000000 s -> -0.012300 s" in printed
    t = [e for e in ET.parse(out).getroot().iter("Transform") if e.get("From") == "Image" and e.get("To") == "Probe"]
    assert t[0].get("Error") == "2.179"
    assert t[0].get("Date") == time.strftime("%m%d%y_%H%M%S", time.localtime(1700000000)) == plus_date()
    # refusals name the file
    assert main(["export-plus", str(cal), "--config", str(VOLREC), "--out", str(out), "--lag", str(lag)]) == 2
    assert "TrackedVideoDevice" in capsys.readouterr().err
    fragment = tmp_path / "cal_plus.xml"
    fragment.write_text('<CoordinateDefinitions><Transform From="Image" To="Probe" Matrix="1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"/>'
                        "</CoordinateDefinitions>")
    assert main(["export-plus", str(cal), "--config", str(fragment), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(fragment) in err and "expected <PlusConfiguration>" in err


def test_calibration_fragment_carries_error_in_mm_and_a_date(tmp_path, monkeypatch):
    """calibration_plus.xml: Error = the document's uncertainty.point_error_mm.p50 (mm), not
    the residual in px; Date in fCal's %m%d%y_%H%M%S."""
    from planecal import Calibration
    from planecal.estimation.outcome import CalibrationOutcome
    from planecal.io.calibration_document import write_calibration

    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    out = CalibrationOutcome(Calibration(np.eye(3), [1.0, 2.0, 3.0], (0.3, 0.25)), np.eye(8) * 1e-4, 0.2206, 4.0,
                             [0, 1, 2, 3, 4], [0, 1, 2, 3], [(0, 0, 0)], 100, 12,
                             uncertainty={"method": "m", "point_error_mm": {"p50": 2.5, "p95": 3.0, "max": 4.0}})
    write_calibration(tmp_path / "c.json", out, dataset="d", sequence="s")
    el = ET.parse(tmp_path / "c_plus.xml").getroot().find("Transform")
    assert float(el.get("Error")) == 2.5
    assert re.fullmatch(r"\d{6}_\d{6}", el.get("Date")) and el.get("Date") == plus_date(1700000000)
