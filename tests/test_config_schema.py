"""The pipeline's defaults live in one place: workflow/schemas/config.schema.yaml.

Every key there has a ``default:`` and a ``description:``; snakemake's ``validate`` fills the
defaults in, so an empty configuration becomes the shipped ``config/config.yaml``; the
library takes its defaults from the same schema (``planecal.options``), so it has no copies.
"""

from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
SCHEMA = REPO / "workflow" / "schemas" / "config.schema.yaml"


def _properties(schema, path=""):
    """(dotted key, subschema, required by its parent) for every property, recursively."""
    required = set(schema.get("required", []))
    for key, sub in schema.get("properties", {}).items():
        yield f"{path}{key}", sub, key in required
        yield from _properties(sub, f"{path}{key}.")
        if "items" in sub:
            yield from _properties(sub["items"], f"{path}{key}[].")


def test_every_key_has_a_default_and_a_description():
    schema = yaml.safe_load(SCHEMA.read_text())
    keys = list(_properties(schema))
    assert len(keys) > 20
    for key, sub, required in keys:
        assert sub.get("description"), f"{key}: no description in {SCHEMA.name}"
        # the required fields of a list entry (a simulated session's name and seed) have none
        assert required or "default" in sub, f"{key}: no default in {SCHEMA.name}"


# Keys whose shipped value is a choice of the default study, not the default: the temporal
# calibration of the vendored water-tank recording (by default no temporal jobs, so that a
# configuration elsewhere does not ask for files it does not have).
STUDY_CHOICES = {"temporal"}


def test_the_shipped_config_holds_the_defaults():
    """An empty configuration and the shipped one validate to the same values (but for the
    study's choices): config/config.yaml spells out defaults, it does not change them."""
    from snakemake.utils import validate

    cfg = {}
    validate(cfg, str(SCHEMA))
    shipped = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    assert set(shipped) <= set(cfg)
    validate(shipped, str(SCHEMA))
    assert {k: v for k, v in cfg.items() if k not in STUDY_CHOICES} == {k: v for k, v in shipped.items() if k not in STUDY_CHOICES}
    assert cfg["temporal"] == []


def test_invalid_value_is_refused():
    from snakemake.exceptions import WorkflowError
    from snakemake.utils import validate

    with pytest.raises(WorkflowError, match="count"):
        validate({"trials": {"count": 0}}, str(SCHEMA))


def test_the_schemas_ship_in_the_package():
    """``planecal.options`` reads the configuration schema at import: a wheel without it would
    not import. Every file of ``src/planecal/schemas/`` matches a ``package-data`` glob."""
    import fnmatch
    import tomllib

    globs = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["planecal"]
    src = REPO / "src" / "planecal"
    for p in (src / "schemas").iterdir():
        rel = p.relative_to(src).as_posix()
        assert any(fnmatch.fnmatch(rel, g) for g in globs), f"{rel} is not in [tool.setuptools.package-data]"
