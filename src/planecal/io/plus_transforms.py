"""Per-sample tool poses from a PLUS file, composed when the file holds only tracker-frame poses.

PLUS names a pose ``<From>To<To>`` (e.g. ``ProbeToReference``: maps probe coordinates to
reference coordinates). A tracker buffer usually holds every tool in the tracker's frame
(``ProbeToTracker``, ``ReferenceToTracker``); the probe's pose relative to the reference marker
is then ``ProbeToReference = inv(ReferenceToTracker) @ ProbeToTracker``, valid where both are.
"""

from __future__ import annotations

import re

import numpy as np

from planecal.errors import DatasetError
from planecal.geometry import invert_rigid

__all__ = ["DEFAULT_TRANSFORM", "missing_transform_message", "resolve_transform", "suggested_transform", "transform_factors"]

DEFAULT_TRANSFORM = "ProbeToReference"


def _splits(name: str):
    """Every (From, To) reading of ``<From>To<To>`` (``To`` followed by an upper-case letter)."""
    for m in re.finditer(r"To(?=[A-Z])", name):
        a, b = name[: m.start()], name[m.end():]
        if a and b:
            yield a, b


def transform_factors(available, name: str | None = None) -> tuple[str, ...] | None:
    """How the pose ``name`` comes out of the transforms a PLUS file has (no pose is read).

    Parameters
    ----------
    available : iterable of str
        The file's transforms (``<From>To<To>`` without the ``Transform`` suffix).
    name : str, optional
        Default ``ProbeToReference``.

    Returns
    -------
    tuple of str or None
        ``(name,)`` when stored; ``(first, second)`` when composed as ``inv(second) @ first``
        through a common frame (``AToC``, ``BToC`` for ``AToB``); None when neither.
    """
    name = name or DEFAULT_TRANSFORM
    available = set(available)
    if name in available:
        return (name,)
    for a, b in _splits(name):
        for other in sorted(available):
            for a2, common in _splits(other):
                if a2 == a and f"{b}To{common}" in available:
                    return f"{a}To{common}", f"{b}To{common}"
    return None


def missing_transform_message(name: str | None, available) -> str:
    """Why ``name`` cannot be had from the transforms ``available`` (the end of an error message).

    Examples
    --------
    >>> missing_transform_message("ProbeToReference", [])[-100:]
    'records the tracker in a file of its own: name it in a dataset.yaml as plus.tracker beside plus.file'
    """
    text = (f"no transform {(name or DEFAULT_TRANSFORM)!r} in the file and none to compose it from "
            f"(available: {', '.join(sorted(available)) or 'none'})")
    if not available:
        text += ("; a file without any transform is a video-only buffer: PLUS records the tracker in a file of its "
                 "own: name it in a dataset.yaml as plus.tracker beside plus.file")
    return text


def suggested_transform(name: str | None, available) -> str | None:
    """A pose of the file to propose instead of ``name``: one of ``available`` (never ``name``),
    preferring the same tool (``ProbeToReference`` for ``ProbeToTracker``); None when there is none."""
    name = name or DEFAULT_TRANSFORM
    tool = next((a for a, _ in _splits(name)), name)
    others = [t for t in sorted(available) if t != name]
    same = [t for t in others if any(a == tool for a, _ in _splits(t))]
    return (same or others or [None])[0]


def resolve_transform(seq, name: str | None = None):
    """The per-sample pose ``name`` of a PLUS sequence, stored or composed through a common frame.

    Parameters
    ----------
    seq : planecal.io.plus.PlusSequence
    name : str, optional
        ``<From>To<To>`` without the ``Transform`` suffix; default ``ProbeToReference``.

    Returns
    -------
    poses : ndarray, shape (F, 4, 4)
        ``to_from_from`` per sample (NaN where unusable).
    valid : ndarray, shape (F,), bool
        True where the pose (every factor of a composed one) is present, finite and OK.
    how : str
        ``"ProbeToReference"`` when stored, or e.g.
        ``"inv(ReferenceToTracker) @ ProbeToTracker"`` when composed.
    reasons : dict[int, str]
        Why each invalid sample is invalid (e.g. ``"ProbeToTracker status INVALID"``).

    Raises
    ------
    DatasetError
        If the file has no transform of that name and none to compose it from (the message
        lists the transforms the file has).
    """
    name = name or DEFAULT_TRANSFORM
    factors = transform_factors(seq.transforms, name)
    if factors is None:
        other = suggested_transform(name, seq.transforms)
        advice = ("; pass the name of the probe's pose" + (f", e.g. --transform {other}" if other else "")
                  if seq.transforms else "")
        raise DatasetError(f"{seq.path}: {missing_transform_message(name, seq.transforms)}{advice}")
    if len(factors) == 1:
        return (np.asarray(seq.transforms[name], float), np.asarray(seq.valid[name], bool), name,
                {i: f"{name} {r}" for i, r in seq.dropped(name)})
    first, second = factors
    A, B = seq.transforms[first], seq.transforms[second]
    ok = seq.valid[first] & seq.valid[second]
    T = np.full(A.shape, np.nan)
    T[ok] = invert_rigid(B[ok]) @ A[ok]
    reasons: dict[int, str] = {}
    for n in (second, first):
        for i, r in seq.dropped(n):
            reasons.setdefault(i, f"{n} {r}")
    return T, ok, f"inv({second}) @ {first}", reasons
