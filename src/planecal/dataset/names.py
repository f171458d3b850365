"""Plain names: what a dataset may be called, because planecal builds file names from it.

A plain name is ``[A-Za-z0-9._-]+`` and neither ``.`` nor ``..``: it cannot hold a path
separator, so ``<name>_calibration.json`` or ``reports/<name>/`` stay where the user asked.
The pipeline applies the same rule to the folders under ``data/``.
"""

from __future__ import annotations

import re

__all__ = ["PLAIN_NAME_PATTERN", "PLAIN_NAME_RULE", "plain_name_problem"]

PLAIN_NAME_PATTERN = r"[A-Za-z0-9._-]+"
PLAIN_NAME_RULE = "ASCII letters, digits, '.', '_' and '-' only (pattern [A-Za-z0-9._-]+), not '.' or '..'"
_PLAIN = re.compile(PLAIN_NAME_PATTERN, re.ASCII)


def plain_name_problem(name) -> str:
    """Why ``name`` is not a plain name, or ``""`` if it is one.

    >>> plain_name_problem("sim_default")
    ''
    >>> plain_name_problem("../x")
    "'../x' is not a plain name: expected ASCII letters, digits, '.', '_' and '-' only (pattern [A-Za-z0-9._-]+), not '.' or '..'"
    """
    if isinstance(name, str) and _PLAIN.fullmatch(name) and name not in (".", ".."):
        return ""
    return f"{name!r} is not a plain name: expected {PLAIN_NAME_RULE}"
