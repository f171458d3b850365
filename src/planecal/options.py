"""Options objects: one frozen dataclass per configuration section, defaults from the schema.

Every configuration key, its default and its description live in one place: the pipeline's
configuration schema, ``planecal/schemas/config.schema.yaml`` (``workflow/schemas/`` links to
it). An options class declares its section with :func:`section` and lists the keys as typed
fields without values; the decorator takes each field's default from the schema, so that
``RansacOptions()`` is the configuration's defaults and ``RansacOptions(threshold_px=2.0)``
changes one of them. :meth:`Options.from_config` builds one from a configuration mapping and
refuses an unknown key, naming the nearest valid one.

Examples
--------
>>> from planecal.estimation.options import RansacOptions
>>> RansacOptions().threshold_px
4.0
>>> RansacOptions.from_config({"treshold_px": 2.0})
Traceback (most recent call last):
...
planecal.errors.ConfigError: ransac: unknown key 'treshold_px'; did you mean 'threshold_px'? (valid keys: threshold_px, confidence, min_iterations, max_iterations, seed, batch_size, local_optimization)
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
from importlib import resources
from typing import Any, ClassVar

import yaml

from planecal.errors import ConfigError

CONFIG_SCHEMA = "schemas/config.schema.yaml"


def config_schema_path():
    """The configuration schema inside the installed package (a ``Traversable``)."""
    return resources.files("planecal").joinpath(CONFIG_SCHEMA)


@functools.cache
def config_schema() -> dict:
    """The configuration schema as a dict (read once; through libyaml when PyYAML has it: every
    pipeline job reads it, and the pure-Python parser takes a tenth of a second)."""
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # the same resolver and constructors
    return yaml.load(config_schema_path().read_text(encoding="utf-8"), Loader=loader)


def section_schema(name: str) -> dict:
    """The schema of a top-level section; ``"name[]"``: of one entry of a list section
    (e.g. ``"temporal[]"``, one pair of PLUS streams)."""
    props = config_schema()["properties"]
    key, entry = (name[:-2], True) if name.endswith("[]") else (name, False)
    if key not in props or (entry and "items" not in props[key]):
        raise KeyError(f"the configuration schema has no section {name!r}")
    return props[key]["items"] if entry else props[key]


def section_properties(name: str) -> dict:
    """``properties`` of a section of the configuration schema (``{key: schema}``; see
    :func:`section_schema` for the names)."""
    return section_schema(name).get("properties", {})


def nearest_key(key: str, valid) -> str | None:
    """The valid key closest to a misspelt one, or None when none is close."""
    match = difflib.get_close_matches(str(key), [str(v) for v in valid], n=1, cutoff=0.6)
    return match[0] if match else None


def unknown_key_message(where: str, key: str, valid) -> str:
    """``"<where>: unknown key 'x'; did you mean 'y'? (valid keys: ...)"``."""
    valid = list(valid)
    near = nearest_key(key, valid)
    hint = f"; did you mean '{near}'?" if near else ""
    return f"{where}: unknown key '{key}'{hint} (valid keys: {', '.join(valid)})"


def _frozen(value):
    """Schema defaults as immutable values (lists become tuples)."""
    if isinstance(value, list):
        return tuple(_frozen(v) for v in value)
    return value


class Options:
    """Base of the options classes (see :func:`section`)."""

    SECTION: ClassVar[str] = ""

    @classmethod
    def from_config(cls, values=None, *, where: str | None = None):
        """Build from a configuration section (a mapping of key to value).

        Missing keys take the schema's default; an unknown key raises
        :class:`~planecal.errors.ConfigError` naming ``where`` (default: the section), the key and
        the nearest valid key, and so does a missing required key (entries of list sections).
        """
        values = dict(values or {})
        fields = dataclasses.fields(cls)
        names = [f.name for f in fields]
        for key in values:
            if key not in names:
                raise ConfigError(unknown_key_message(where or cls.SECTION, key, names))
        absent = [f.name for f in fields if f.default is dataclasses.MISSING and f.name not in values]
        if absent:
            raise ConfigError(f"{where or cls.SECTION}: missing key '{absent[0]}' (required: "
                              f"{', '.join(f.name for f in fields if f.default is dataclasses.MISSING)})")
        return cls(**{k: _frozen(v) for k, v in values.items()})

    def to_dict(self) -> dict:
        """The options as a JSON-ready dict (tuples as lists)."""
        def plain(v):
            return [plain(x) for x in v] if isinstance(v, tuple) else v
        return {f.name: plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def replace(self, **changes):
        """A copy with some options changed (unknown names refused)."""
        names = {f.name for f in dataclasses.fields(self)}
        for key in changes:
            if key not in names:
                raise ConfigError(unknown_key_message(self.SECTION, key, names))
        return dataclasses.replace(self, **changes)


def section(name: str):
    """Class decorator: a frozen dataclass of the schema section ``name``, defaults from the schema.

    Every annotated field must be a key of the section with a ``default``, or a key the section
    lists as ``required`` (a field without a default: declare those first); a key of the
    section that is not a field is an error too (both at import time: the schema and the class
    cannot drift apart). ``name`` may be ``"section[]"``: one entry of a list section.
    """

    def decorate(cls):
        schema = section_schema(name)
        props = schema.get("properties", {})
        required = set(schema.get("required", []))
        own = [k for k in cls.__dict__.get("__annotations__", {}) if not k.isupper() and k != "SECTION"]
        missing = [k for k in own if "default" not in props.get(k, {}) and not (k in props and k in required)]
        extra = [k for k in props if k not in own]
        if missing or extra:
            raise TypeError(f"{cls.__name__}: schema section {name!r} and fields disagree: "
                            f"no schema default for {missing}, no field for {extra}")
        for k in own:
            if "default" in props[k]:
                setattr(cls, k, _frozen(props[k]["default"]))
        cls.SECTION = name
        return dataclasses.dataclass(frozen=True)(cls)

    return decorate


def schema_default(section_name: str, key: str) -> Any:
    """The schema's default of one key (for values that are not in an options class)."""
    return _frozen(section_properties(section_name)[key]["default"])
