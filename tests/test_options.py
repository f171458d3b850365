"""Options objects: one per configuration section, defaults from the schema only.

Every caller (the pipeline's rule scripts, ``planecal calibrate``) builds its calibration options
with :meth:`CalibrationOptions.from_config` from the same configuration sections, so the
all-frame calibration, the trials, the error budget and the methods study calibrate alike.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from planecal.errors import ConfigError
from planecal.estimation.options import CalibrationOptions, RansacOptions
from planecal.options import Options, config_schema, section
from planecal.unknown_plane.options import PlaneUnknownOptions

REPO = Path(__file__).resolve().parents[1]


def _config():
    return yaml.safe_load((REPO / "config" / "config.yaml").read_text())


def test_the_default_config_is_the_schemas_defaults():
    """``planecal calibrate`` (no config: the schema's defaults) and the pipeline (the default
    config) calibrate alike."""
    cfg = _config()
    assert CalibrationOptions.from_config(cfg) == CalibrationOptions()
    assert PlaneUnknownOptions.from_config(cfg) == PlaneUnknownOptions()


def test_defaults_come_from_the_schema():
    props = config_schema()["properties"]["ransac"]["properties"]
    assert RansacOptions().threshold_px == props["threshold_px"]["default"]
    assert RansacOptions().to_dict() == {k: v["default"] for k, v in props.items()}


def test_unknown_key_names_the_nearest_valid_one():
    with pytest.raises(ConfigError, match=r"ransac: unknown key 'treshold_px'; did you mean 'threshold_px'\?"):
        CalibrationOptions.from_config({"ransac": {"treshold_px": 3.0}})
    with pytest.raises(ConfigError, match=r"unknown key 'zzz' \(valid keys"):
        RansacOptions().replace(zzz=1)


def test_a_class_and_its_schema_section_cannot_disagree():
    with pytest.raises(TypeError, match="no schema default for \\['not_a_key'\\]"):
        @section("refine")
        class Bad(Options):
            points: str
            not_a_key: int
    with pytest.raises(TypeError, match="no field for \\['points'\\]"):
        @section("refine")
        class Missing(Options):
            pass


def test_every_calibrating_rule_script_builds_its_options_alike():
    """Each rule script that calibrates builds CalibrationOptions from its rule's
    ``calibration`` param, and the rule gives it from ``calibration_config()``."""
    callers = ("calibrate_all_sequences(", "dataset_trials(", "dataset_methods(", "error_budget_rows(",
               "budget_base_trials(")
    calibrating = [p for p in sorted((REPO / "scripts").glob("*.py")) if any(c in p.read_text() for c in callers)]
    assert {p.name for p in calibrating} >= {"calibrate_all.py", "trials.py", "methods.py", "error_budget.py",
                                             "error_budget_trials.py"}
    rules = "\n".join(p.read_text() for p in (REPO / "workflow" / "rules").glob("*.smk"))
    blocks = re.split(r"\n(?=rule )", rules)
    for p in calibrating:
        assert "CalibrationOptions.from_config(snakemake.params.calibration)" in p.read_text(), p.name
        mine = [b for b in blocks if f"scripts/{p.name}" in b]
        assert mine, p.name
        for b in mine:
            assert "calibration=calibration_config()" in b, p.name


def test_an_entry_of_a_list_section_has_its_required_keys_and_the_schemas_defaults():
    """``section("temporal[]")``: one entry of the ``temporal`` list; its required keys have no
    default (a missing one is named), the others take the schema's."""
    from planecal.pipeline.datasets import TemporalOptions
    from planecal.temporal.lag import DEFAULT_MAX_LAG_S

    item = config_schema()["properties"]["temporal"]["items"]
    entry = TemporalOptions.from_config({"name": "a", "video": "v.mha", "tracker": "t.mha"})
    assert entry.transform is None and entry.max_lag_s == item["properties"]["max_lag_s"]["default"] == DEFAULT_MAX_LAG_S
    with pytest.raises(ConfigError, match=r"temporal\[2\]: missing key 'video' \(required: name, video, tracker\)"):
        TemporalOptions.from_config({"name": "a", "tracker": "t.mha"}, where="temporal[2]")
    with pytest.raises(ConfigError, match=r"unknown key 'max_lag'; did you mean 'max_lag_s'"):
        TemporalOptions.from_config({"name": "a", "video": "v", "tracker": "t", "max_lag": 1.0})
    with pytest.raises(TypeError, match=r"no schema default for \['seed'\]"):  # required only where the schema says so
        @section("temporal[]")
        class Bad(Options):
            name: str
            video: str
            tracker: str
            transform: str
            max_lag_s: float
            seed: int


def test_smk_files_read_no_defaults_and_scripts_build_options():
    """The defaults live in the schema only: no ``.get(key, default)`` in the workflow's rules;
    the rule scripts turn their params into options objects (``XOptions.from_config``)."""
    for p in [REPO / "Snakefile", *(REPO / "workflow" / "rules").glob("*.smk")]:
        assert not re.search(r"\.get\(", p.read_text()), p.name
    readers = {"trials.py": "TrialsOptions", "report.py": "ReportOptions", "evaluate.py": "EvaluationOptions",
               "rerun_log.py": "RerunOptions", "debug_recording.py": "RerunOptions", "track.py": "TrackingOptions",
               "temporal.py": "TemporalOptions", "error_budget.py": "ErrorBudgetOptions"}
    for script, cls in readers.items():
        assert f"{cls}.from_config(snakemake.params." in (REPO / "scripts" / script).read_text(), script
