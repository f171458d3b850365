"""What the user sees during ``planecal live``: one updating terminal line, and the Rerun viewer.

:func:`status_line` puts the state in words and numbers: frames received, kept and used, the
worst direction's determinacy against the target (and how many directions meet it), the
verdict, and the motion advised. :class:`TerminalDisplay` rewrites it in place on a terminal
(one line per recalibration when the output is not a terminal, e.g. a CI log).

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

import sys

import numpy as np

from planecal.geometry import clip_line_to_image

__all__ = ["status_line", "state_markdown", "TerminalDisplay", "RerunDisplay", "live_blueprint"]

GREY, GREEN, YELLOW, BLUE = (150, 150, 150), (40, 200, 80), (255, 200, 0), (90, 140, 255)


def _verdict(session) -> str:
    r = session.recal
    if r is None:
        return f"collecting (first calibration at {session.mode.min_frames} frames)"
    if r.outcome is None:
        return "not determined yet" if r.calibration is not None else "no calibration yet"
    return "confident" if r.confident else "not confident"


def status_line(session) -> str:
    """The state in one line."""
    parts = [f"frames {session.received} received, {len(session.records)} kept"]
    if session.recal is not None:
        parts[0] += f", {len(session.explained())} used"
    a = session.advice
    if a is not None:
        d = a.determinacy
        n_ok = int(np.sum(d.std_mm <= d.target_mm))
        worst = "undetermined" if not np.isfinite(d.worst_mm) else f"{d.worst_mm:.2f} mm"
        parts.append(f"worst direction {worst} (target {d.target_mm:g}; {n_ok}/8 met)")
    parts.append(_verdict(session))
    if session.done:
        parts.append("DONE: " + session.stop_reason)
    elif a is not None and a.motion is not None:
        parts.append("next: " + a.motion.text)
    return " | ".join(parts)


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
    """The status line on ``stream`` (default stderr): rewritten in place on a terminal."""

    def __init__(self, stream=None):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = None

    def frame(self, session, event, image=None) -> None:
        if self.tty:
            self._write(status_line(session))

    def state(self, session) -> None:
        self._write(status_line(session), newline=not self.tty)

    def _write(self, text: str, newline: bool = False) -> None:
        if text == self._last and not newline:
            return
        self._last = text
        if self.tty:
            self.stream.write("\r\033[K" + text[: 400])
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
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
