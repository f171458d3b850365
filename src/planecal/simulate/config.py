"""Simulation parameters: the packaged defaults merged with a user's overrides."""

from __future__ import annotations

import copy
import functools
from importlib import resources
from pathlib import Path

import yaml

from planecal.errors import DatasetError

__all__ = ["load_config", "default_config", "merge_config"]


class ConfigError(DatasetError):
    """An invalid ``--config`` file (unknown key, wrong type)."""


def default_config() -> dict:
    """The defaults (``planecal/simulate/defaults.yaml``) as a nested dict (a new copy on each call)."""
    return copy.deepcopy(_parsed_defaults())


@functools.lru_cache(maxsize=1)
def _parsed_defaults() -> dict:
    # parsed once per process: every Session and stream set starts from it, and the pure-Python
    # YAML parser takes longer than the rest of a small session's setup
    text = resources.files("planecal.simulate").joinpath("defaults.yaml").read_text(encoding="utf-8")
    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))  # libyaml when PyYAML has it


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def merge_config(base: dict, override: dict, where: str = "config", _path: str = "") -> dict:
    """Return ``base`` updated by ``override``; every override key must exist in ``base``.

    Raises
    ------
    ConfigError
        For an unknown key or a value whose type differs from the default's.
    """
    out = copy.deepcopy(base)
    for key, val in (override or {}).items():
        p = f"{_path}.{key}" if _path else str(key)
        if key not in base:
            raise ConfigError(f"{where}: {p}: unknown key (allowed: {', '.join(map(str, base))})")
        ref = base[key]
        if isinstance(ref, dict):
            if not isinstance(val, dict):
                raise ConfigError(f"{where}: {p}: expected a mapping, got {val!r}")
            out[key] = merge_config(ref, val, where, p)
        elif ref is None or val is None:
            out[key] = val
        elif _is_num(ref):
            if not _is_num(val):
                raise ConfigError(f"{where}: {p}: expected a number, got {val!r}")
            out[key] = type(ref)(val) if isinstance(ref, float) else val
        elif isinstance(ref, list):
            if not isinstance(val, list):
                raise ConfigError(f"{where}: {p}: expected a list like {ref!r}, got {val!r}")
            if ref and all(_is_num(r) for r in ref) and not all(_is_num(v) for v in val):
                raise ConfigError(f"{where}: {p}: expected a list of numbers, got {val!r}")
            out[key] = val
        elif isinstance(ref, str):
            if not isinstance(val, str):
                raise ConfigError(f"{where}: {p}: expected a string, got {val!r}")
            out[key] = val
        else:
            out[key] = val
    return out


def load_config(config=None) -> dict:
    """Defaults merged with ``config``: None, a dict, or a path to a YAML file."""
    cfg = default_config()
    if config is None:
        return cfg
    where = "config"
    if isinstance(config, (str, Path)):
        where = str(config)
        p = Path(config)
        if not p.is_file():
            raise ConfigError(f"{p}: file not found")
        try:
            config = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
        except yaml.YAMLError as exc:
            raise ConfigError(f"{p}: not valid YAML: {exc}") from None
    if not isinstance(config, dict):
        raise ConfigError(f"{where}: expected a mapping of parameters, got {config!r}")
    cfg = merge_config(cfg, config, where)
    _check(cfg, where)
    return cfg


def _check(cfg: dict, where: str) -> None:
    modes = ("freehand", "translation", "parallel_axis", "point_rotation")
    if cfg["motion"]["mode"] not in modes:
        raise ConfigError(f"{where}: motion.mode: expected one of {', '.join(modes)}, got {cfg['motion']['mode']!r}")
    for key, allowed in (("first_line", ("left", "right")), ("stamp_at", ("start", "middle", "end"))):
        if cfg["scanner"][key] not in allowed:
            raise ConfigError(f"{where}: scanner.{key}: expected one of {', '.join(allowed)}, got {cfg['scanner'][key]!r}")
    if not cfg["scanner"]["line_sweep_s"] >= 0:
        raise ConfigError(f"{where}: scanner.line_sweep_s: expected a duration >= 0 s")
    if cfg["streams"]["motion"] not in ("bounce", "freehand"):
        raise ConfigError(f"{where}: streams.motion: expected bounce or freehand, got {cfg['streams']['motion']!r}")
    for key in ("duration_s", "video_hz", "tracker_hz"):
        if not cfg["streams"][key] > 0:
            raise ConfigError(f"{where}: streams.{key}: expected a positive number")
    kinds = {"bubble_ringdown", "reverberation", "plate_edge"}
    bad = [k for k in cfg["distractors"]["kinds"] if k not in kinds]
    if bad:
        raise ConfigError(f"{where}: distractors.kinds: unknown {bad} (allowed: {', '.join(sorted(kinds))})")
    if not 0.0 <= cfg["distractors"]["fraction"] <= 1.0:
        raise ConfigError(f"{where}: distractors.fraction: expected a number in [0, 1]")
    for k in ("n_single_plane", "n_multi_plane", "n_validation", "n_intrinsics_images"):
        if not isinstance(cfg["session"][k], int) or cfg["session"][k] < (3 if k == "n_intrinsics_images" else 1):
            raise ConfigError(f"{where}: session.{k}: expected a positive integer (>= 3 for intrinsics)")
    for name, b in cfg["boards"].items():
        if name == "margin_squares":
            continue
        if b["rows"] % 2 == b["columns"] % 2:
            raise ConfigError(f"{where}: boards.{name}: one inner-corner count must be even and the other odd")
