"""Numbers declared as measured: ``square_tolerance_mm`` on a board, ``plane_tolerance`` on a plane
phantom. Loaded into the dataset and the declared geometry; refused with the field named when
they cannot be right; never written by the simulator (it writes what a user would type)."""

from __future__ import annotations

import pytest
import yaml
from builders import valid_doc, write_dataset

from planecal import dataset as pds
from planecal.errors import DatasetError


def _load(tmp_path, mutate):
    doc = valid_doc()
    mutate(doc)
    return pds.load(write_dataset(tmp_path / "ds", doc))


def _refused(tmp_path, mutate, *fragments):
    with pytest.raises(DatasetError) as exc:
        _load(tmp_path, mutate)
    for frag in fragments:
        assert frag in str(exc.value), f"{frag!r} not in: {exc.value}"


def test_measured_values_and_tolerances_are_loaded(tmp_path):
    def m(d):
        d["markers"]["floor"].update(square_mm=14.93, square_tolerance_mm=0.011)
        d["phantoms"]["floor"]["plane_tolerance"] = {"offset_mm": 0.2, "normal_deg": 0.1}
        d["phantoms"]["wedge"]["plane_tolerance"] = [{"offset_mm": 0.3}, {"normal_deg": 0.2}, {"offset_mm": 0.1, "normal_deg": 0.1}]

    ds = _load(tmp_path, m)
    assert ds.markers["floor"].square_mm == 14.93 and ds.markers["floor"].square_tolerance_mm == 0.011
    assert ds.markers["probe"].square_tolerance_mm is None  # nominal
    assert ds.phantoms["floor"].plane_tolerances == ((0.2, 0.1),)
    assert ds.phantoms["wedge"].plane_tolerances == ((0.3, None), (None, 0.2), (0.1, 0.1))
    assert ds.phantoms["wires"].plane_tolerances is None


def test_impossible_tolerances_are_refused_naming_the_field(tmp_path):
    _refused(tmp_path, lambda d: d["markers"]["probe"].update(square_tolerance_mm=1.0),
             "markers.probe.square_tolerance_mm", "below a tenth of the square")
    _refused(tmp_path, lambda d: d["markers"]["probe"].update(square_tolerance_mm=0),
             "markers.probe.square_tolerance_mm", "> 0")
    _refused(tmp_path, lambda d: d["phantoms"]["wedge"].update(plane_tolerance=[{"offset_mm": 0.3}]),
             "phantoms.wedge.plane_tolerance", "a list of 3", "got a list of 1")
    _refused(tmp_path, lambda d: d["phantoms"]["floor"].update(plane_tolerance={"offset_mm": 0.2, "tilt": 1}),
             "phantoms.floor.plane_tolerance")
    _refused(tmp_path, lambda d: d["phantoms"]["floor"].update(plane_tolerance={"normal_deg": 15}),
             "phantoms.floor.plane_tolerance.normal_deg", "below 10 deg")
    _refused(tmp_path, lambda d: d["phantoms"]["wires"].update(plane_tolerance={"offset_mm": 0.2}),
             "phantoms.wires.plane_tolerance", "without 'planes'")


def test_the_simulator_writes_the_nominal_printed_sizes(tiny_session):
    """What a user would type: the printed sizes, not declared as measured."""
    text = (tiny_session / "dataset.yaml").read_text()
    raw = yaml.safe_load(text)
    assert not any("square_tolerance_mm" in b for b in raw["markers"].values())
    assert not any("plane_tolerance" in p for p in raw["phantoms"].values())
    assert "nominal printed" in text.splitlines()[1] and "square_tolerance_mm" in text.splitlines()[1]
    ds = pds.load(tiny_session)
    assert all(b.square_tolerance_mm is None for b in ds.markers.values())
