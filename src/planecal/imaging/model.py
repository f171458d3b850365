"""The image formation in the measurement model: which speed of sound a calibration is for.

Two models are selectable (config ``imaging_model.kind``; docs/imaging_model.md):

- ``scan_geometry`` (the default): the scanner's image formation is part of the model. An echo
  recorded in the calibration medium (speed ``c``) is moved along its scan line to where the
  scanner would show it in a medium of its own speed ``c0``: range beyond the face times
  ``c / c0``, about the fan's apex and face radius (curvilinear) or face row (linear), read off
  the fan mask (:mod:`planecal.scan_geometry`). At ``c0`` the display is an exact affine grid of
  the scan plane, so the 8 parameters estimated (rotation and translation of the display grid,
  the two pixel spacings) are a rigid transducer-to-marker transform and the spacings, exactly,
  and the calibration estimated is the one for images taken at the scanner's own speed (soft
  tissue). The paper's minimal solvers, RANSAC and LM run unchanged on the moved echoes.
- ``affine``: the paper's 8-DOF model: the calibration is fitted to the echoes as recorded, and
  is the calibration for the calibration medium; the non-affine range map of a curvilinear probe
  in water (0.17-0.19 mm RMS over the fan) is left to the residuals.

Either way :meth:`ImagingModel.media` gives the calibration for the imaging medium (what PLUS and
3D Slicer load) and for the calibration medium, each named with its speed
(:mod:`planecal.imaging.media`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from planecal.scan_geometry import ScanGeometry

__all__ = ["MODEL_KINDS", "ImagingModel", "dataset_estimate_speed", "document_estimate_speed", "imaging_model_for"]

MODEL_KINDS = ("scan_geometry", "affine")


@dataclass(frozen=True)
class ImagingModel:
    """How a sequence's images were formed, and which speed the calibration is estimated for.

    Attributes
    ----------
    kind : {"scan_geometry", "affine"}
    geometry : ScanGeometry
        The images' scan geometry (apex and face radius, or face row; the fan's extent).
    scanner_speed, calibration_speed, imaging_speed : float
        m/s: the scanner's own; the medium the calibration frames were taken in; the medium the
        user images in (what the exported matrix is for; default the scanner's own).
    image_size : (w, h)
        px.
    depth_mm : float or None
        The depth set on the scanner (``ultrasound.depth_mm``).
    nominal_spacing_mm : (2,) or None
        The scanner's declared spacing, mm/px.
    """

    kind: str
    geometry: ScanGeometry
    scanner_speed: float
    calibration_speed: float
    imaging_speed: float
    image_size: tuple
    depth_mm: float | None = None
    nominal_spacing_mm: tuple | None = None

    def __post_init__(self):
        if self.kind not in MODEL_KINDS:
            raise ValueError(f"imaging model kind must be one of {', '.join(MODEL_KINDS)}, got {self.kind!r}")

    @property
    def estimate_speed(self) -> float:
        """The speed (m/s) of the medium the estimated calibration is for."""
        return float(self.scanner_speed if self.kind == "scan_geometry" else self.calibration_speed)

    @property
    def measurement_ratio(self) -> float:
        """The factor on range beyond the face that takes a recorded echo to the estimate's display."""
        return float(self.calibration_speed) / self.estimate_speed

    def to_estimate_display(self, uv) -> np.ndarray:
        """Pixels (..., 2) of the calibration frames -> where an image at :attr:`estimate_speed` shows them."""
        return self.geometry.remap(uv, self.measurement_ratio)

    def with_imaging_speed(self, speed: float) -> ImagingModel:
        return replace(self, imaging_speed=float(speed))

    def for_medium(self, cal, speed: float, covariance=None):
        """:class:`~planecal.imaging.media.MediumCalibration` for images taken at ``speed``."""
        from planecal.imaging.media import calibration_for_medium

        return calibration_for_medium(cal, self.geometry, estimate_speed=self.estimate_speed, speed=speed,
                                      image_size=self.image_size, covariance=covariance)

    def media(self, cal, covariance=None) -> dict:
        """The document's ``media`` section: the calibration for the imaging medium (exported) and
        for the calibration medium, each with its speed, depth and affine-fit residual."""
        out = {}
        for key, speed, what in (
                ("imaging_medium", self.imaging_speed,
                 "images taken in the imaging medium (speed_of_sound_m_s.imaging_medium; default the scanner's own "
                 "speed, soft tissue): the matrix written for PLUS (*_plus.xml, export-plus) and 3D Slicer (*.tfm)"),
                ("calibration_medium", self.calibration_speed,
                 "images taken in the medium the calibration frames were taken in (water): not for patients")):
            m = self.for_medium(cal, speed, covariance if key == "imaging_medium" else None)
            entry = {"speed_m_s": float(speed), "for": what, **m.calibration.to_dict(),
                     "affine_fit_rms_mm": m.fit_rms_mm, "affine_fit_max_mm": m.fit_max_mm,
                     "depth_mm": self.depth_mm, "image_size": [int(x) for x in self.image_size]}
            if m.covariance is not None:
                entry["covariance"] = m.covariance.tolist()
            out[key] = entry
        return out

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "estimated_for_speed_m_s": self.estimate_speed,
            "scanner_speed_m_s": float(self.scanner_speed),
            "calibration_medium_m_s": float(self.calibration_speed),
            "imaging_medium_m_s": float(self.imaging_speed),
            "image_size": [int(x) for x in self.image_size],
            "depth_mm": None if self.depth_mm is None else float(self.depth_mm),
            "nominal_spacing_mm": None if self.nominal_spacing_mm is None else [float(x) for x in self.nominal_spacing_mm],
            "scan_geometry": self.geometry.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> ImagingModel:
        return cls(
            kind=d["kind"],
            geometry=ScanGeometry.from_dict(d["scan_geometry"]),
            scanner_speed=float(d["scanner_speed_m_s"]),
            calibration_speed=float(d["calibration_medium_m_s"]),
            imaging_speed=float(d["imaging_medium_m_s"]),
            image_size=tuple(int(x) for x in d["image_size"]),
            depth_mm=d.get("depth_mm"),
            nominal_spacing_mm=None if d.get("nominal_spacing_mm") is None else tuple(d["nominal_spacing_mm"]),
        )


def imaging_model_for(meas, kind: str) -> ImagingModel | None:
    """The imaging model of a sequence's measurements, or None when they do not say how their
    images were formed (synthetic measurements without speeds, geometry or image size: the
    calibration is then the 8-DOF fit of the measurements as given)."""
    speeds = getattr(meas, "speeds", None)
    if not speeds or meas.geometry is None or meas.image_size is None:
        return None
    return ImagingModel(kind=kind, geometry=meas.geometry, scanner_speed=float(speeds["scanner"]),
                        calibration_speed=float(speeds["calibration_medium"]),
                        imaging_speed=float(speeds.get("imaging_medium") or speeds["scanner"]),
                        image_size=tuple(int(round(x)) for x in meas.image_size), depth_mm=meas.depth_mm,
                        nominal_spacing_mm=meas.nominal_spacing_mm)


def dataset_estimate_speed(ds, kind: str) -> float:
    """The speed of sound (m/s) a dataset's calibrations are estimated for under the model ``kind``:
    the scanner's own with ``scan_geometry``, the calibration medium's with ``affine``."""
    if kind not in MODEL_KINDS:
        raise ValueError(f"imaging model kind must be one of {', '.join(MODEL_KINDS)}, got {kind!r}")
    sos = ds.speed_of_sound
    return float(sos.scanner if kind == "scan_geometry" else sos.calibration_medium)


def document_estimate_speed(doc: dict, default: float) -> float:
    """The speed of sound (m/s) a calibration document's (or an outcome dict's) top-level
    calibration is for; ``default`` for a document that does not record it (the calibration
    medium's, as planecal wrote before it modelled the scanner's geometry)."""
    im = doc.get("imaging_model") or {}
    v = im.get("estimated_for_speed_m_s")
    return float(default if v is None else v)
