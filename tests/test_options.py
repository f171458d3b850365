"""One set of calibration options for every caller: the pipeline's rule scripts and
``planecal calibrate`` get :func:`planecal.procedure.calibrate_sequence`'s options from
:func:`planecal.procedure.options_from_config`, with every config section and the dataset."""

from __future__ import annotations

import ast
import inspect
import re
from pathlib import Path
from types import SimpleNamespace

import yaml

from planecal.competing import CompetingParams
from planecal.procedure import calibrate_sequence, options_from_config

REPO = Path(__file__).resolve().parents[1]
SECTIONS = ("ransac", "refine", "competing_models", "diagnostics")


def _config():
    return yaml.safe_load((REPO / "config" / "config.yaml").read_text())


def test_options_carry_every_section_and_the_dataset():
    cfg = _config()
    ds = SimpleNamespace(ultrasound=SimpleNamespace(nominal_spacing_mm=(0.31, 0.29), image_size=[800, 600]))
    opt = options_from_config(*(cfg[s] for s in SECTIONS), dataset=ds)
    assert set(opt) <= set(inspect.signature(calibrate_sequence).parameters)
    assert opt["nominal_spacing_mm"] == (0.31, 0.29) and opt["image_size"] == (800, 600)
    assert opt["competing"] == CompetingParams.from_config(cfg["competing_models"])
    assert opt["threshold_px"] == cfg["ransac"]["threshold_px"] and opt["refine_points"] == cfg["refine"]["points"]
    assert {k: opt[k] for k in ("tolerance_mm", "tracking_noise_mm", "uncertainty")} == {
        k: cfg["diagnostics"][k] for k in ("tolerance_mm", "tracking_noise_mm", "uncertainty")}


def test_the_default_config_is_the_librarys_defaults():
    """``planecal calibrate`` (library defaults) and the pipeline (default config) agree."""
    cfg = _config()
    opt = options_from_config(*(cfg[s] for s in SECTIONS))
    defaults = {k: p.default for k, p in inspect.signature(calibrate_sequence).parameters.items()}
    competing = opt.pop("competing")
    assert competing == CompetingParams()
    assert opt == {k: defaults[k] for k in opt}


def _uses_options(path: Path) -> bool:
    return "options_from_config" in path.read_text()


def test_every_rule_script_builds_its_options_alike():
    """Each rule script that calibrates passes all four sections and the dataset; its rule
    gives those params (a script missing one would calibrate with other options)."""
    callers = ("calibrate_sequence(", "run_trials(", "estimate_methods(", "run_source(")
    calibrating = [p for p in sorted((REPO / "scripts").glob("*.py")) if any(c in p.read_text() for c in callers)]
    assert {p.name for p in calibrating} >= {"calibrate_all.py", "trials.py", "methods.py", "error_budget.py",
                                             "error_budget_trials.py"}
    rules = "\n".join(p.read_text() for p in (REPO / "workflow" / "rules").glob("*.smk"))
    blocks = re.split(r"\n(?=rule )", rules)
    for p in calibrating:
        assert _uses_options(p), p.name
        calls = [n for n in ast.walk(ast.parse(p.read_text())) if isinstance(n, ast.Call)
                 and getattr(n.func, "id", None) == "options_from_config"]
        assert calls, p.name
        for c in calls:
            assert len(c.args) == 4 and [k.arg for k in c.keywords] == ["dataset"], p.name
        mine = [b for b in blocks if f"scripts/{p.name}" in b]
        assert mine, p.name
        for b in mine:
            for param in ("ransac=", "refine=", "competing=", "diagnostics="):
                assert param in b, (p.name, param)
            assert "dataset=" in b or "unpack(" in b, p.name  # the dataset file (unpack: a dict input)

