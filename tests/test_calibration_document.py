"""docs/calibration_document.md documents every key that io.calibration_document writes."""

import re
from pathlib import Path

import numpy as np

from planecal import Calibration
from planecal.estimation.outcome import CalibrationOutcome
from planecal.io.calibration_document import calibration_document

DOC = Path(__file__).resolve().parents[1] / "docs" / "calibration_document.md"


def _outcome(**kw):
    cal = Calibration(np.eye(3), [1.0, 2.0, 3.0], (0.3, 0.25))
    return CalibrationOutcome(cal, np.eye(8) * 1e-4, 0.5, 4.0, [0, 1, 2, 3, 4], [0, 1, 2, 3], [(0, 0, 0), (1, 0, 0)],
                              100, 12, **kw)


def test_every_written_key_is_documented():
    text = DOC.read_text()
    # top-level keys: the table rows before the sections that describe nested objects
    top = text[: text.index("### `diagnostics`")]
    documented = set(re.findall(r"^\| `([a-z_]+)` \|", top, flags=re.M))
    documented |= set(re.findall(r"^### `([a-z_]+)`", text, flags=re.M))
    from planecal.imaging.model import ImagingModel
    from planecal.scan_geometry import ScanGeometry

    unknown_plane = {"method": "unknown_plane", "plane": [0, 0, 1, 0], "residuals": {}, "source": {}, "frame_residuals": [],
                     "line_timing": {}, "transfer": {}}
    imaging = ImagingModel("scan_geometry", ScanGeometry("linear", np.array([0.3, 0.25]), face_row=0.0), 1540.0, 1482.0,
                           1540.0, (640, 480), 130.0, (0.3, 0.25))
    doc = calibration_document(_outcome(diagnostics={"x": 1}, uncertainty={"method": "m"}, sensitivity={"numbers": []},
                                        imaging=imaging),
                               dataset="d", sequence="s", kind="single_plane", extra=unknown_plane)
    missing = set(doc) - documented
    assert not missing, f"keys written but not described in {DOC.name}: {sorted(missing)}"
    stale = documented - set(doc)
    assert not stale, f"keys described in {DOC.name} but never written: {sorted(stale)}"


def test_document_round_trips():
    out = _outcome(warnings=("w",), sensitivity={"numbers": [{"number": "markers.probe.square_mm"}]})
    doc = calibration_document(out, dataset="d", sequence="s")
    back = CalibrationOutcome.from_dict(doc)
    np.testing.assert_array_equal(back.calibration.matrix, out.calibration.matrix)
    assert back.inliers == out.inliers and back.warnings == out.warnings
    assert back.sensitivity == out.sensitivity


def test_units_are_units_and_the_docs_state_them():
    """``units`` names a unit per key (it said ``"rotation": "marker_from_probe"``, a frame), and
    docs/calibration_document.md shows exactly what is written."""
    import json

    from planecal.io.calibration_document import UNITS

    doc = calibration_document(_outcome(), dataset="d", sequence="s")
    row = next(line for line in DOC.read_text().splitlines() if line.startswith("| `units` |"))
    assert json.loads(re.search(r"`(\{.*?\})`", row).group(1)) == doc["units"] == UNITS
    assert doc["units"]["rotation"].startswith("1 ") and doc["units"]["translation"] == "mm"
    assert "rad" in doc["units"]["std"] and "marker_from" not in json.dumps(doc["units"])
