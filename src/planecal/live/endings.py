"""How a live session can end: the key ``live.json`` records as ``stop_reason``, and the exit status.

Contract: every session ends in exactly one of :data:`ENDINGS` (checked in this order of
precedence when several happen at once: an error before an end, Ctrl-C before everything); the
terminal says it in words (:class:`Ending`'s ``text``), ``live.json`` has its key and ``planecal
live`` exits with its status. Each ending writes what was collected (the recording, its
dataset, the calibration when the frames determine one, ``live.json``), except ``no_connection``.
The exit status tells how it ended, not whether a calibration was written: ``live.json``'s
``final.written`` and the terminal say that (only the stop rule guarantees one).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Ending", "ENDINGS", "EXIT", "ending", "exit_help"]

#: key -> (exit status, what it means)
ENDINGS = {
    "stop_rule": (0, "the stop rule was reached: the calibration is confident and its stated least determined "
                     "direction is within --target-mm"),
    "refused": (2, "refused input: no server to connect to, --out in use, a bad option, or the stream has images "
                   "but not the named --transform"),
    "end_of_replay": (4, "the server announced the end of its stream (planecal serve's replay is over)"),
    "server_closed": (5, "the server closed the connection without announcing an end (PlusServer stopped, or "
                         "killed)"),
    "connection_lost": (6, "the connection was lost in the middle of a message, or the stream lost its "
                           "OpenIGTLink framing"),
    "no_frames": (7, "no image was ever received (a silent server, or no IMAGE message at all)"),
    "timeout": (8, "no message arrived for --timeout seconds"),
    "max_frames": (9, "--max-frames images were received"),
    "max_kept": (10, "the session holds its bound of kept frames (--max-kept)"),
    "internal_error": (1, "an error inside planecal (a bug: please report it with live.json)"),
    "interrupted": (130, "interrupted by Ctrl-C (a second Ctrl-C exits at once, without writing)"),
}

EXIT = {k: v[0] for k, v in ENDINGS.items()}


@dataclass(frozen=True)
class Ending:
    """One way the session ended: ``key`` (of :data:`ENDINGS`), the words shown, and the
    error text when it is an error (None otherwise)."""

    key: str
    text: str
    error: str | None = None

    @property
    def exit_status(self) -> int:
        return EXIT[self.key]


def ending(key: str, text: str, error: str | None = None) -> Ending:
    if key not in ENDINGS:
        raise KeyError(f"unknown ending {key!r}")
    return Ending(key, text, error)


def exit_help() -> str:
    """The exit statuses, one line each (``planecal live --help``)."""
    import textwrap

    order = sorted(ENDINGS.items(), key=lambda kv: kv[1][0])
    lines = textwrap.wrap("exit status (how the session ended; live.json's stop_reason in brackets; what was "
                          "collected is written in every case but a failed connection):", 78)
    for key, (code, what) in order:
        lines += textwrap.wrap(f"{code:>3} [{key}] {what}", 78, subsequent_indent="      ")
    return "\n".join(lines)
