"""The calibration document, ``calibration.json``: one writer for the CLI and the pipeline.

``planecal calibrate`` and the pipeline's ``calibrate_all`` rule both write the document
with :func:`write_calibration`, so its keys are the same wherever it comes from, and the same
transform beside it for PLUS (``*_plus.xml``, :mod:`planecal.io.plus_xml`) and 3D Slicer
(``*_ImageToProbe.tfm``, :mod:`planecal.io.slicer`). Every key is described in
``docs/calibration_document.md``; add a key there when you add it here.

Examples
--------
>>> from planecal.io.calibration_document import calibration_document
>>> doc = calibration_document(outcome, dataset="sim_default", sequence="single_plane")  # doctest: +SKIP
>>> doc["matrix"]                    # doctest: +SKIP
[[...], [...], [...], [0.0, 0.0, 0.0, 1.0]]
"""

from __future__ import annotations

import json
from pathlib import Path

from planecal.io.atomic import write_json, write_text
from planecal.io.plus_xml import plus_date, plus_transform_xml, transform_error_mm
from planecal.io.slicer import slicer_path, write_slicer_transform

UNITS = {"rotation": "1 (rotation matrix)", "translation": "mm", "scale": "mm/px", "matrix": "px -> mm",
         "std": "rx, ry, rz: rad; tx, ty, tz: mm; ax, ay: mm/px", "covariance": "rad, mm, mm/px", "rms_px": "px",
         "threshold_px": "px"}
CONVENTION = "X_marker = R @ (ax*u, ay*v, 0) + t; matrix = marker_from_image (PLUS ImageToProbe)"


def calibration_document(outcome, *, dataset: str, sequence: str, kind: str | None = None, extra: dict | None = None,
                         dropped=None) -> dict:
    """The JSON-ready calibration document of one calibration.

    Parameters
    ----------
    outcome : planecal.estimation.procedure.CalibrationOutcome
        The calibration with its uncertainty, inliers, warnings (and, where computed,
        diagnostics and uncertainty).
    dataset, sequence : str
        Where the calibration comes from.
    kind : {"single_plane", "multi_plane"}, optional
        The sequence's phantom kind.
    extra : dict, optional
        Further top-level keys (for example the estimated plane of an unknown-plane
        calibration); they must not overwrite the standard ones.
    dropped : list of (frame id, reason), optional
        The sequence's frames left out before the calibration (unreadable image, invalid
        pose, board not found, ...), written as ``dropped_frames``.

    Returns
    -------
    dict
        ``dataset``, ``sequence``, ``kind``, ``version``, ``units``, ``convention``, then the
        keys of :meth:`CalibrationOutcome.to_dict` (``rotation``, ``translation``, ``scale``,
        ``matrix``, ``covariance``, ``std``, ``rms_px``, ``inlier_frames``, ``threshold_px``,
        ``warnings``, ...), ``dropped_frames`` (``[[frame id, reason], ...]``), then ``extra``.
    """
    from planecal import __version__

    doc = {"dataset": str(dataset), "sequence": str(sequence), "kind": kind, "version": __version__,
           "units": dict(UNITS), "convention": CONVENTION}
    body = outcome.to_dict()
    clash = set(doc) & set(body)
    if clash:
        raise ValueError(f"calibration document: outcome keys {sorted(clash)} clash with the header keys")
    doc.update(body)
    doc["dropped_frames"] = [[int(i), str(why)] for i, why in (dropped or [])]
    for k, v in (extra or {}).items():
        if k in doc:
            raise ValueError(f"calibration document: extra key {k!r} would overwrite a standard key")
        doc[k] = v
    return doc


def plus_xml_path(json_path) -> Path:
    """Where the PLUS XML goes beside ``json_path``: ``calibration.json`` ->
    ``calibration_plus.xml``, ``x_calibration.json`` -> ``x_calibration_plus.xml``."""
    p = Path(json_path)
    return p.with_name(p.stem + "_plus.xml")


def write_calibration(json_path, outcome, *, dataset: str, sequence: str, kind: str | None = None,
                      extra: dict | None = None, xml_path=None, tfm_path=None, dropped=None, date: str | None = None) -> dict:
    """Write the calibration document and the same transform for PLUS and 3D Slicer (atomically).

    Parameters
    ----------
    json_path : path
        The document.
    outcome, dataset, sequence, kind, extra, dropped
        As for :func:`calibration_document`.
    xml_path : path, optional
        The PLUS ``ImageToProbe`` transform (default :func:`plus_xml_path` of ``json_path``), with
        ``Error`` = :func:`~planecal.io.plus_xml.transform_error_mm` (mm) and ``Date``.
    tfm_path : path, optional
        The ITK transform file 3D Slicer loads as the ImageToProbe transform (default
        :func:`~planecal.io.slicer.slicer_path` of ``json_path``, ``<stem>_ImageToProbe.tfm``).
    date : str, optional
        The PLUS ``Date`` (default :func:`~planecal.io.plus_xml.plus_date`: now, or
        ``SOURCE_DATE_EPOCH``).

    Returns
    -------
    dict
        The document written.
    """
    doc = calibration_document(outcome, dataset=dataset, sequence=sequence, kind=kind, extra=extra, dropped=dropped)
    exported = exported_calibration(doc)
    write_json(json_path, doc)
    write_text(xml_path if xml_path is not None else plus_xml_path(json_path),
               plus_transform_xml(exported, error_mm=transform_error_mm(outcome.uncertainty),
                                  date=date or plus_date(), comment=export_comment(doc) + "; " + verdict_comment(doc)))
    write_slicer_transform(tfm_path if tfm_path is not None else slicer_path(json_path), exported.matrix)
    return doc


def exported_matrix(doc: dict):
    """The 4 x 4 ``marker_from_image`` a document gives PLUS and 3D Slicer (:func:`exported_calibration`'s
    matrix; a document with only a ``matrix`` gives that)."""
    import numpy as np

    m = (doc.get("media") or {}).get("imaging_medium") or doc
    return np.asarray(m["matrix"], float)


def exported_calibration(doc: dict):
    """The calibration a document gives PLUS and 3D Slicer: the one for the imaging medium
    (``media.imaging_medium``), or, in a document without media (written before planecal
    modelled the imaging medium, or from measurements that do not say), its top-level one."""
    from planecal.calibration import Calibration

    m = (doc.get("media") or {}).get("imaging_medium") or doc
    return Calibration.from_dict(m)


def verdict_problem(doc: dict) -> tuple[str, list[str]] | None:
    """``(what, reasons)`` when a document's calibration is not confident or is inconsistent, else None."""
    d = doc.get("diagnostics") or {}
    if d.get("consistent") is False:
        return "INCONSISTENT with its data", list(d.get("inconsistencies") or []) + list(d.get("reasons") or [])
    if d.get("confident") is False:
        return "not confident", list(d.get("reasons") or doc.get("warnings") or [])
    if "confident" not in d:
        return "without a verdict (no diagnostics in the document)", []
    return None


def verdict_comment(doc: dict) -> str:
    """The verdict in one line, for the XML comment beside the transform."""
    v = verdict_problem(doc)
    if v is None:
        return "verdict: confident"
    what, reasons = v
    return f"verdict: {what}" + (f": {reasons[0]}" if reasons else "") + (f" (and {len(reasons) - 1} more)" if len(reasons) > 1 else "")


def export_comment(doc: dict) -> str:
    """One line for a comment beside the exported transform: which medium and depth it is for."""
    m = (doc.get("media") or {}).get("imaging_medium")
    if not m:
        return (f"planecal calibration of {doc.get('dataset')}/{doc.get('sequence')}: for images taken in the medium "
                "the calibration was made in (this document does not say which)")
    depth = f" at {m['depth_mm']:g} mm depth" if m.get("depth_mm") else ""
    return (f"planecal calibration of {doc.get('dataset')}/{doc.get('sequence')}: for images taken at "
            f"{m['speed_m_s']:g} m/s (the imaging medium){depth}, {m['image_size'][0]}x{m['image_size'][1]} px")


def read_calibration(path):
    """Read a calibration document back: ``(document dict, CalibrationOutcome)``."""
    from planecal.estimation.outcome import CalibrationOutcome

    doc = json.loads(Path(path).read_text())
    return doc, CalibrationOutcome.from_dict(doc)
