"""The calibration as a PLUS toolkit / 3D Slicer transform.

PLUS names the tracking marker ``Probe`` and the image ``Image``; the calibration is the
``ImageToProbe`` transform, which is exactly ``marker_from_image`` (pixels -> mm, scale
included), written in PLUS's ``<CoordinateDefinitions>`` element so the snippet can be pasted
into a PLUS device-set configuration.
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration


def plus_transform_xml(cal: Calibration, *, error_px: float | None = None, date: str | None = None) -> str:
    """XML text ``<CoordinateDefinitions><Transform From="Image" To="Probe" .../>``.

    Parameters
    ----------
    cal : Calibration
    error_px : float, optional
        Written as ``Error`` (PLUS stores the calibration's RMS error there).
    date : str, optional
        ``Date`` attribute (PLUS writes ``YYYY.MM.DD HH:MM``); omitted by default so that
        reruns of the pipeline write identical files.
    """
    M = cal.matrix
    rows = "\n".join("        " + " ".join(f"{x:.10g}" for x in row) for row in M)
    err = f'\n      Error="{error_px:.6g}"' if error_px is not None else ""
    dat = f'\n      Date="{date}"' if date else ""
    return (
        "<CoordinateDefinitions>\n"
        '    <Transform From="Image" To="Probe"\n'
        f'      Matrix="\n{rows}"{err}{dat} />\n'
        "</CoordinateDefinitions>\n"
    )


def read_plus_transform(xml_text: str, from_frame: str = "Image", to_frame: str = "Probe") -> np.ndarray:
    """The 4x4 matrix of a ``<Transform From=.. To=..>`` element in PLUS XML text."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml_text)
    for el in root.iter("Transform"):
        if el.get("From") == from_frame and el.get("To") == to_frame:
            return np.array([float(x) for x in el.get("Matrix").split()]).reshape(4, 4)
    raise KeyError(f"no Transform From={from_frame!r} To={to_frame!r}")
