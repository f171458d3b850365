"""Bad input and safety (issue 9): refuse clearly, write only where asked, never a silent
wrong value. One group of tests per item of the issue."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
import yaml
from test_dataset import _valid_doc, write_dataset

from planecal import dataset as pds
from planecal.errors import ConfigError, DatasetError

REPO = Path(__file__).resolve().parents[1]


def _load_mutated(tmp_path, mutate, name="bad"):
    doc = _valid_doc()
    mutate(doc)
    root = write_dataset(tmp_path / name, doc, files_from=_valid_doc())
    return root, lambda: pds.load(root)


# --------------------------------------------------------------------------- 1. output paths
@pytest.mark.parametrize("name", ["../../escape", "/tmp/escape", "a/b", "..", ".", "my data", "caf\u00e9"])
def test_dataset_name_must_be_plain(tmp_path, name):
    root, load = _load_mutated(tmp_path, lambda d: d.update(name=name))
    with pytest.raises(DatasetError) as exc:
        load()
    msg = str(exc.value)
    assert "name:" in msg and "[A-Za-z0-9._-]+" in msg and repr(name) in msg, msg


def test_plain_dataset_names_pass(tmp_path):
    for k, name in enumerate(["sim_default", "plus-water-tank", "v1.2"]):
        root, load = _load_mutated(tmp_path, lambda d, n=name: d.update(name=n), name=f"ok{k}")
        assert load().name == name


# --------------------------------------------------------------------------- 2. permissions
@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_writes_respect_the_umask(tmp_path, umask, mode):
    from planecal.io.atomic import atomic_path, write_json, write_text

    old = os.umask(umask)
    try:
        write_json(tmp_path / "a.json", {"x": 1})
        write_text(tmp_path / "sub" / "b.md", "text")
        with atomic_path(tmp_path / "c.png") as tmp:
            tmp.write_bytes(b"png")
        (tmp_path / "plain.txt").write_text("reference: a normal write")
    finally:
        os.umask(old)
    for f in ("a.json", "sub/b.md", "c.png", "plain.txt"):
        assert stat.S_IMODE((tmp_path / f).stat().st_mode) == mode, f
    assert not [p for p in tmp_path.rglob(".*")], "temporary files left behind"


# --------------------------------------------------------------------------- 3. numbers
@pytest.mark.parametrize("mutate, fragments", [
    (lambda d: d["ultrasound"].update(nominal_spacing_mm=[float("nan"), 0.27]),
     ["ultrasound.nominal_spacing_mm[0]", "finite", "nan"]),
    (lambda d: d["speed_of_sound_m_s"].update(scanner=float("inf")), ["speed_of_sound_m_s.scanner", "finite", "inf"]),
    (lambda d: d["speed_of_sound_m_s"].update(validation_medium=float("inf")), ["speed_of_sound_m_s.validation_medium", "finite"]),
    (lambda d: d["phantoms"]["wires"]["wires"][0].update(point=[0, float("nan"), 0]), ["phantoms.wires.wires[0].point[1]", "finite"]),
    (lambda d: d["speed_of_sound_m_s"].update(scanner=1.54), ["speed_of_sound_m_s.scanner", "1.54", "1000-2500 m/s", "km/s", "1540"]),
    (lambda d: d["speed_of_sound_m_s"].update(calibration_medium=1.482), ["speed_of_sound_m_s.calibration_medium", "km/s", "1482"]),
    (lambda d: d["ultrasound"].update(depth_mm=0.13), ["ultrasound.depth_mm", "0.13", "5-500 mm", "in m?", "130 mm"]),
    (lambda d: d["ultrasound"].update(nominal_spacing_mm=[0.0003, 0.0003]), ["ultrasound.nominal_spacing_mm[0]", "m/px", "0.3 mm/px"]),
    (lambda d: d["markers"]["probe"].update(square_mm=0.01), ["markers.probe.square_mm", "in m?", "10 mm"]),
    (lambda d: d["ultrasound"].update(image_size=[24, 100000]), ["ultrasound.image_size[1]", "100000 px", "16-20000 px"]),
])
def test_implausible_numbers_are_refused(tmp_path, mutate, fragments):
    root, load = _load_mutated(tmp_path, mutate)
    with pytest.raises(DatasetError) as exc:
        load()
    for frag in fragments:
        assert frag in str(exc.value), f"{frag!r} not in: {exc.value}"


def _config(tmp_path, text_edit):
    text = text_edit((REPO / "config" / "config.yaml").read_text())
    p = tmp_path / "config.yaml"
    p.write_text(text)
    return p


def test_config_numbers_must_be_finite(tmp_path):
    from planecal.pipeline_config import check_config_file

    assert check_config_file(REPO / "config" / "config.yaml")["ransac"]["threshold_px"] == 4.0
    p = _config(tmp_path, lambda t: t.replace("threshold_px: 4.0", "threshold_px: .nan"))
    with pytest.raises(ConfigError, match=r"ransac\.threshold_px: expected a finite number, got nan"):
        check_config_file(p)


# --------------------------------------------------------------------------- 4. duplicate keys
def test_duplicate_key_in_dataset_is_refused(tmp_path):
    root = write_dataset(tmp_path / "dup", _valid_doc())
    text = (root / "dataset.yaml").read_text()
    lines = text.splitlines()
    k = next(i for i, line in enumerate(lines) if line.strip().startswith("nominal_spacing_mm"))
    indent = lines[k][: len(lines[k]) - len(lines[k].lstrip())]
    lines.insert(k, f"{indent}nominal_spacing_mm: [0.5, 0.5]")
    (root / "dataset.yaml").write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError) as exc:
        pds.load(root)
    msg = str(exc.value)
    assert "duplicate key 'nominal_spacing_mm'" in msg and f"lines {k + 1} and {k + 2}" in msg, msg
    assert str(root / "dataset.yaml") in msg


def test_duplicate_key_in_config_is_refused(tmp_path):
    from planecal.pipeline_config import check_config_file

    p = _config(tmp_path, lambda t: t.replace("  confidence: 0.999\n", "  confidence: 0.999\n  threshold_px: 9.0\n", 1))
    assert yaml.safe_load(p.read_text())["ransac"]["threshold_px"] == 9.0  # what Snakemake would use
    with pytest.raises(ConfigError, match=r"duplicate key 'threshold_px' on lines \d+ and \d+"):
        check_config_file(p)
