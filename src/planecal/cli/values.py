"""The command line's numeric option values, checked before any work.

Each numeric option's argparse ``type`` is one of these: a value out of its range is refused
when the command line is parsed, in one line naming the option, the range and the value
(``planecal calibrate: error: argument --threshold-px: expected a number > 0 (px), got -3``),
before any file is read. :class:`Parser` prints that line alone (and where ``--help`` is), not
argparse's usage block, and exits with status 2 like every refused input.
"""

from __future__ import annotations

import argparse
import math

from planecal.dataset.ranges import QUANTITIES

__all__ = ["Parser", "number", "port", "quantity"]


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line: ``<prog>: error: <message> (see <prog> --help)``."""

    def error(self, message):  # noqa: D102 - argparse's hook
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _describe(lo, hi, lo_open, hi_open, unit) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts) + (f" ({unit})" if unit else "")


def number(*, lo: float | None = None, hi: float | None = None, lo_open: bool = False, hi_open: bool = False,
           integer: bool = False, unit: str = ""):
    """An argparse ``type``: a finite number (an integer when ``integer``) in the range given.

    ``lo_open``/``hi_open``: the bound itself is excluded. The error names the range and the
    value given; argparse prefixes the option.
    """
    kind = "an integer" if integer else "a number"
    want = f"{kind} {_describe(lo, hi, lo_open, hi_open, unit)}".rstrip()

    def convert(text: str):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}") from None
        if not math.isfinite(value) or (lo is not None and (value <= lo if lo_open else value < lo)) or (
                hi is not None and (value >= hi if hi_open else value > hi)):
            raise argparse.ArgumentTypeError(f"expected {want}, got {text}")
        return value

    convert.__name__ = "integer" if integer else "number"  # argparse names the type in some messages
    return convert


def quantity(name: str):
    """An argparse ``type``: a value of a dataset quantity (:data:`planecal.dataset.ranges.QUANTITIES`:
    ``"spacing"``, ``"lag"``, ...) within its plausible range, as ``dataset.yaml`` is checked."""
    from planecal.dataset.ranges import range_problem

    q = QUANTITIES[name]
    base = number(lo=q.lo, hi=q.hi, unit=q.unit)

    def convert(text: str):
        try:
            return base(text)
        except argparse.ArgumentTypeError:
            try:
                value = float(text)
            except ValueError:
                raise argparse.ArgumentTypeError(f"expected a number in [{q.lo:g}, {q.hi:g}] {q.unit}, got {text!r}") from None
            raise argparse.ArgumentTypeError(range_problem(value, name)) from None

    convert.__name__ = "number"
    return convert


def port(*, allow_zero: bool = False):
    """An argparse ``type``: a TCP port, 1-65535 (0 too when ``allow_zero``: a free port is picked)."""
    return number(lo=0 if allow_zero else 1, hi=65535, integer=True)

