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

__all__ = ["check_config_file"]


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
        the key), invalid YAML or a missing file.
    """
    path = Path(path)
    cfg = load_yaml(path, error=ConfigError)
    bad = non_finite_numbers(cfg)
    if bad:
        raise ConfigError(f"{path}: {bad[0][0]}: expected a finite number, got {bad[0][1]}")
    return cfg if cfg is not None else {}
