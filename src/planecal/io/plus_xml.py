"""The calibration as a PLUS toolkit ``ImageToProbe`` transform.

PLUS names the tracking marker ``Probe`` and the image ``Image``; the calibration is the
``ImageToProbe`` transform, which is exactly ``marker_from_image`` (MF pixels -> mm, scale
included). :func:`plus_transform_xml` writes it in a ``<CoordinateDefinitions>`` element (a
fragment to paste into a PLUS device-set configuration; ``planecal export-plus`` writes it into
one, see :mod:`planecal.io.plus_config`), with the attributes fCal writes:

- ``Error``: fCal stores its mean 3-D reprojection error (mm) on validation frames there
  (``vtkPlusProbeCalibrationAlgo``: ``ReprojectionError3DMean``). planecal writes
  :func:`transform_error_mm`: the median over the image of the misfit-aware (jackknife) 1-sigma
  uncertainty of a mapped point, mm (``uncertainty.point_error_mm.p50`` of the calibration
  document), the figure a PLUS user compares with fCal's. Without it, no ``Error``.
- ``Date``: fCal's format, ``%m%d%y_%H%M%S`` in local time (``vtkIGSIOAccurateTimer::
  GetDateAndTimeString``, e.g. ``010214_115636``); :func:`plus_date`.
"""

from __future__ import annotations

import os
import time

import numpy as np

from planecal.calibration import Calibration

PLUS_DATE_FORMAT = "%m%d%y_%H%M%S"


def plus_date(when: float | None = None) -> str:
    """fCal's ``Date`` of a transform: ``%m%d%y_%H%M%S``, local time.

    Parameters
    ----------
    when : float, optional
        Seconds since the epoch. Default: ``SOURCE_DATE_EPOCH`` when that environment variable
        is set (the reproducible-builds convention: reruns write identical files), else now.
    """
    if when is None:
        env = os.environ.get("SOURCE_DATE_EPOCH")
        when = float(env) if env else time.time()
    return time.strftime(PLUS_DATE_FORMAT, time.localtime(when))


def transform_error_mm(uncertainty: dict | None) -> float | None:
    """The figure written as PLUS's ``Error``, mm: ``point_error_mm.p50`` of a calibration's
    misfit-aware uncertainty (``CalibrationOutcome.uncertainty`` or the document's
    ``uncertainty``), or None when it was not computed."""
    pe = (uncertainty or {}).get("point_error_mm") or {}
    v = pe.get("p50")
    return None if v is None or not np.isfinite(v) else float(v)


def format_matrix_attribute(M, indent: str) -> str:
    """A PLUS ``Matrix`` attribute value: a newline, then the 4 rows (tab-separated, as fCal
    writes them), each preceded by ``indent``."""
    M = np.asarray(M, dtype=float).reshape(4, 4)
    return "\n" + "\n".join(indent + "\t".join(f"{x:.12g}" for x in row) for row in M)


def transform_element(M, *, from_frame: str = "Image", to_frame: str = "Probe", error_mm: float | None = None,
                      date: str | None = None, indent: str = "    ") -> str:
    """One ``<Transform From=.. To=.. Matrix=.. Error=.. Date=../>`` element, laid out as fCal
    writes it (``indent`` before the tag)."""
    att = indent + "  "
    lines = [f'{indent}<Transform From="{from_frame}" To="{to_frame}"',
             f'{att}Matrix="{format_matrix_attribute(M, att + "  ")}"']
    tail = " ".join(([f'Error="{error_mm:.6g}"'] if error_mm is not None else []) + ([f'Date="{date}"'] if date else []))
    if tail:
        lines.append(att + tail + " />")
    else:
        lines[-1] += " />"
    return "\n".join(lines)


def xml_comment(text: str, indent: str = "    ") -> str:
    """``<!-- text -->`` with ``--`` (not allowed inside an XML comment) written as ``- -``."""
    body = " ".join(str(text).split()).replace("--", "- -")
    return f"{indent}<!-- {body} -->"


def plus_transform_xml(cal: Calibration, *, error_mm: float | None = None, date: str | None = None,
                       comment: str | None = None) -> str:
    """XML text ``<CoordinateDefinitions><Transform From="Image" To="Probe" .../>``.

    Parameters
    ----------
    cal : Calibration
    error_mm : float, optional
        Written as ``Error`` (see the module docstring: :func:`transform_error_mm`).
    date : str, optional
        ``Date`` attribute (:func:`plus_date`); omitted when None.
    comment : str, optional
        An XML comment before the transform (what it is for: the medium, the depth, the verdict).
    """
    lines = ["<CoordinateDefinitions>"]
    if comment:
        lines += [xml_comment(c) for c in str(comment).split("\n") if c.strip()]
    lines.append(transform_element(cal.matrix, error_mm=error_mm, date=date))
    return "\n".join(lines) + "\n</CoordinateDefinitions>\n"


def read_plus_transform(xml_text: str, from_frame: str = "Image", to_frame: str = "Probe") -> np.ndarray:
    """The 4x4 matrix of a ``<Transform From=.. To=..>`` element in PLUS XML text."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml_text)
    for el in root.iter("Transform"):
        if el.get("From") == from_frame and el.get("To") == to_frame:
            return np.array([float(x) for x in el.get("Matrix").split()]).reshape(4, 4)
    raise KeyError(f"no Transform From={from_frame!r} To={to_frame!r}")
