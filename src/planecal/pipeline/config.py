"""Checks of the pipeline's configuration file that Snakemake's own loading misses.

Snakemake reads ``config/config.yaml`` with a YAML loader that keeps the last of two equal
keys, its JSON-schema validation lets ``.nan`` through every bound (a comparison with NaN
is false), and its message for a misspelt key is the whole schema (hundreds of lines, without
the file's name). The workflow calls :func:`check_config_file` on each config file before it
validates and uses the config; the library never imports Snakemake.
"""

from __future__ import annotations

from pathlib import Path

from planecal.dataset.yaml_schema import load_yaml, non_finite_numbers
from planecal.errors import ConfigError
from planecal.options import config_schema, unknown_key_message

__all__ = ["check_config_file", "check_config_files", "config_sources"]


def check_config_file(path) -> dict:
    """Parse a pipeline config file strictly and return it.

    Parameters
    ----------
    path : str or Path
        A YAML config file (``config/config.yaml`` or one given with ``--configfile``).

    Returns
    -------
    dict
        The parsed config.

    Raises
    ------
    ConfigError
        On a duplicate key (naming the key and both lines), a key the configuration schema does
        not know (naming the file, the section and the nearest valid key), a NaN or infinite
        number (naming the key), invalid YAML or a missing file.
    """
    path = Path(path)
    cfg = load_yaml(path, error=ConfigError)
    unknown = unknown_keys(cfg, config_schema())
    if unknown:
        where, key, valid = unknown[0]
        more = f" (and {len(unknown) - 1} more unknown key(s))" if len(unknown) > 1 else ""
        raise ConfigError(unknown_key_message(f"{path}: {where}" if where else str(path), key, valid) + more)
    bad = non_finite_numbers(cfg)
    if bad:
        raise ConfigError(f"{path}: {bad[0][0]}: expected a finite number, got {bad[0][1]}")
    unknown_keys(cfg, config_schema(), str(path))
    return cfg if cfg is not None else {}


def unknown_keys(value, schema: dict, where: str = "") -> list[tuple[str, str, list[str]]]:
    """Every mapping key of ``value`` that ``schema`` (JSON schema, objects with
    ``additionalProperties: false``) does not allow, as ``(section, key, valid keys)``.

    Sections are dotted paths (``"ransac"``, ``"simulate[0]"``; ``""`` for the root).
    Alternatives (``oneOf``) are not descended into: Snakemake's validation reports those.
    """
    out = []
    if isinstance(value, dict) and isinstance(schema, dict) and "properties" in schema:
        props = schema["properties"]
        for k, v in value.items():
            if k in props:
                sub = f"{where}.{k}" if where else str(k)
                out += unknown_keys(v, props[k], sub)
            elif schema.get("additionalProperties") is False:
                out.append((where, str(k), list(props)))
    elif isinstance(value, list) and isinstance(schema, dict) and isinstance(schema.get("items"), dict):
        for i, v in enumerate(value):
            out += unknown_keys(v, schema["items"], f"{where}[{i}]")
    return out


def check_config_files(paths) -> None:
    """:func:`check_config_file` on each of the workflow's config files, stopping the workflow
    with one line (the file, the key, what was expected) on the first problem.

    Raises
    ------
    SystemExit
        ``"planecal: config refused: <file>: ..."``: Snakemake prints the message alone, where an
        exception would come with its traceback.
    """
    for path in paths:
        try:
            check_config_file(path)
        except ConfigError as exc:
            raise SystemExit(f"planecal: config refused: {exc}") from None


def config_sources(paths, command_line=None) -> str:
    """Where the workflow's config came from, for messages: the config files (``str`` or
    ``Path``: Snakemake lists a ``--configfile`` as a Path, before the Snakefile's own
    ``config/config.yaml``), then ``--config`` when values were given on the command line.

    Examples
    --------
    >>> from pathlib import Path
    >>> config_sources([Path("mine.yaml"), "config/config.yaml"], {"datasets": ["x"]})
    'mine.yaml, config/config.yaml, --config'
    >>> config_sources([])
    'config'
    """
    names = [str(p) for p in paths]
    if command_line:
        names.append("--config")
    return ", ".join(names) or "config"
