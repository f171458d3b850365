"""Accuracy of a calibration: point reconstruction accuracy (PRA) on a wire phantom,
reprojection error, and error against a reference or ground-truth calibration.

PRA (paper section 6.1): a wire blob at pixel ``uv`` of a validation frame is
reconstructed in the station (camera) frame with the calibration; the wire's known line
meets the calibrated scan plane at one point; PRA is the distance between the two, which
lies in the scan plane (mm). The reprojection error is the distance in pixels between the
blob and that intersection point mapped back into the image.

The calibration is made in water; the validation frames are taken in the wire phantom's
gel, where sound is faster. :class:`SoundSpeedCorrection` accounts for it, either as the
paper did (image scales times ``c_validation / c_calibration``, method ``"scale"``), or as
the scanner's physics has it (ranges along each scan line from the virtual apex, method
``"scanline"``; see :mod:`planecal.scan_geometry`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration
from planecal.evaluation.sound_speed import SoundSpeedCorrection


@dataclass(frozen=True)
class PRAResult:
    """Per validation point results (V points).

    Attributes
    ----------
    pra_mm : (V,) distance between reconstructed point and wire-plane intersection.
    reprojection_px : (V,) distance in the image between the blob and the intersection.
    reconstructed : (V, 3) reconstructed points, station frame, mm.
    intersection : (V, 3) wire / calibrated-plane intersections, station frame, mm.
    intersection_uv : (V, 2) the intersections in the image, px.
    """

    pra_mm: np.ndarray
    reprojection_px: np.ndarray
    reconstructed: np.ndarray
    intersection: np.ndarray
    intersection_uv: np.ndarray


def pra(cal: Calibration, station_from_marker, uv, wire_point, wire_direction, correction: SoundSpeedCorrection | None = None) -> PRAResult:
    """PRA and reprojection error of wire detections under a calibration.

    Parameters
    ----------
    cal : Calibration
        ``marker_from_image`` (in the calibration medium when ``correction`` is given, else
        valid as it is for the validation images).
    station_from_marker : array_like, shape (V, 4, 4)
        Probe marker pose of the frame each point comes from.
    uv : array_like, shape (V, 2)
        Detected wire centres, px.
    wire_point, wire_direction : array_like, shape (V, 3)
        The matched wire's line in the station frame (a point and a direction).
    correction : SoundSpeedCorrection, optional

    Returns
    -------
    PRAResult
        NaN where a wire is parallel to the scan plane (``|cos|`` of its angle to the plane's
        normal below 1e-9).
    """
    T = np.asarray(station_from_marker, dtype=float)
    uv = np.asarray(uv, dtype=float)
    uv_c = uv
    if correction is not None:
        cal = correction.calibration(cal)
        uv_c = correction.to_calibration_image(uv)
    p = np.asarray(wire_point, dtype=float)
    d = np.asarray(wire_direction, dtype=float)
    S = T @ cal.matrix  # station_from_image (V, 4, 4)
    rec = np.einsum("vij,vj->vi", S[:, :3, :2], uv_c) + S[:, :3, 3]
    normal = T[:, :3, :3] @ cal.rotation[:, 2]  # scan-plane normal, station frame
    origin = S[:, :3, 3]
    nd = np.einsum("vi,vi->v", normal, d)
    # a wire in (or within rounding of) the scan plane meets it nowhere or everywhere: NaN,
    # not the rounding noise that 0 / 1e-17 would give
    nd = np.where(np.abs(nd) > 1e-9 * np.linalg.norm(d, axis=1), nd, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.einsum("vi,vi->v", normal, origin - p) / nd
    inter = p + s[:, None] * d
    marker_pts = np.einsum("vji,vj->vi", T[:, :3, :3], inter - T[:, :3, 3])  # R^T (X - t)
    inter_uv, _ = cal.marker_to_image(marker_pts)
    if correction is not None:
        inter_uv = correction.to_validation_image(inter_uv)
    return PRAResult(
        pra_mm=np.linalg.norm(rec - inter, axis=1),
        reprojection_px=np.linalg.norm(uv - inter_uv, axis=1),
        reconstructed=rec,
        intersection=inter,
        intersection_uv=inter_uv,
    )


def point_errors(cal: Calibration, station_from_marker, uv, true_station_xyz, correction: SoundSpeedCorrection | None = None) -> np.ndarray:
    """Distance (V,) between points reconstructed from ``uv`` and their true positions, mm."""
    T = np.asarray(station_from_marker, dtype=float)
    uv = np.asarray(uv, float)
    if correction is not None:
        cal = correction.calibration(cal)
        uv = correction.to_calibration_image(uv)
    S = T @ cal.matrix
    rec = np.einsum("vij,vj->vi", S[:, :3, :2], uv) + S[:, :3, 3]
    return np.linalg.norm(rec - np.asarray(true_station_xyz, float), axis=1)


