"""Writing a calibration into a PLUS device-set configuration file (``<PlusConfiguration>``).

PLUS users keep one device-set file per setup (devices, ``CoordinateDefinitions``, the
applications' sections); fCal writes its calibration results into it. :func:`export_to_device_set`
does the same for planecal's: the ``Image``-to-``Probe`` transform is added to or replaced in
``CoordinateDefinitions`` and, given a temporal calibration, the video device's
``LocalTimeOffsetSec`` is set. Everything else stays byte for byte as it was.

Why not a tree library: ``xml.etree`` and ``lxml`` both re-serialise the whole file. On
PLUS's own ``PlusDeviceSet_fCal_Sim_VolumeReconstruction.xml`` a parse-and-write round trip
without any edit changes 147 (``xml.etree``) and 115 (``lxml``) of its 188 lines: one-attribute-
per-line tags are joined, and every multi-line ``Matrix`` is flattened (XML 1.0 section 3.3.3:
a parser turns the newlines and tabs inside an attribute value into spaces, so no tree keeps
them). Here the standard library's expat parser only *locates* each start tag (its byte offset);
the edits replace or insert the bytes of the tags they change, and nothing else is written
anew. The result is parsed again and compared with the original element by element.

The sign of ``LocalTimeOffsetSec`` (PLUS code, read for this):

- ``PlusStreamBufferItem::GetTimestamp(localTimeOffsetSec)`` returns the item's own (local)
  timestamp ``+ localTimeOffsetSec``: a device's data are placed on the common time line at
  ``global = local + LocalTimeOffsetSec`` (``vtkPlusDevice::SetLocalTimeOffsetSec`` applies the
  attribute to every video and tool source of the device); recordings store global times.
- ``vtkPlusTemporalCalibrationAlgo::GetMovingLagSec``: the time by which the moving (tracker)
  stream lags the fixed (video) stream, the lag minimising ``|video(t) - tracker(t + lag)|``;
  planecal's ``tracker_lag_s`` is the same quantity (:mod:`planecal.temporal.lag`).
- fCal (``QTemporalCalibrationToolbox``) applies it to the moving device:
  ``tracker offset <- tracker offset - lag``.

An event the video stamps ``t`` is stamped ``t + lag`` by the tracker; on the common time line
both land together when ``video offset - tracker offset = lag``. Keeping the tracker's offset,
the video device's offset is therefore its current value **plus** ``tracker_lag_s``
(:func:`video_local_time_offset_sec`): equivalent to fCal's correction, applied to the other
device.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from html import escape
from pathlib import Path
from xml.parsers import expat

import numpy as np

from planecal.errors import DatasetError
from planecal.io.plus_xml import format_matrix_attribute, transform_element

IMAGE_PROBE_FRAME_SOURCES = ("vtkPlusProbeCalibrationAlgo", "fCal", "vtkSingleWallCalibrationAlgo")


def video_local_time_offset_sec(tracker_lag_s: float, current_offset_sec: float = 0.0) -> float:
    """The video device's ``LocalTimeOffsetSec`` that compensates a measured tracker lag.

    Parameters
    ----------
    tracker_lag_s : float
        ``tracker_lag_s`` of ``planecal temporal`` (PLUS's ``GetMovingLagSec``: positive when the
        tracker's data lag the video's), s, measured on recordings made with the device set's
        current offsets (PLUS records global times, offsets applied).
    current_offset_sec : float
        The video device's ``LocalTimeOffsetSec`` in the device set (PLUS's default 0).

    Returns
    -------
    float
        ``current_offset_sec + tracker_lag_s``, s (the derivation is in the module docstring).
    """
    lag, cur = float(tracker_lag_s), float(current_offset_sec)
    if not (math.isfinite(lag) and math.isfinite(cur)):
        raise ValueError(f"tracker_lag_s {lag!r} and the current offset {cur!r} must be finite")
    return cur + lag


@dataclass
class Tag:
    """One element of the file: its name, attributes (file order), where its start tag is."""

    name: str
    attrs: dict
    start: int  # byte offset of '<'
    end: int  # byte offset after the start tag's '>'
    parent: int | None
    children: list = field(default_factory=list)
    close: int | None = None  # byte offset of its end tag '</' (None: an empty-element tag)


class DeviceSetFile:
    """A PLUS device-set file held as bytes, with the location of every start tag."""

    def __init__(self, path, raw: bytes | None = None):
        self.path = Path(path)
        if raw is None:
            if not self.path.is_file():
                raise DatasetError(f"{self.path}: PLUS device-set file not found")
            raw = self.path.read_bytes()
        self.raw = raw
        self.tags = _locate_tags(self.path, raw)
        if not self.tags or self.tags[0].name != "PlusConfiguration":
            root = self.tags[0].name if self.tags else "nothing"
            raise DatasetError(f"{self.path}: root element is <{root}>, expected <PlusConfiguration> (a PLUS "
                               "device-set file; a calibration_plus.xml fragment is pasted, not exported into)")

    def find(self, name: str, parent: int | None = None) -> list[int]:
        """Indices of the elements called ``name`` (children of ``parent`` when given)."""
        pool = self.tags[parent].children if parent is not None else range(len(self.tags))
        return [i for i in pool if self.tags[i].name == name]

    def text(self, a: int, b: int) -> str:
        return self.raw[a:b].decode("utf-8")

    def line(self, pos: int) -> int:
        """The 1-based line number of byte offset ``pos``."""
        return self.raw.count(b"\n", 0, pos) + 1


def _locate_tags(path: Path, raw: bytes) -> list[Tag]:
    tags: list[Tag] = []
    stack: list[int] = []
    p = expat.ParserCreate()
    p.ordered_attributes = True

    def start(name, attrs):
        i = len(tags)
        s = p.CurrentByteIndex
        tags.append(Tag(name, dict(zip(attrs[::2], attrs[1::2])), s, _tag_end(raw, s), stack[-1] if stack else None))
        if stack:
            tags[stack[-1]].children.append(i)
        stack.append(i)

    def end(name):
        i = stack.pop()
        pos = p.CurrentByteIndex
        if raw.startswith(b"</", pos):
            tags[i].close = pos

    p.StartElementHandler, p.EndElementHandler = start, end
    try:
        p.Parse(raw, True)
    except expat.ExpatError as exc:
        raise DatasetError(f"{path}: not well-formed XML: {exc}") from None
    return tags


def _tag_end(raw: bytes, start: int) -> int:
    """The byte offset after the '>' that closes the start tag beginning at ``start``."""
    quote = None
    for k in range(start + 1, len(raw)):
        c = raw[k:k + 1]
        if quote:
            if c == quote:
                quote = None
        elif c in (b'"', b"'"):
            quote = c
        elif c == b">":
            return k + 1
    raise ValueError("unterminated start tag")


def set_attributes(tag_text: str, values: dict) -> str:
    """A start tag's text with attribute values replaced (in place) or added (before the end).

    Everything else in the tag (other attributes, their quoting and layout) is kept as it was.
    ``values`` maps an attribute name to its new, already XML-escaped, value.
    """
    out = tag_text
    for name, value in values.items():
        pat = re.compile(r"(\s" + re.escape(name) + r"\s*=\s*)(\"[^\"]*\"|'[^']*')")
        m = pat.search(out)
        if m:
            out = out[:m.start(2)] + f'"{value}"' + out[m.end(2):]
        else:
            close = len(out) - (2 if out.endswith("/>") else 1)
            head = out[:close].rstrip()
            out = head + f' {name}="{value}"' + (" " if out.endswith("/>") else "") + out[close:]
    return out


def frame_names(doc: DeviceSetFile, image_frame: str | None, probe_frame: str | None) -> tuple[str, str]:
    """The image and probe frame names the device set uses (its calibration algorithms' or
    fCal's ``ImageCoordinateFrame``/``ProbeCoordinateFrame``), else ``Image``/``Probe``."""
    for src in IMAGE_PROBE_FRAME_SOURCES:
        for i in doc.find(src):
            a = doc.tags[i].attrs
            if "ImageCoordinateFrame" in a and "ProbeCoordinateFrame" in a:
                return image_frame or a["ImageCoordinateFrame"], probe_frame or a["ProbeCoordinateFrame"]
    return image_frame or "Image", probe_frame or "Probe"


def _cap(name: str) -> str:
    # PLUS capitalises the first letter of a frame name (igsioTransformName::Capitalize)
    return name[:1].upper() + name[1:]


def _indent_before(doc: DeviceSetFile, pos: int) -> str:
    line_start = doc.raw.rfind(b"\n", 0, pos) + 1
    lead = doc.raw[line_start:pos]
    return lead.decode() if not lead.strip() else ""


@dataclass
class ExportReport:
    """What :func:`export_to_device_set` changed, in words for the command's output."""

    transform: str
    action: str  # "replaced", "replaced (inverse element)", "added"
    error_mm: float | None
    date: str
    offset: dict | None = None  # {"device", "old", "new", "tracker_lag_s"}
    written: list = field(default_factory=list)  # [(name, action)] of every transform written
    removed: list = field(default_factory=list)  # names of the transforms removed (another form's)


def export_to_device_set(config_path, matrix=None, *, error_mm: float | None = None, date: str,
                         tracker_lag_s: float | None = None, video_device: str | None = None,
                         image_frame: str | None = None, probe_frame: str | None = None, transforms=None,
                         remove=(), comment: str | None = None) -> tuple[bytes, ExportReport]:
    """The device-set file with the calibration (and time offset) written into it.

    Parameters
    ----------
    config_path : path
        The user's PLUS device-set file (``<PlusConfiguration>``).
    matrix : (4, 4) array, optional
        ``marker_from_image`` = PLUS's ``ImageToProbe`` (MF pixels -> mm), written with
        ``error_mm`` and ``date``; or give ``transforms``.
    error_mm : float or None
        ``Error`` attribute (mm; omitted when None).
    date : str
        ``Date`` attribute (:func:`planecal.io.plus_xml.plus_date`).
    tracker_lag_s : float, optional
        A temporal calibration (``planecal temporal``'s ``tracker_lag_s``): sets the video
        device's ``LocalTimeOffsetSec`` to :func:`video_local_time_offset_sec`.
    video_device : str, optional
        The ``Id`` of the video device, when the file has more than one.
    image_frame, probe_frame : str, optional
        Frame names (default: those the file's calibration sections name, else Image/Probe).
    transforms : list of planecal.io.plus_forms.PlusTransform, optional
        The transforms to write instead of ``matrix`` (the transducer forms), each replacing the
        file's element between its two frames (either direction) or added.
    remove : sequence of (from, to)
        Frame pairs whose Transform elements are deleted (another form of the calibration: PLUS's
        repository refuses two paths between two frames).
    comment : str, optional
        An XML comment written before the first transform (what it is for; replaces planecal's
        comment of an earlier export there).

    Returns
    -------
    (bytes, ExportReport)
        The new file's content and what changed.

    Raises
    ------
    DatasetError
        The file is not a PLUS device set, or the time offset cannot be applied (no separate
        video device, several and none chosen); the message names the file and the elements.
    """
    from planecal.io.plus_forms import PlusTransform

    doc = DeviceSetFile(config_path)
    img, prb = frame_names(doc, image_frame, probe_frame)
    if transforms is None:
        transforms = [PlusTransform(img, prb, np.asarray(matrix, float).reshape(4, 4), error_mm, date)]
    edits: list[tuple[int, int, str]] = []  # (start, end, replacement)
    first = transforms[0]
    report = ExportReport(f"{first.from_frame}To{first.to_frame}", "added", first.error_mm, date)
    inserts = []
    for k, tr in enumerate(transforms):
        hit = find_transform(doc, tr.from_frame, tr.to_frame)
        note = comment if k == 0 else None
        if hit is None:
            inserts.append((tr, note))
            report.written.append((f"{tr.from_frame}To{tr.to_frame}", "added"))
            continue
        i, inverse = hit
        edits += _replace_transform(doc, i, inverse, tr, note)
        action = "replaced (the file's element is the inverse: written inverted)" if inverse else "replaced"
        report.written.append((f"{doc.tags[i].attrs['From']}To{doc.tags[i].attrs['To']}", action))
    if inserts:
        edits.append(_insert_transforms(doc, inserts))
    for a, b in remove:
        hit = find_transform(doc, a, b)
        if hit is not None:
            t = doc.tags[hit[0]]
            edits.append(_remove_element(doc, hit[0]))
            report.removed.append(f"{t.attrs.get('From')}To{t.attrs.get('To')}")
    report.transform, report.action = report.written[0]
    if tracker_lag_s is not None:
        edits.append(_offset_edit(doc, tracker_lag_s, video_device, report))
    out = doc.raw
    crlf = doc.raw.count(b"\r\n") * 2 > doc.raw.count(b"\n")  # a file written on Windows keeps its line ends
    for a, b, text in sorted(edits, key=lambda e: e[0], reverse=True):
        if crlf:
            text = re.sub(r"(?<!\r)\n", "\r\n", text)
        out = out[:a] + text.encode("utf-8") + out[b:]
    pairs = [(t.from_frame, t.to_frame) for t in transforms]
    _check_only_intended_changes(doc, out, pairs, list(remove))
    return out, report


def find_transform(doc: DeviceSetFile, a: str, b: str):
    """``(index, inverse)`` of the file's one Transform between frames ``a`` and ``b``, or None."""
    key = (_cap(a), _cap(b))

    def pair(i):
        t = doc.tags[i].attrs
        return _cap(t.get("From", "")), _cap(t.get("To", ""))

    hits = [(i, False) for i in doc.find("Transform") if pair(i) == key]
    hits += [(i, True) for i in doc.find("Transform") if pair(i) == key[::-1]]
    if len(hits) > 1:
        lines = ", ".join(f"line {doc.line(doc.tags[i].start)}" for i, _ in hits)
        raise DatasetError(f"{doc.path}: {len(hits)} Transform elements between {a} and {b} ({lines}); "
                           "PLUS accepts one: remove the others")
    return hits[0] if hits else None


PLANECAL_COMMENT = b"<!-- planecal "


def _comment_before(doc: DeviceSetFile, pos: int) -> tuple[int, int] | None:
    """The byte range (line start, line end) of a planecal comment on the line just before ``pos``'s line."""
    line_start = doc.raw.rfind(b"\n", 0, pos) + 1
    if line_start <= 0:
        return None
    prev_start = doc.raw.rfind(b"\n", 0, line_start - 1) + 1
    if doc.raw[prev_start:line_start].strip().startswith(PLANECAL_COMMENT):
        return prev_start, line_start
    return None


def _replace_transform(doc: DeviceSetFile, i: int, inverse: bool, tr, comment) -> list:
    from planecal.io.plus_xml import xml_comment

    t = doc.tags[i]
    indent = _indent_before(doc, t.start)
    value = format_matrix_attribute(np.linalg.inv(tr.matrix) if inverse else tr.matrix, indent + "    ")
    attrs = {"Matrix": value}
    if tr.error_mm is not None:
        attrs["Error"] = f"{tr.error_mm:.6g}"
    if tr.date is not None:
        attrs["Date"] = tr.date
    edits = [(t.start, t.end, set_attributes(doc.text(t.start, t.end), attrs))]
    if comment:
        old = _comment_before(doc, t.start)
        line_start = doc.raw.rfind(b"\n", 0, t.start) + 1
        text = xml_comment(_planecal_comment(comment), indent) + "\n"
        edits.append((old[0], old[1], text) if old else (line_start, line_start, text))
    return edits


def _planecal_comment(text: str) -> str:
    return text if text.startswith("planecal ") else "planecal: " + text


def _element_text(tr, indent: str) -> str:
    return transform_element(tr.matrix, from_frame=escape(tr.from_frame, quote=True), to_frame=escape(tr.to_frame, quote=True),
                             error_mm=tr.error_mm, date=tr.date, indent=indent)


def _insert_transforms(doc: DeviceSetFile, items) -> tuple[int, int, str]:
    """One insertion of the new Transform elements (each with its comment) into CoordinateDefinitions."""
    from planecal.io.plus_xml import xml_comment

    def block(indent):
        out = []
        for tr, note in items:
            if note:
                out.append(xml_comment(_planecal_comment(note), indent))
            out.append(_element_text(tr, indent))
        return "\n".join(out)

    cds = doc.find("CoordinateDefinitions", 0)
    if cds:
        cd = doc.tags[cds[-1]]
        indent = _indent_before(doc, cd.start)
        el = block(indent + "  ")
        if cd.close is None:  # <CoordinateDefinitions/>: open it
            head = doc.text(cd.start, cd.end)
            head = head[:-2].rstrip() + ">"
            return cd.start, cd.end, f"{head}\n{el}\n{indent}</CoordinateDefinitions>"
        line_start = doc.raw.rfind(b"\n", 0, cd.close) + 1
        if not doc.raw[line_start:cd.close].strip():  # the end tag on its own line: insert before it
            return line_start, line_start, el + "\n"
        return cd.close, cd.close, "\n" + el + "\n" + indent
    root = doc.tags[0]
    first = doc.tags[root.children[0]] if root.children else None
    indent = _indent_before(doc, first.start) if first else "  "
    el = block(indent + "  ")
    text = f"{indent}<CoordinateDefinitions>\n{el}\n{indent}</CoordinateDefinitions>\n"
    line_start = doc.raw.rfind(b"\n", 0, root.close) + 1
    if doc.raw[line_start:root.close].strip():  # the end tag shares its line with content
        return root.close, root.close, "\n" + text
    return line_start, line_start, text


def _remove_element(doc: DeviceSetFile, i: int) -> tuple[int, int, str]:
    """Delete an element (with its line when it stands alone on it, and planecal's comment before it)."""
    t = doc.tags[i]
    end = t.end if t.close is None else doc.raw.index(b">", t.close) + 1
    start = t.start
    line_start = doc.raw.rfind(b"\n", 0, start) + 1
    line_end = doc.raw.find(b"\n", end)
    if not doc.raw[line_start:start].strip() and (line_end < 0 or not doc.raw[end:line_end].strip()):
        start, end = line_start, (len(doc.raw) if line_end < 0 else line_end + 1)
        old = _comment_before(doc, t.start)
        if old:
            start = old[0]
    return start, end, ""


def _offset_edit(doc: DeviceSetFile, tracker_lag_s: float, video_device, report: ExportReport) -> tuple[int, int, str]:
    devices = doc.find("Device")

    def sources(i, kind):
        return [s for ds in doc.find("DataSources", i) for s in doc.find("DataSource", ds)
                if doc.tags[s].attrs.get("Type", "").lower() == kind]

    video = [i for i in devices if sources(i, "video")]
    if video_device is not None:
        chosen = [i for i in devices if doc.tags[i].attrs.get("Id") == video_device]
        if not chosen:
            ids = ", ".join(doc.tags[i].attrs.get("Id", "?") for i in devices)
            raise DatasetError(f"{doc.path}: no Device with Id {video_device!r} (devices: {ids})")
        video = chosen
    if not video:
        raise DatasetError(f"{doc.path}: no Device with a <DataSource Type=\"Video\">: nowhere to put LocalTimeOffsetSec")
    if len(video) > 1:
        ids = ", ".join(doc.tags[i].attrs.get("Id", "?") for i in video)
        raise DatasetError(f"{doc.path}: several video devices ({ids}): choose one with --video-device")
    i = video[0]
    t = doc.tags[i]
    dev = t.attrs.get("Id", "?")
    if sources(i, "tool") or "TRANSFORM" in t.attrs.get("UseData", "").upper():
        raise DatasetError(
            f"{doc.path}: Device {dev!r} delivers both the video and the poses; LocalTimeOffsetSec shifts all of a "
            "device's data together, so it cannot compensate a lag between them (the lag was measured between "
            "separate video and tracker devices)")
    try:
        cur = float(t.attrs.get("LocalTimeOffsetSec", "0"))
    except ValueError:
        raise DatasetError(f"{doc.path}: Device {dev!r}: LocalTimeOffsetSec = {t.attrs['LocalTimeOffsetSec']!r} is "
                           "not a number") from None
    new = video_local_time_offset_sec(tracker_lag_s, cur)
    report.offset = {"device": dev, "old": cur, "new": new, "tracker_lag_s": float(tracker_lag_s)}
    return t.start, t.end, set_attributes(doc.text(t.start, t.end), {"LocalTimeOffsetSec": f"{new:.6f}"})


def _check_only_intended_changes(doc: DeviceSetFile, out: bytes, pairs, removed) -> None:
    """Parse the result and compare it with the original: only the calibration's Transforms (the
    ``pairs`` written, the ``removed`` ones) and the video device's LocalTimeOffsetSec may differ
    (a defect here is planecal's)."""
    touched = [{_cap(a), _cap(b)} for a, b in list(pairs) + list(removed)]

    def ours(e):
        return e.tag == "Transform" and {_cap(e.get("From", "")), _cap(e.get("To", ""))} in touched

    a = [x for x in ET.fromstring(doc.raw).iter() if not ours(x)]
    added_cd = not any(x.tag == "CoordinateDefinitions" for x in a)  # a block planecal added
    b = [x for x in ET.fromstring(out).iter() if not ours(x) and not (added_cd and x.tag == "CoordinateDefinitions")]
    sig = [[(e.tag, {k: v for k, v in e.attrib.items() if not (e.tag == "Device" and k == "LocalTimeOffsetSec")})
            for e in side] for side in (a, b)]
    mine = [e for e in ET.fromstring(out).iter() if ours(e)]
    if sig[0] != sig[1] or len(mine) != len(pairs):
        raise AssertionError(f"{doc.path}: the export changed more than the calibration and the time offset")
