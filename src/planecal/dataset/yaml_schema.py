"""Reading ``dataset.yaml`` and validating it against the JSON schema, with messages that
name the field and what was expected."""

from __future__ import annotations

import json
import re
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from planecal.errors import DatasetError

# --------------------------------------------------------------------------- YAML
# libyaml's parser when PyYAML has it (its wheels do): a simulated session's ground_truth.yaml
# (150 kB) parses in 0.1 s instead of 1.3 s, in every job and test that reads it; the resolver and
# the constructors below are the same Python code either way, so the documents are the same
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _Loader(_SAFE_LOADER):
    """SafeLoader that also reads YAML 1.2 floats such as ``1e-3`` and ``2E5`` as numbers
    (PyYAML's YAML 1.1 resolver needs a dot: it would read ``1e-3`` as a string)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def _construct_mapping_once(loader, node, deep=False):
    """A mapping whose keys are unique: PyYAML would silently keep the last of two equal keys."""
    seen = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        line = key_node.start_mark.line + 1
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} on lines {seen[key]} and {line} (a key may appear once per mapping)",
                key_node.start_mark)
        seen[key] = line
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_Loader.construct_mapping = _construct_mapping_once


def load_yaml(path: Path, error=DatasetError) -> Any:
    """Parse a YAML file; a syntax error, a duplicate key or a missing file raises ``error``
    (:class:`DatasetError` by default)."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: file not found")
    try:
        with open(path, encoding="utf-8") as fh:
            return yaml.load(fh, Loader=_Loader)
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read: {exc}") from None


def non_finite_numbers(value: Any, parts: tuple = ()) -> list[tuple[str, float]]:
    """Every NaN or infinite number in a parsed YAML document, as ``(field path, value)``.

    YAML reads ``.nan`` and ``.inf`` as floats, and JSON-schema bounds do not exclude them
    (every comparison with NaN is false), so they are looked for here.
    """
    import math

    if isinstance(value, dict):
        return [hit for k, v in value.items() for hit in non_finite_numbers(v, (*parts, k))]
    if isinstance(value, list):
        return [hit for k, v in enumerate(value) for hit in non_finite_numbers(v, (*parts, k))]
    if isinstance(value, float) and not math.isfinite(value):
        return [(_field_path(parts), value)]
    return []


# --------------------------------------------------------------------------- schema
@lru_cache(maxsize=1)
def schema() -> dict:
    """The dataset JSON schema (Draft 2020-12) shipped inside the package."""
    text = resources.files("planecal").joinpath("schemas/dataset.schema.json").read_text(encoding="utf-8")
    return json.loads(text)


def _field_path(parts) -> str:
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out or "(top level)"


def _describe_expected(sub: dict) -> str:
    """A short phrase for what a (sub)schema expects, e.g. 'a number > 0'."""
    sub = _resolve(sub)
    if "const" in sub:
        return f"{sub['const']!r}"
    if "enum" in sub:
        return "one of " + ", ".join(repr(v) for v in sub["enum"])
    t = sub.get("type")
    if isinstance(t, list):
        return " or ".join(_article(x) for x in t)
    if t == "number" or t == "integer":
        s = _article(t)
        if "exclusiveMinimum" in sub:
            s += f" > {sub['exclusiveMinimum']}"
        elif "minimum" in sub:
            s += f" >= {sub['minimum']}"
        return s
    if t == "array":
        n_min, n_max = sub.get("minItems"), sub.get("maxItems")
        items = _describe_expected(sub.get("items", {})) if "items" in sub else "values"
        if n_min is not None and n_min == n_max:
            return f"a list of {n_min} x {items}"
        if n_min:
            return f"a list of at least {n_min} x {items}"
        return f"a list of {items}"
    if t == "object":
        return "a mapping"
    if t == "string":
        return "a string" + (f" matching {sub['pattern']}" if "pattern" in sub else "")
    if "oneOf" in sub:
        return " or ".join(_describe_expected(s) for s in sub["oneOf"])
    return "a valid value"


def _article(t: str) -> str:
    return {"integer": "an integer", "number": "a number", "string": "a string", "array": "a list",
            "object": "a mapping", "boolean": "true/false", "null": "null"}.get(t, t)


def _resolve(sub: dict) -> dict:
    while isinstance(sub, dict) and "$ref" in sub:
        ref = sub["$ref"]
        assert ref.startswith("#/$defs/")
        sub = schema()["$defs"][ref[len("#/$defs/"):]]
    return sub


def describe_value(value) -> str:
    if isinstance(value, (dict, list)):
        s = json.dumps(value, default=str)
        return s if len(s) < 60 else s[:57] + "..."
    return repr(value)


def _schema_message(err) -> str:
    """Translate one jsonschema error into 'field: expected ..., got ...'."""
    path = list(err.absolute_path)
    v = err.validator
    if v == "additionalProperties":
        from planecal.options import nearest_key

        allowed = list(err.schema.get("properties", {}))
        extra = [k for k in err.instance if k not in allowed] if isinstance(err.instance, dict) else []
        hints = [f"{e!r}" + (f" (did you mean {near!r}?)" if (near := nearest_key(e, allowed)) else "") for e in extra]
        return (f"{_field_path(path)}: unknown field {', '.join(hints)}"
                + (f"; allowed: {', '.join(allowed)}" if allowed else ""))
    if v == "required":
        missing = re.findall(r"'([^']+)' is a required property", err.message)
        return f"{_field_path(path)}: missing required field {', '.join(repr(m) for m in missing) or err.message}"
    if v == "propertyNames":
        return (f"{_field_path(path)}: invalid name {err.instance!r}: expected letters, digits, '_', '.', '-'"
                " (not starting with '.' or '-')")
    if v in ("minItems", "maxItems"):
        n = len(err.instance) if isinstance(err.instance, list) else "?"
        return f"{_field_path(path)}: expected {_describe_expected(err.schema)}, got {n} item(s): {describe_value(err.instance)}"
    if v in ("minProperties",):
        return f"{_field_path(path)}: expected at least {err.validator_value} entry, got none"
    if v == "const":
        return f"{_field_path(path)}: expected {err.validator_value!r}, got {describe_value(err.instance)}"
    return f"{_field_path(path)}: expected {_describe_expected(err.schema)}, got {describe_value(err.instance)}"


def validate_schema(raw: Any, file: Path) -> None:
    import jsonschema

    validator = jsonschema.Draft202012Validator(schema())
    errors = sorted(validator.iter_errors(raw), key=lambda e: (list(map(str, e.absolute_path)), e.validator))
    if not errors:
        return
    # A misspelt field is also a missing one ('ultrasund' for 'ultrasound'): say the misspelling only.
    from planecal.options import nearest_key

    meant: dict[tuple, set] = {}
    for e in errors:
        if e.validator == "additionalProperties" and isinstance(e.instance, dict):
            allowed = list(e.schema.get("properties", {}))
            meant.setdefault(tuple(e.absolute_path), set()).update(
                nearest_key(k, allowed) for k in e.instance if k not in allowed)

    def explained(e) -> bool:
        missing = re.findall(r"'([^']+)' is a required property", e.message)
        return e.validator == "required" and bool(missing) and set(missing) <= meant.get(tuple(e.absolute_path), set())

    errors = [e for e in errors if not explained(e)]
    # For a failed oneOf, report the branch that came closest instead of "is not valid under".
    msgs = []
    for e in errors:
        if e.validator == "oneOf" and e.context:
            best = jsonschema.exceptions.best_match(e.context)
            msgs.append(_schema_message(best) if best.validator != "const" else _schema_message(e))
        else:
            msgs.append(_schema_message(e))
    msgs = list(dict.fromkeys(msgs))
    more = f"\n  ... and {len(msgs) - 8} more" if len(msgs) > 8 else ""
    raise DatasetError(f"{file}: invalid dataset:\n  " + "\n  ".join(msgs[:8]) + more)
