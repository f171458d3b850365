"""planecal export-plus: the forms PLUS reads (one ImageToProbe; a static ImageToTransducer with a rigid
TransducerToProbe; the TransducerToProbe alone for a device that computes ImageToTransducer per
frame) written into PLUS's own device-set files (tests/data/plus/), and what is refused: an
unverified calibration, a file without the probe's frame, two paths from the image to the probe.

The product is checked as PLUS's transform repository forms it (``ImageToProbe = TransducerToProbe x
ImageToTransducer``, the ImageToTransducer of ``vtkPlusUsDevice::CalculateImageToTransducer``),
written out here independently of planecal's code."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from planecal.cli import main
from planecal.io.plus_xml import read_plus_transform

HERE = Path(__file__).resolve().parent
PLUS = HERE / "data" / "plus"
VOLREC = PLUS / "PlusDeviceSet_fCal_Sim_VolumeReconstruction.xml"
SONIX = PLUS / "PlusDeviceSet_Server_Ultrasonix_L14-5_Ascension3DG_calibrated.xml"
CLARIUS = PLUS / "PlusDeviceSet_Server_ClariusOEMVideoCapture.xml"


def plus_image_to_transducer(sx, sy, ox, oy):
    """vtkPlusUsDevice::CalculateImageToTransducer: scale (sx, sy, (sx+sy)/2), shift -origin*spacing."""
    return np.array([[sx, 0, 0, -ox * sx], [0, sy, 0, -oy * sy], [0, 0, (sx + sy) / 2, 0], [0, 0, 0, 1.0]])


@pytest.fixture(scope="module")
def documents(tmp_path_factory):
    """A confident calibration at 130 mm (motion-level session) and the same probe transferred to 90 mm."""
    from planecal.estimation.procedure import calibrate_sequence
    from planecal.io.calibration_document import write_calibration
    from planecal.simulate.echo_session import echo_session

    d = tmp_path_factory.mktemp("forms")
    s = echo_session(30, 7310, point_noise_px=0.5, track_noise_mm=0.1, config={"scanner": {"fit_depth": True}})
    out = calibrate_sequence(s.meas)
    assert out.diagnostics["confident"]
    write_calibration(d / "c130.json", out, dataset="echo", sequence="single_plane")
    folder = _target_at_90(d)
    assert main(["transfer", str(d / "c130.json"), "--to", str(folder), "--out", str(d / "c90.json")]) == 0
    return d


def _target_at_90(d):
    from planecal.simulate.tracked import write_tracked_session

    return write_tracked_session(d / "at90", seed=3, n_frames=2, config={"probe": {"depth_mm": 90.0},
                                                                          "scanner": {"fit_depth": True}})


def export(doc, config, out, *extra):
    return main(["export-plus", str(doc), "--config", str(config), "--out", str(out), *map(str, extra)])


def in_plane(M):
    """The in-plane columns (u, v, origin) of an image-to-probe matrix: what maps pixels (z = 0)."""
    return np.asarray(M)[:3, [0, 1, 3]]


def test_the_transducer_form_holds_at_every_depth(documents, tmp_path, capsys):
    """--form transducer: ImageToTransducer for the depth and a rigid TransducerToProbe, the file's
    ImageToProbe removed (PLUS refuses two paths); their product maps pixels as the exported
    calibration does; at 90 mm (transferred) the TransducerToProbe is the same, only the
    ImageToTransducer differs."""
    rigid = {}
    for depth in (130, 90):
        out = tmp_path / f"ds{depth}.xml"
        assert export(documents / f"c{depth}.json", VOLREC, out, "--form", "transducer") == 0
        text = out.read_text()
        assert 'From="Image" To="Probe"' not in text and "removed" in capsys.readouterr().out
        it = read_plus_transform(text, "Image", "Transducer")
        tp = read_plus_transform(text, "Transducer", "Probe")
        np.testing.assert_allclose(tp[:3, :3].T @ tp[:3, :3], np.eye(3), atol=1e-9)
        doc = json.loads((documents / f"c{depth}.json").read_text())
        np.testing.assert_allclose(in_plane(tp @ it), in_plane(doc["media"]["imaging_medium"]["matrix"]), atol=1e-7)
        # PLUS's own ImageToTransducer formula for the file's spacing and face centre
        sx, sy = it[0, 0], it[1, 1]
        np.testing.assert_allclose(it, plus_image_to_transducer(sx, sy, -it[0, 3] / sx, -it[1, 3] / sy), atol=1e-12)
        assert f"{depth} mm depth" in text and "verdict: confident" in text
        rigid[depth] = tp
    np.testing.assert_allclose(rigid[90], rigid[130], atol=1e-6)


def test_the_device_form_for_a_device_that_gives_image_to_transducer(documents, tmp_path, capsys):
    """A SonixVideo device with ImageToTransducerTransformName (PLUS's own L14-5 device set): an
    ImageToProbe is refused (two paths); the device form needs a recording of the device; with one
    (its frames' ImageToTransducer at the calibration's spacing) the file's TransducerToProbe is
    replaced by one whose product with the device's ImageToTransducer is the calibration; a
    recording at another spacing is refused."""
    from planecal.io.plus import write_sequence

    doc = json.loads((documents / "c130.json").read_text())
    cal = np.asarray(doc["media"]["imaging_medium"]["matrix"])
    sx, sy = np.linalg.norm(cal[:3, 0]), np.linalg.norm(cal[:3, 1])
    assert export(documents / "c130.json", SONIX, tmp_path / "a.xml", "--form", "image-to-probe") == 2
    assert "two paths" in capsys.readouterr().err and not (tmp_path / "a.xml").exists()
    assert export(documents / "c130.json", SONIX, tmp_path / "b.xml") == 2  # auto: the device form
    assert "--device-recording" in capsys.readouterr().err
    T = plus_image_to_transducer(sx, sy, 319.5, 8.0)
    rec = tmp_path / "device.igs.mha"
    write_sequence(rec, np.zeros((2, 480, 640), np.uint8), transforms={"ImageToTransducer": np.stack([T, T])},
                   timestamps=np.array([0.0, 0.1]))
    assert export(documents / "c130.json", SONIX, tmp_path / "c.xml", "--device-recording", rec) == 0
    text = (tmp_path / "c.xml").read_text()
    tp = read_plus_transform(text, "Transducer", "Probe")
    np.testing.assert_allclose(in_plane(tp @ T), in_plane(cal), atol=1e-6)
    assert text.count('From="Transducer" To="Probe"') == 1 and 'From="Image" To="Probe"' not in text
    other = plus_image_to_transducer(0.7 * sx, 0.7 * sy, 319.5, 8.0)
    write_sequence(rec, np.zeros((2, 480, 640), np.uint8), transforms={"ImageToTransducer": np.stack([other, other])},
                   timestamps=np.array([0.0, 0.1]))
    assert export(documents / "c130.json", SONIX, tmp_path / "d.xml", "--device-recording", rec) == 2
    assert "not rigid" in capsys.readouterr().err and not (tmp_path / "d.xml").exists()


def test_a_device_set_without_the_probe_frame_is_refused(documents, tmp_path, capsys):
    """PLUS's ClariusOEM video-capture set has no Probe frame: refused, naming the frames it has."""
    assert export(documents / "c130.json", CLARIUS, tmp_path / "x.xml") == 2
    err = capsys.readouterr().err
    assert "no frame 'Probe'" in err and "Transd" in err and "--probe-frame" in err
    assert not (tmp_path / "x.xml").exists()


def test_an_unverified_calibration_is_not_exported_silently(documents, tmp_path, capsys):
    """A calibration that is not confident: refused (exit 2, nothing written) with its reasons; with
    --accept-not-confident written, the reasons printed as a warning and in the XML comment."""
    doc = json.loads((documents / "c130.json").read_text())
    doc["diagnostics"]["confident"] = False
    doc["diagnostics"]["reasons"] = ["poorly determined: the least determined direction ... 2.24 mm > 1 mm"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    assert export(bad, VOLREC, tmp_path / "x.xml") == 2
    err = capsys.readouterr().err
    assert "not confident: not exported" in err and "2.24 mm" in err and not (tmp_path / "x.xml").exists()
    assert export(bad, VOLREC, tmp_path / "y.xml", "--accept-not-confident") == 0
    err = capsys.readouterr().err
    assert "WARNING" in err and "2.24 mm" in err
    assert "verdict: not confident: poorly determined" in (tmp_path / "y.xml").read_text()


def test_export_for_another_imaging_medium(documents, tmp_path):
    """--imaging-speed 1450: the device set gets the calibration for 1450 m/s (the document's
    conversion), not the scanner-speed one."""
    from planecal import Calibration
    from planecal.estimation.outcome import CalibrationOutcome

    assert export(documents / "c130.json", VOLREC, tmp_path / "f.xml", "--imaging-speed", 1450) == 0
    M = read_plus_transform((tmp_path / "f.xml").read_text())
    doc = json.loads((documents / "c130.json").read_text())
    want = CalibrationOutcome.from_dict(doc).with_imaging_speed(1450.0).exported
    np.testing.assert_allclose(M, want.matrix, atol=1e-9)
    assert not np.allclose(M, Calibration.from_dict(doc["media"]["imaging_medium"]).matrix, atol=1e-4)
    assert "1450 m/s" in (tmp_path / "f.xml").read_text()
