"""Checks of the pipeline's configuration file that Snakemake's own loading misses.

Snakemake reads ``config/config.yaml`` with a YAML loader that keeps the last of two equal
keys, and its JSON-schema validation lets ``.nan`` through every bound (a comparison with NaN
is false). The workflow calls :func:`check_config_file` on each config file before it uses
the config; the library never imports Snakemake.
"""

from __future__ import annotations

from pathlib import Path

from planecal.dataset.yaml_schema import load_yaml, non_finite_numbers
from planecal.errors import ConfigError
from planecal.options import config_schema, unknown_key_message

__all__ = ["check_config_file", "check_config_files"]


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
        On a duplicate key (naming the key and both lines), a NaN or infinite number (naming
        the key), an unknown key (naming the file, the key and the nearest valid one), invalid
        YAML or a missing file.
    """
    path = Path(path)
    cfg = load_yaml(path, error=ConfigError)
    bad = non_finite_numbers(cfg)
    if bad:
        raise ConfigError(f"{path}: {bad[0][0]}: expected a finite number, got {bad[0][1]}")
    unknown_keys(cfg, config_schema(), str(path))
    return cfg if cfg is not None else {}


def unknown_keys(value, schema: dict, file: str, path: str = "") -> None:
    """Refuse a key the schema does not know, in every mapping whose schema lists its
    ``properties`` and allows no others, at any depth (list entries included).

    Raises
    ------
    ConfigError
        ``"<file>: unknown key 'x'; did you mean 'y'? (valid keys: ...)"`` at the top level,
        ``"<file>: ransac: unknown key ..."`` in a section, ``"<file>: temporal[0]: ..."`` in a
        list entry.
    """
    where = f"{file}: {path}" if path else file
    if isinstance(value, dict) and "properties" in schema:
        props = schema["properties"]
        if schema.get("additionalProperties") is False:
            for key in value:
                if key not in props:
                    raise ConfigError(unknown_key_message(where, key, props))
        for key, sub in value.items():
            if key in props:
                unknown_keys(sub, props[key], file, f"{path}.{key}" if path else str(key))
    elif isinstance(value, list) and isinstance(schema.get("items"), dict):
        for k, item in enumerate(value):
            unknown_keys(item, schema["items"], file, f"{path}[{k}]")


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
