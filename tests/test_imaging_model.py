"""The scanner's image formation in the model: the calibration for the imaging medium, linear probes,
and the same probe at another depth, against the simulator's truth.

Motion-level sessions (:mod:`planecal.simulate.echo_session`: the simulator's set-up, motion and
probe, echoes where the scanner shows them in water, no image) isolate the model; each test that
claims an effect also runs with its cause switched off (the 8-DOF model, the conversion skipped,
the zoom or the origin shift left out) and shows that the effect goes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from planecal import Calibration
from planecal.errors import DatasetError
from planecal.estimation.options import CalibrationOptions
from planecal.estimation.procedure import calibrate_sequence
from planecal.scan_geometry import ScanGeometry, estimate_scan_geometry
from planecal.simulate.echo_session import echo_session

GEOMETRY = CalibrationOptions().replace(imaging={"kind": "scan_geometry"})
AFFINE = CalibrationOptions().replace(imaging={"kind": "affine"})
C0, WATER = 1540.0, 1482.0


def fan_rms(a: Calibration, b: Calibration, model) -> float:
    """RMS distance (mm) over the fan's pixels between two calibrations' mapped points."""
    uv = model.fan_pixels(8)
    return float(np.sqrt(np.mean(np.sum((a.image_to_marker(uv) - b.image_to_marker(uv)) ** 2, axis=1))))


@pytest.fixture(scope="module")
def exact():
    """30 frames, exact echoes (no noise): only the model's misfit moves the calibration."""
    return echo_session(30, 7300)


@pytest.fixture(scope="module")
def exact_outcomes(exact):
    return {kind: calibrate_sequence(exact.meas, options=o, declared=exact.declared)
            for kind, o in (("scan_geometry", GEOMETRY), ("affine", AFFINE))}


def _offset(out) -> float:
    return out.diagnostics["consistency"]["planes"]["planes"][0]["offset_mm"]


def test_the_scan_geometry_model_fits_the_scanner_exactly(exact, exact_outcomes):
    """Exact echoes in water: the scan-geometry model recovers the display grid to 0.01 mm and the
    free plane to 0.05 mm; the 8-DOF model (the cause switched on) misfits the range map: its water
    fit is off the truth and it moves the free plane by more than 0.15 mm."""
    geo, aff = exact_outcomes["scan_geometry"], exact_outcomes["affine"]
    assert geo.imaging.estimate_speed == C0 and aff.imaging.estimate_speed == WATER
    assert fan_rms(geo.calibration, exact.truth_scanner, exact.model) < 0.01
    assert abs(_offset(geo)) < 0.05
    assert fan_rms(aff.calibration, exact.truth_water, exact.model) > 0.03
    assert abs(_offset(aff)) > 0.15


def test_the_exported_matrix_is_the_calibration_for_the_imaging_medium(exact, exact_outcomes, tmp_path):
    """calibration.json names both matrices by medium; the PLUS XML and the Slicer .tfm hold the one for
    the imaging medium (the scanner's speed by default), within 0.05 mm of its truth; the water matrix
    (what was exported before) would be more than 2 mm off on tissue."""
    from planecal.io.calibration_document import write_calibration
    from planecal.io.plus_xml import read_plus_transform
    from planecal.io.slicer import read_slicer_transform

    out = exact_outcomes["scan_geometry"]
    doc = write_calibration(tmp_path / "c.json", out, dataset="echo", sequence="single_plane")
    media = doc["media"]
    assert media["imaging_medium"]["speed_m_s"] == C0 and media["calibration_medium"]["speed_m_s"] == WATER
    assert media["imaging_medium"]["depth_mm"] == 130.0
    exported = Calibration.from_dict(media["imaging_medium"])
    water = Calibration.from_dict(media["calibration_medium"])
    xml = (tmp_path / "c_plus.xml").read_text()
    np.testing.assert_allclose(read_plus_transform(xml), exported.matrix, atol=1e-9)
    np.testing.assert_allclose(read_slicer_transform(tmp_path / "c_ImageToProbe.tfm"), exported.matrix, atol=1e-9)
    assert "1540 m/s (the imaging medium)" in xml and "130 mm depth" in xml
    from planecal.io.calibration_document import verdict_comment

    assert verdict_comment(doc) in xml and "verdict: " in verdict_comment(doc)
    assert fan_rms(exported, exact.truth_scanner, exact.model) < 0.05
    assert fan_rms(water, exact.truth_water, exact.model) < 0.05
    assert fan_rms(water, exact.truth_scanner, exact.model) > 2.0  # the conversion switched off


def test_another_imaging_medium(exact, exact_outcomes):
    """--imaging-speed 1450 (fat): the exported matrix is the truth for 1450 m/s to 0.05 mm; not the
    scanner-speed one (1.5 mm and more away)."""
    from planecal.simulate.probe import fit_calibration

    out = exact_outcomes["scan_geometry"].with_imaging_speed(1450.0)
    truth = fit_calibration(exact.model, exact.marker_from_probe, 1450.0).calibration
    assert fan_rms(out.exported, truth, exact.model) < 0.05
    assert fan_rms(exact.truth_scanner, truth, exact.model) > 1.5


def test_the_8dof_model_exported_by_the_scan_line_conversion(exact, exact_outcomes):
    """The paper's model stays selectable: its water calibration, converted along the scan lines,
    is within 0.15 mm of the truth at 1540 m/s; the paper's own conversion (scales times 1540 / 1482,
    about the image origin) is 2 mm and more off."""
    aff = exact_outcomes["affine"]
    assert fan_rms(aff.exported, exact.truth_scanner, exact.model) < 0.15
    paper = aff.calibration.with_scale(aff.calibration.scale * C0 / WATER)
    assert fan_rms(paper, exact.truth_scanner, exact.model) > 2.0


def test_a_linear_probe_depth_below_the_face_scales_with_the_speed_ratio():
    """A linear probe (face row 12) in water: the recorded echoes' depth below the face is c_water / c0
    of the display's; the scan-geometry model recovers the display grid exactly, and the water
    calibration is exactly affine (ay x 1482 / 1540, the face row fixed)."""
    from planecal.measurements.plane_lines import FrameMeasurements, SequenceMeasurements
    from planecal.simulate.instances import realistic_instance

    inst = realistic_instance(np.random.default_rng(11), n_frames=24)
    truth = inst.truth
    geo = ScanGeometry("linear", truth.scale.copy(), face_row=12.0)
    frames = []
    for k, (pl, seg) in enumerate(zip(inst.planes, inst.segments)):
        pts = seg[0] + np.linspace(0, 1, 60)[:, None] * (seg[1] - seg[0])
        water = geo.remap(pts, C0 / WATER)  # where water shows them
        frames.append(FrameMeasurements(id=k, planes=pl[None], segments=water[[0, -1]][None], scores=np.ones(1),
                                        points=[water]))
    meas = SequenceMeasurements("lin", "single_plane", frames, geometry=geo, image_size=(640, 480),
                                speeds={"scanner": C0, "calibration_medium": WATER, "imaging_medium": C0})
    out = calibrate_sequence(meas, options=GEOMETRY)
    grid = np.stack(np.meshgrid(np.arange(0, 640, 16.0), np.arange(13, 480, 16.0)), -1).reshape(-1, 2)
    err = np.linalg.norm(out.calibration.image_to_marker(grid) - truth.image_to_marker(grid), axis=1)
    assert err.max() < 1e-3
    m = out.imaging.for_medium(out.calibration, WATER)
    assert m.fit_rms_mm < 1e-9
    np.testing.assert_allclose(m.calibration.scale, out.calibration.scale * [1.0, WATER / C0], rtol=1e-9)
    face = np.array([[100.0, 12.0], [500.0, 12.0]])
    np.testing.assert_allclose(m.calibration.image_to_marker(face), out.calibration.image_to_marker(face), atol=1e-9)
    aff = calibrate_sequence(meas, options=AFFINE)  # the model switched off: the water grid is what it finds
    err_aff = np.linalg.norm(aff.calibration.image_to_marker(grid) - truth.image_to_marker(grid), axis=1)
    assert err_aff.max() > 1.0


def test_the_depth_series_shares_one_transducer_mount():
    """The simulator at 130, 90 and 60 mm (the display zoomed to the depth, the same mount): the true
    display grids share the rotation and the apex's place in the marker frame; only the spacing and
    the apex's pixel change."""
    from pathlib import Path

    from planecal.simulate.config import load_config
    from planecal.simulate.probe import ProbeModel, display_spacing, fit_calibration
    from planecal.simulate.scene import build_setup

    depths = Path(__file__).resolve().parents[1] / "config" / "depths"
    apexes = []
    for depth, spacing in ((130.0, 0.3001), (90.0, 0.2131), (60.0, 0.1479)):
        cfg = load_config(depths / f"depth_{int(depth):03d}mm.yaml")  # the series the docs describe
        assert cfg["probe"]["depth_mm"] == depth
        model = ProbeModel.from_config(cfg)
        assert display_spacing(cfg) == pytest.approx(spacing, abs=1e-4)
        cal = fit_calibration(model, build_setup(cfg).marker_from_probe, C0).calibration
        apexes.append((cal.rotation, cal.image_to_marker(np.asarray(model.apex_px))))
    for R, a in apexes[1:]:
        np.testing.assert_allclose(R, apexes[0][0], atol=1e-9)
        np.testing.assert_allclose(a, apexes[0][1], atol=1e-6)


def _depth(depth_mm):
    """The probe at another depth: (TargetImages from its fan mask and declared spacing, true display grid)."""
    from planecal.imaging.transfer import TargetImages
    from planecal.simulate.config import load_config
    from planecal.simulate.probe import ProbeModel, display_spacing, fit_calibration
    from planecal.simulate.scene import build_setup

    cfg = load_config({"probe": {"depth_mm": depth_mm}, "scanner": {"fit_depth": True}})
    model = ProbeModel.from_config(cfg)
    s = (display_spacing(cfg),) * 2
    target = TargetImages(f"depth {depth_mm:g}", estimate_scan_geometry(model.fan_mask(), s), model.image_size, s, depth_mm)
    return target, fit_calibration(model, build_setup(cfg).marker_from_probe, C0).calibration, model


@pytest.fixture(scope="module")
def at_130():
    """A calibration at 130 mm depth (display fitted to it), from 30 frames with segmentation-like
    noise (0.5 px per point, 0.1 mm per frame)."""
    s = echo_session(30, 7301, point_noise_px=0.5, track_noise_mm=0.1, config={"scanner": {"fit_depth": True}})
    return s, calibrate_sequence(s.meas, options=GEOMETRY)


@pytest.mark.parametrize("depth_mm", [90.0, 60.0])
def test_transfer_to_another_depth(at_130, depth_mm):
    """A 130 mm calibration carried to 90 and 60 mm is within 0.6 mm RMS over the fan of that depth's
    truth (measured 0.1-0.2 mm); leaving out the zoom or the origin's move (the transfer switched
    off) puts it 2 mm and more off."""
    from planecal.imaging.transfer import apply_transfer, origin_px, transfer_calibration

    s, out = at_130
    im = out.imaging
    target, truth, model = _depth(depth_mm)
    res = transfer_calibration(out.calibration, im.geometry, target, source_image_size=im.image_size,
                               source_nominal_spacing_mm=im.nominal_spacing_mm, source_depth_mm=im.depth_mm)
    assert fan_rms(res.calibration, truth, model) < 0.6
    assert res.checks["zoom_from_fan"]["difference"] == pytest.approx(0.0, abs=0.01)
    assert fan_rms(out.calibration, truth, model) > 2.0  # not transferred at all
    o_s, o_t = origin_px(im.geometry, im.image_size), origin_px(target.geometry, target.image_size)
    assert fan_rms(apply_transfer(out.calibration, o_s, o_t, np.ones(2)), truth, model) > 2.0  # no zoom
    assert fan_rms(apply_transfer(out.calibration, o_s, o_s, res.zoom), truth, model) > 2.0  # the origin not moved


def test_transfer_refuses_another_probe(at_130):
    """Another fan angle, another face radius, a linear probe, or a declared spacing its own fan
    contradicts: refused, naming the target and the calibration."""
    from dataclasses import replace

    from planecal.imaging.transfer import TargetImages, transfer_calibration
    from planecal.simulate.config import load_config
    from planecal.simulate.probe import ProbeModel, display_spacing

    _, out = at_130
    im = out.imaging

    def target_of(over, spacing_factor=1.0):
        cfg = load_config({"scanner": {"fit_depth": True}, "probe": {"depth_mm": 90.0}, **over})
        m = ProbeModel.from_config(cfg)
        s = (display_spacing(cfg) * spacing_factor,) * 2
        return TargetImages("the target", estimate_scan_geometry(m.fan_mask(), s), m.image_size, s, 90.0)

    def refused(target):
        with pytest.raises(DatasetError) as e:
            transfer_calibration(out.calibration, im.geometry, target, source_image_size=im.image_size,
                                 source_nominal_spacing_mm=im.nominal_spacing_mm, source_depth_mm=im.depth_mm,
                                 source_name="cal.json")
        assert str(e.value).startswith("the target") and "cal.json" in str(e.value)
        return str(e.value)

    assert "opens" in refused(target_of({"probe": {"depth_mm": 90.0, "fan_angle_deg": 50.0}}))
    assert "from the apex" in refused(target_of({"probe": {"depth_mm": 90.0, "radius_mm": 40.0}}))
    assert "zooms" in refused(target_of({}, spacing_factor=1.05))
    lin = TargetImages("the target", ScanGeometry("linear", np.array([0.2, 0.2]), face_row=-0.5), (640, 480), (0.2, 0.2), 90.0)
    assert "linear" in refused(lin) and "curvilinear" in refused(lin)
    ok = target_of({})
    transfer_calibration(out.calibration, im.geometry, replace(ok), source_image_size=im.image_size,
                         source_nominal_spacing_mm=im.nominal_spacing_mm, source_depth_mm=im.depth_mm)


def test_planecal_transfer_writes_the_three_files(at_130, tmp_path, capsys):
    """planecal transfer CAL.json --to FOLDER --out OUT.json: OUT.json, OUT_plus.xml, OUT_ImageToProbe.tfm
    for the target's depth, saying what was assumed; the matrix in the XML is the document's
    calibration for the imaging medium at that depth."""
    from planecal.cli import main
    from planecal.io.calibration_document import write_calibration
    from planecal.io.plus_xml import read_plus_transform
    from planecal.simulate.tracked import write_tracked_session

    _, out = at_130
    write_calibration(tmp_path / "cal.json", out, dataset="echo", sequence="single_plane")
    folder = write_tracked_session(tmp_path / "at90", seed=3, n_frames=2,
                                   config={"probe": {"depth_mm": 90.0}, "scanner": {"fit_depth": True}})
    status = main(["transfer", str(tmp_path / "cal.json"), "--to", str(folder), "--out", str(tmp_path / "at90.json")])
    text = capsys.readouterr()
    assert status == 0, text.err
    doc = json.loads((tmp_path / "at90.json").read_text())
    assert doc["media"]["imaging_medium"]["depth_mm"] == 90.0 and doc["transfer"]["to_depth_mm"] == 90.0
    assert "assumed: the scanner's nominal spacing is right in ratio" in text.out
    xml = (tmp_path / "at90_plus.xml").read_text()
    np.testing.assert_allclose(read_plus_transform(xml), doc["media"]["imaging_medium"]["matrix"], atol=1e-9)
    assert (tmp_path / "at90_ImageToProbe.tfm").is_file()
    _, truth, model = _depth(90.0)
    assert fan_rms(Calibration.from_dict(doc["media"]["imaging_medium"]), truth, model) < 0.6


def test_implausible_imaging_speed_is_refused_before_any_work(tmp_path, capsys):
    from planecal.cli import main

    with pytest.raises(SystemExit) as e:
        main(["calibrate", str(tmp_path), "--imaging-speed", "1.54"])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1
    assert "--imaging-speed" in err[0] and "1.54" in err[0] and "km/s" in err[0]


def test_the_calibration_mediums_speed_is_a_declared_number_with_its_sensitivity(exact, exact_outcomes):
    """The water's speed declared 1 % high (the echoes simulated at 1482 m/s): the exported calibration
    moves from the truth by what the document's sensitivity states for a 1 % error (within 10 %),
    and the speed is listed among the numbers the calibration depends on, not as unused."""
    from dataclasses import replace

    sens = exact_outcomes["scan_geometry"].sensitivity
    entry = next(e for e in sens["numbers"] if e["number"] == "speed_of_sound_m_s.calibration_medium")
    assert "speed_of_sound_m_s.calibration_medium" not in [e["number"] for e in sens["not_used"]]
    wrong = replace(exact.meas, speeds={**exact.meas.speeds, "calibration_medium": WATER * 1.01})
    out = calibrate_sequence(wrong, options=GEOMETRY)
    from planecal.trust.metric import image_grid

    g = image_grid(exact.model.image_size)
    moved = np.sqrt(np.mean(np.sum((out.exported.image_to_marker(g) - exact.truth_scanner.image_to_marker(g)) ** 2, 1)))
    assert moved == pytest.approx(entry["moves_mm"]["rms"], rel=0.1)
    assert 0.3 < moved < 2.0


def test_the_plane_tests_allowance_is_what_the_model_misfits(monkeypatch):
    """A floor declared 1.2 mm too far (d - 1.2 mm), low-noise echoes, 8 sessions (seeds 7420-7427):
    the scan-geometry model, whose misfit is gone, tests the plane with a 0.3 mm allowance (the
    phantom pose's shared error) and catches it (measured 7 of 8); the 8-DOF model's 1 mm allowance,
    with its misfit moving the free plane 0.3 mm the other way, hides it (0 of 8); with the old
    allowance forced back onto the scan-geometry model (the fix switched off) it goes unseen (0 of 8);
    the right numbers are never contradicted."""
    import planecal.estimation.procedure as procedure

    def caught(offset, options):
        n = 0
        for seed in range(7420, 7428):
            s = echo_session(30, seed, point_noise_px=0.2, track_noise_mm=0.02, plane_offset_mm=offset)
            planes = calibrate_sequence(s.meas, declared=s.declared, options=options).diagnostics["consistency"]["planes"]
            n += planes["contradicted"]
        return n

    assert caught(-1.2, GEOMETRY) >= 6
    assert caught(-1.2, AFFINE) <= 1
    assert caught(0.0, GEOMETRY) == 0
    monkeypatch.setattr(procedure, "plane_test_allowance", lambda imaging: 1.0)
    assert caught(-1.2, GEOMETRY) <= 1
