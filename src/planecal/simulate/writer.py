"""Writing the dataset folder: deterministic YAML and PNG, atomic replacement."""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import yaml

from planecal.errors import DatasetError

__all__ = ["clean", "dump_yaml", "write_png", "atomic_dir"]


def clean(obj, digits: int = 10):
    """Numpy -> plain Python, floats rounded to ``digits`` significant digits (stable text)."""
    if isinstance(obj, dict):
        return {str(k): clean(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v, digits) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean(obj.tolist(), digits)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if not np.isfinite(x):
            return None
        x = float(f"{x:.{digits}g}")
        return 0.0 if x == 0 else x
    return obj


class _Dumper(getattr(yaml, "CSafeDumper", yaml.SafeDumper)):
    """libyaml's emitter when PyYAML has it (3x faster on a session's ground_truth.yaml; the same
    representers, and the same bytes on the default session's documents)."""


def _list_repr(dumper, data):
    # leaf lists (numbers, short) in flow style; lists of mappings in block style
    flow = all(not isinstance(x, (dict,)) for x in data) and all(
        not isinstance(x, list) or all(not isinstance(y, (dict, list)) for y in x) for x in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _list_repr)


def dump_yaml(obj, path: Path, header: str = "") -> None:
    text = yaml.dump(clean(obj), Dumper=_Dumper, sort_keys=False, width=100, allow_unicode=False)
    Path(path).write_text(header + text, encoding="utf-8")


#: PNG options of an image without sensor noise (the B-mode frames, masks): zlib level 1.
_PNG_SMOOTH = [cv2.IMWRITE_PNG_COMPRESSION, 1]
#: PNG options of a camera image: its sensor noise leaves zlib's match search nothing to find, so
#: Huffman coding of the SUB-filtered rows only (17 ms a 1384 x 1032 image, 15 % smaller, against
#: level 1's 38 ms; docs/simulation.md).
_PNG_NOISY = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
              cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]


def write_png(path: Path, img: np.ndarray, *, noisy: bool = False) -> None:
    """Write ``img`` (H, W) uint8 losslessly as a PNG; ``noisy`` for camera images."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img, _PNG_NOISY if noisy else _PNG_SMOOTH):
        raise OSError(f"could not write {path}")


@contextmanager
def atomic_dir(out: Path, force: bool):
    """Yield a temporary sibling folder; on success it replaces ``out``, on failure it is removed."""
    out = Path(out)
    if out.exists() and not force:
        raise DatasetError(f"{out}: already exists; use --force to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        out.rename(old)
    tmp.rename(out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
