"""The 3D Slicer transform file: read back by SimpleITK (ITK's own reader, which Slicer uses),
it maps points exactly as planecal's calibration after the stated conversions: pixels to the
image frame, RAS <-> LPS (F = diag(-1, -1, 1)), and ITK's resampling (from-parent) direction."""

import numpy as np
import SimpleITK as sitk  # the test extra installs it: a missing reader is a failure, not a skip

from planecal import Calibration
from planecal.geometry import rotvec_to_matrix
from planecal.io.slicer import read_slicer_transform, slicer_path, write_slicer_transform

F = np.diag([-1.0, -1.0, 1.0])


def _calibration(seed=3):
    rng = np.random.default_rng(seed)
    return Calibration(rotvec_to_matrix(rng.normal(size=3)), rng.uniform(-50, 120, 3), (0.1195, 0.1136))


def test_simpleitk_reads_the_file_as_probe_to_image_in_lps(tmp_path):
    cal = _calibration()
    path = write_slicer_transform(tmp_path / "ImageToProbe.tfm", cal.matrix)
    T = sitk.ReadTransform(str(path))
    assert T.GetDimension() == 3
    R, t, (ax, ay) = cal.rotation, cal.translation, cal.scale
    for u, v in [(0.0, 0.0), (487.0, 0.0), (0.0, 355.0), (243.5, 177.25), (487.0, 355.0)]:
        x_probe = R @ np.array([ax * u, ay * v, 0.0]) + t  # planecal's model, not its matrix
        # Slicer: the image frame is the pixel grid (PLUS MF, spacing 1); ITK holds LPS and maps
        # the parent (Probe) into the child (Image): the resampling transform
        img_lps = np.array(T.TransformPoint(tuple(F @ x_probe)))
        np.testing.assert_allclose(img_lps, F @ [u, v, 0.0], atol=1e-9)
        # and its inverse is Slicer's to-parent transform, in LPS
        back = np.array(T.GetInverse().TransformPoint(tuple(F @ [u, v, 0.0])))
        np.testing.assert_allclose(F @ back, x_probe, atol=1e-9)


def test_read_back_gives_the_to_parent_ras_matrix(tmp_path):
    cal = _calibration(7)
    path = write_slicer_transform(tmp_path / "x.tfm", cal.matrix)
    np.testing.assert_allclose(read_slicer_transform(path), cal.matrix, atol=1e-12)
    # the same through SimpleITK's parameters (matrix row by row, then translation; centre 0)
    T = sitk.AffineTransform(sitk.ReadTransform(str(path)))
    A = np.eye(4)
    A[:3, :3] = np.reshape(T.GetMatrix(), (3, 3))
    A[:3, 3] = T.GetTranslation()
    F4 = np.diag([-1.0, -1.0, 1.0, 1.0])
    np.testing.assert_allclose(F4 @ np.linalg.inv(A) @ F4, cal.matrix, atol=1e-12)


def test_every_calibration_writes_the_slicer_file_beside_the_document(tmp_path):
    from planecal.estimation.outcome import CalibrationOutcome
    from planecal.io.calibration_document import write_calibration

    cal = _calibration(11)
    out = CalibrationOutcome(cal, np.eye(8) * 1e-4, 0.2, 4.0, [0, 1, 2, 3, 4], [0, 1, 2, 3], [(0, 0, 0)], 100, 12)
    write_calibration(tmp_path / "sim_calibration.json", out, dataset="d", sequence="s")
    assert slicer_path(tmp_path / "sim_calibration.json").name == "sim_calibration_ImageToProbe.tfm"
    T = sitk.ReadTransform(str(tmp_path / "sim_calibration_ImageToProbe.tfm"))
    np.testing.assert_allclose(np.array(T.TransformPoint(tuple(F @ cal.translation))), [0, 0, 0], atol=1e-9)
    write_calibration(tmp_path / "c.json", out, dataset="d", sequence="s", tfm_path=tmp_path / "ImageToProbe.tfm")
    assert (tmp_path / "ImageToProbe.tfm").is_file() and not (tmp_path / "c_ImageToProbe.tfm").exists()
