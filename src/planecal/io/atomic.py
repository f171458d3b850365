"""Atomic file writing: a reader (or a crashed job) never sees a half-written file."""

from __future__ import annotations

import json
import os
import secrets
from contextlib import contextmanager
from pathlib import Path


def _create_beside(target: Path, suffix: str) -> str:
    """Create an empty, new file beside ``target`` with mode 0666 & ~umask; return its path."""
    for _ in range(100):
        tmp = target.parent / f".{target.name}.{secrets.token_hex(4)}{suffix}"
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except FileExistsError:
            continue
        return str(tmp)
    raise FileExistsError(f"{target.parent}: no free temporary name for {target.name}")


@contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On an exception the temporary file is removed and ``path`` is left untouched.
    ``suffix`` defaults to the target's own suffix (some writers infer the format from it).
    The file gets the permissions of a plain ``open(path, "w")``: 0666 less the umask
    (``tempfile.mkstemp`` would make it 0600 whatever the umask).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = _create_beside(target, suffix if suffix is not None else target.suffix)
    try:
        yield Path(tmp)
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_text(path, text: str) -> None:
    """Write a text file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path, obj, **kwargs) -> None:
    """Write JSON atomically (2-space indent, keys in insertion order, a final newline)."""
    write_text(path, json.dumps(obj, indent=2, **kwargs) + "\n")
