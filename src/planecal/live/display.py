"""What the user sees during ``planecal live``: a status of two lines, and the Rerun viewer.

:func:`status_lines` puts the state in words and numbers, the first line what the written
calibration will state and whether it is confident, the second what to do:

    50 kept of 50 | Error 4.63 mm, p95 4.84 | not confident: implausible scales
    worst direction 4.59 mm (stop at 0.75) | next: tilt front-to-back 15-30 deg

``Error`` is the figure the calibration document writes as PLUS's ``Error``
(:func:`planecal.io.plus_xml.transform_error_mm`: the misfit-aware mapped points' p50), ``p95``
its 95th percentile over the image, ``worst direction`` the least determined direction's
misfit-aware std (the one ``confident`` asks to be at most 1 mm), which the stop rule compares
with ``--target-mm`` (:meth:`planecal.live.recalibrate.Recalibration.stated`). Before the library accepts the frames
the first line says why ("not determined: ..."). Each line is at most 79 characters and is cut
to the terminal's width (never wrapped). :class:`TerminalDisplay` rewrites the two lines in place
on a terminal (one line per recalibration when the output is not a terminal, e.g. a CI log).

:class:`RerunDisplay` logs the same to a Rerun recording stream, spawned viewer, served web
viewer or ``.rrd`` file (timeline ``frame``: the stream's image count)::

    live/image                 the current frame
    live/image/candidates      its line candidates (grey), the one on the estimate (green)
    live/image/predicted       the estimate's line of the plane (yellow)
    world/probe                the probe marker's pose; world/frames: the kept frames' image
                               outlines placed by the estimate; world/plane: the plane
    live/determinacy           bars: each direction's std (mm); live/worst_mm, live/target_mm
    live/advice                the state and the advice (Markdown)
"""

from __future__ import annotations

import os
import re
import sys

import numpy as np

from planecal.geometry import clip_line_to_image

__all__ = ["status_line", "status_lines", "state_markdown", "TerminalDisplay", "RerunDisplay", "live_blueprint",
           "short_reason", "WIDTH"]

GREY, GREEN, YELLOW, BLUE = (150, 150, 150), (40, 200, 80), (255, 200, 0), (90, 140, 255)
#: The longest status line (characters): fits an 80-column terminal without touching its last column.
WIDTH = 79

#: The guidance's motions in a few words (planecal.trust.guidance.MOTIONS has them in full).
SHORT_MOTION = {"tilt_sideways": "tilt sideways (in the scan plane) 15-30 deg",
                "tilt_front_back": "tilt front-to-back 15-30 deg",
                "turn_vertical": "turn about the vertical 30-60 deg",
                "raise_lower": "raise or lower 10-20 mm",
                "move_region": "move 30-60 mm along the floor"}


#: Reasons whose head is not words: (start of the reason, the few words shown).
_REASON_WORDS = (("scales ", "implausible scales"), ("only ", "few inliers"), ("RANSAC stopped", "RANSAC's bound"),
                 ("goodness of fit", "residuals too large"), ("declared geometry", "plane contradicted"))


def short_reason(text: str, n: int = 34, subject: str = "live") -> str:
    """A verdict's reason or a refusal in a few words: its head (before the first colon), or the
    words of :data:`_REASON_WORDS` for one that starts with numbers, cut to ``n`` characters at a
    word. A leading ``subject`` (the sequence the refusal names: ``"live: "``,
    ``"live (unknown plane): "``) is not the reason and is left out.

    Examples
    --------
    >>> short_reason("live (unknown plane): the probe's motion cannot determine the plane: ...")
    "the probe's motion cannot..."
    """
    t = " ".join(str(text).split())
    t = re.sub(rf"^{re.escape(subject)}(?: \([^)]*\))?: ", "", t)
    for start, words in _REASON_WORDS:
        if t.startswith(start) and (start != "only " or " inliers" in t):
            return words[:n]
    for sep in (": ", "; ", " (", ", "):
        if sep in t:
            t = t.split(sep)[0]
    if len(t) > n:
        t = t[: n - 3].rsplit(" ", 1)[0] + "..."
    return t


def _fit(text: str, width: int) -> str:
    return text if len(text) <= width else text[: max(width - 3, 0)] + "..."


def status_lines(session, width: int = WIDTH) -> list[str]:
    """The state in one or two lines, each at most ``min(width, WIDTH)`` characters."""
    width = min(int(width), WIDTH)
    r = session.recal
    n = f"{len(session.records)} kept of {session.received}"
    second = ""
    if r is None:
        first = f"{n} | collecting: the first calibration at {session.mode.min_frames} kept"
    elif r.outcome is None:
        head = f"{n} | no calibration yet | not determined: "
        first = head + short_reason(r.error or "too few frames", max(width - len(head), 12))
    else:
        st = r.stated() or {}
        err = st.get("error_mm")
        fig = "Error n/a" if err is None else f"Error {err:.2f} mm"
        if st.get("p95_mm") is not None:
            fig += f", p95 {st['p95_mm']:.2f}"
        verdict = "confident" if r.confident else "not confident"
        if not r.confident and r.reasons:
            head = f"{n} | {fig} | {verdict}: "
            verdict += ": " + short_reason(r.reasons[0], max(width - len(head), 12))
        first = f"{n} | {fig} | {verdict}"
        w = st.get("worst_mm")
        second = (f"worst direction {w:.2f} mm (stop at {session.target_mm:g})" if w is not None else "")
    if session.done:
        second = (second + " | " if second else "") + "DONE"
    else:
        a = session.advice
        if a is not None and a.motion is not None:
            second = (second + " | " if second else "") + "next: " + SHORT_MOTION.get(a.motion.key, a.motion.key)
    return [_fit(x, width) for x in (first, second) if x]


def status_line(session) -> str:
    """The state in one line (a log): the status lines joined."""
    return " | ".join(status_lines(session, 10**6))


def state_markdown(session) -> str:
    """The state and the advice, in Markdown (the viewer's text panel, and the log)."""
    lines = [f"**{status_line(session)}**", ""]
    a, r = session.advice, session.recal
    if r is not None and r.error and r.outcome is None:
        lines += [f"Calibration refused or not yet possible: {r.error}", ""]
    elif r is not None and r.outcome is not None and not r.confident:
        lines += ["Not confident: " + "; ".join(r.outcome.diagnostics.get("reasons", [])), ""]
    if a is not None:
        lines += [f"**Advice:** {a.text}", "", "| direction | std (mm) | target |", "|---|---|---|"]
        for s, t in zip(a.determinacy.std_mm, a.determinacy.texts):
            s_txt = "undetermined" if not np.isfinite(s) else f"{s:.3f}"
            lines.append(f"| {t or 'a combination'} | {s_txt} | {'met' if s <= a.determinacy.target_mm else 'not met'} |")
        lines += ["", "Predicted worst direction after each motion (mm): " + ", ".join(
            f"{k} {v['worst_mm']:.2f}" if np.isfinite(v["worst_mm"]) else f"{k} undetermined"
            for k, v in a.predicted_worst_mm.items())]
    return "\n".join(lines)


class TerminalDisplay:
    """The status on ``stream`` (default stderr): two lines rewritten in place on a terminal,
    each cut to the terminal's width less one (so that it never wraps); elsewhere one line per
    recalibration. :meth:`note` prints a line above the status (a new segment)."""

    def __init__(self, stream=None):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = None
        self._shown = 0  # lines of the status now on the screen

    def width(self) -> int:
        try:
            cols = os.get_terminal_size(self.stream.fileno()).columns
        except (OSError, ValueError, AttributeError):
            cols = 80
        return max(min(cols - 1, WIDTH), 10)

    def frame(self, session, event, image=None) -> None:
        if self.tty:
            self._write(status_lines(session, self.width()))

    def state(self, session) -> None:
        if self.tty:
            self._write(status_lines(session, self.width()))
        else:
            self._write([status_line(session)], log=True)

    def note(self, text: str) -> None:
        """A line above the status (wrapped at a word to the terminal's width on a terminal)."""
        import textwrap

        self._clear()
        lines = textwrap.wrap(text, self.width(), subsequent_indent="  ") if self.tty else [text]
        self.stream.write("\n".join(lines) + "\n")
        self._last = None
        self.stream.flush()

    def _clear(self) -> None:
        if self.tty and self._shown:
            self.stream.write("\r" + "\033[1A" * (self._shown - 1) + "\033[J")
            self._shown = 0

    def _write(self, lines: list[str], log: bool = False) -> None:
        if lines == self._last and not log:
            return
        self._last = lines
        if self.tty:
            self._clear()
            self.stream.write("\n".join(lines))
            self._shown = len(lines)
        else:
            self.stream.write("\n".join(lines) + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self._shown:
            self.stream.write("\n")
            self._shown = 0
            self.stream.flush()


def live_blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="live/image", name="current frame"),
            rrb.Spatial3DView(origin="world", name="frames in 3-D"),
            rrb.Vertical(
                rrb.BarChartView(origin="live/determinacy", name="determinacy per direction (mm)"),
                rrb.TimeSeriesView(origin="live/series", name="worst direction and target (mm)"),
                rrb.TextDocumentView(origin="live/advice", name="state and advice"),
            ),
            column_shares=[2, 2, 2],
        ),
        collapse_panels=True,
    )


class RerunDisplay:
    """Logs the session to Rerun (see the module docstring).

    Parameters
    ----------
    target : {"spawn", "serve-web"} or path
        Spawn a viewer, serve a web viewer (for a headless machine; the address is printed), or
        save to this ``.rrd`` file.
    web_port : int, optional
        The web viewer's port with ``serve-web``.
    """

    def __init__(self, target="spawn", *, web_port: int | None = None, recording_id: str | None = None):
        import rerun as rr

        self.rr = rr
        self.rec = rr.RecordingStream("planecal-live", recording_id=recording_id)
        if target == "spawn":
            self.rec.spawn(default_blueprint=live_blueprint())
        elif target == "serve-web":
            url = self.rec.serve_grpc(default_blueprint=live_blueprint())
            rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=url)
            self.url = url
        else:
            self.rec.save(str(target), default_blueprint=live_blueprint())
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def frame(self, session, event, image=None) -> None:
        rr, rec = self.rr, self.rec
        rec.set_time("frame", sequence=session.received - 1)
        if image is not None:
            rec.log("live/image", rr.Image(image))
        r = event.get("record")
        if r is None:
            return
        segs = [np.asarray(c.segment, float) for c in r.cands]
        rec.log("live/image/candidates", rr.LineStrips2D(segs, colors=[GREEN if k == event.get("chosen") else GREY
                                                                       for k in range(len(segs))], radii=1.5))
        line = session.predicted_line(r.pose)
        chord = None if line is None else clip_line_to_image(line, session.mode.image_size)
        rec.log("live/image/predicted", rr.LineStrips2D([chord] if chord is not None else [], colors=YELLOW, radii=1.0))
        T = r.pose
        rec.log("world/probe", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))

    def state(self, session) -> None:
        rr, rec = self.rr, self.rec
        rec.set_time("frame", sequence=max(session.received - 1, 0))
        rec.log("live/advice", rr.TextDocument(state_markdown(session), media_type=rr.MediaType.MARKDOWN))
        a, r = session.advice, session.recal
        if a is not None:
            std = np.where(np.isfinite(a.determinacy.std_mm), a.determinacy.std_mm, np.nan)
            rec.log("live/determinacy", rr.BarChart(std, color=BLUE))
            rec.log("live/series/worst_mm", rr.Scalars(float(np.nan_to_num(std[0], nan=1e3))))
            rec.log("live/series/target_mm", rr.Scalars(float(a.determinacy.target_mm)))
        if r is not None and r.calibration is not None:
            w, h = session.mode.image_size
            box = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1], [0, 0]], float)
            Xm = r.calibration.image_to_marker(box)
            strips = [Xm @ rec_.pose[:3, :3].T + rec_.pose[:3, 3] for rec_ in session.records]
            rec.log("world/frames", rr.LineStrips3D(strips, colors=GREY, radii=0.3))
            if r.plane is not None:
                c = np.mean([s[:4].mean(axis=0) for s in strips], axis=0)
                n = r.plane[:3] / np.linalg.norm(r.plane[:3])
                c = c - (n @ c + r.plane[3]) * n
                a1 = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
                a1 /= np.linalg.norm(a1)
                b1 = np.cross(n, a1)
                quad = np.array([c + 150 * (sa * a1 + sb * b1) for sa, sb in [(-1, -1), (1, -1), (1, 1), (-1, 1)]])
                rec.log("world/plane", rr.Mesh3D(vertex_positions=quad, triangle_indices=[[0, 1, 2], [0, 2, 3]],
                                                 albedo_factor=[0.3, 0.5, 0.9, 0.4]))

    def close(self) -> None:
        self.rec.flush()
        if hasattr(self.rec, "disconnect"):
            self.rec.disconnect()
