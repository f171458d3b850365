"""The same probe's calibration at another depth or zoom, from one calibration and the target's fan.

Changing the depth (or the zoom) on a scanner changes only how the scan converter samples the
scan plane: a new pixel spacing and a new position of the fan in the image. The transducer and
its mount on the tracking marker do not move. With the scan-geometry model the estimated
calibration is ``X_marker = R (ax u, ay v, 0) + t`` at the scanner's own speed, the display grid
of the scan plane: the transducer's origin (the fan's apex for a curvilinear probe, the centre
of the face row for a linear one) sits at ``t_o = R (ax u_o, ay v_o, 0) + t`` and the rotation
``R`` is the transducer's. At the target, with its spacing ``(ax', ay')`` and origin pixel
``(u_o', v_o')``, the calibration is ``R (ax' u, ay' v, 0) + t_o - R (ax' u_o', ay' v_o', 0)``.

What the target gives (:class:`TargetImages`):

- the origin pixel: read off its fan (a fan mask, or the fan its images outline);
- the zoom ``ax' / ax``, ``ay' / ay``: the ratio of the declared nominal spacings (the scanner's
  own numbers at both depths; what a transfer assumes), else, for a curvilinear probe, the ratio
  of the face's distance from the apex in pixels (the face radius is a property of the probe),
  else the ratio of the declared depths over the fans' depths in pixels.

Refused (:class:`planecal.errors.DatasetError`, naming both): another kind of probe (linear vs
curvilinear), another fan angle, another face radius (the target's fan at its spacing), a zoom
from the declared spacings that the target's own fan contradicts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import DatasetError
from planecal.imaging.media import conversion_jacobian
from planecal.scan_geometry import ScanGeometry

__all__ = ["TargetImages", "TransferResult", "apply_transfer", "origin_px", "transfer_calibration", "FAN_ANGLE_TOL_DEG", "RADIUS_TOL", "ZOOM_TOL"]

#: Largest difference of the fans' opening angles (deg) for one probe: the mask's angle is good
#: to about 0.1 deg on a 480-row image; probes' fields of view differ by 10 deg or more.
FAN_ANGLE_TOL_DEG = 2.0
#: Largest relative difference of the face radius (apex to face) for one probe.
RADIUS_TOL = 0.03
#: Largest relative difference between the zoom from the declared spacings and the target's own fan.
ZOOM_TOL = 0.02


@dataclass(frozen=True)
class TargetImages:
    """The images a calibration is transferred to.

    Attributes
    ----------
    name : str
        What they are (a dataset folder, a recording), for messages.
    geometry : ScanGeometry
        Their fan (the nominal spacing, or the recording's, in ``spacing_mm``).
    image_size : (w, h)
    nominal_spacing_mm : (2,) or None
        The scanner's declared spacing at this depth.
    depth_mm : float or None
        The declared depth.
    """

    name: str
    geometry: ScanGeometry
    image_size: tuple
    nominal_spacing_mm: tuple | None = None
    depth_mm: float | None = None


@dataclass(frozen=True)
class TransferResult:
    """A transferred calibration.

    Attributes
    ----------
    calibration : Calibration
        For the target images, at the speed the source calibration is for.
    zoom : ndarray, shape (2,)
        ``(ax' / ax, ay' / ay)``.
    zoom_source : str
        Where the zoom came from.
    assumptions : list of str
        What the transfer assumed, in words.
    checks : dict
        The probe-geometry comparisons (fan angle, face radius, zoom against the fan).
    jacobian : ndarray, shape (8, 8)
        d(target params) / d(source params), over ``(rotvec, t, ax, ay)``.
    """

    calibration: Calibration
    zoom: np.ndarray
    zoom_source: str
    assumptions: list = field(default_factory=list)
    checks: dict = field(default_factory=dict)
    jacobian: np.ndarray | None = None


def origin_px(g: ScanGeometry, image_size) -> np.ndarray:
    """The transducer's origin in pixels: the apex (curvilinear), or the centre of the face row
    (linear: the imaged columns' midpoint, the image's centre column when they are unknown)."""
    if g.kind == "curvilinear":
        return np.asarray(g.apex_px, float)
    cols = g.columns if g.columns is not None else (-0.5, float(image_size[0]) - 0.5)
    return np.array([0.5 * (float(cols[0]) + float(cols[1])), float(g.face_row if g.face_row is not None else -0.5)])


def _face_px(g: ScanGeometry) -> float:
    """The face's distance from the apex along the rows, px (curvilinear)."""
    return float(g.radius_mm) / float(np.asarray(g.spacing_mm, float)[1])


def _zoom(source: ScanGeometry, src_nominal, src_depth, target: TargetImages, checks: dict, assumptions: list,
          src_name: str = "the calibration"):
    """``(zoom (2,), where it came from)``; the cross-check against the target's fan in ``checks``."""
    fan_zoom = None
    if source.kind == "curvilinear" and target.geometry.kind == "curvilinear":
        fan_zoom = _face_px(source) / _face_px(target.geometry)
        fan_what = "the face's distance from the apex in pixels"
    elif (src_depth and target.depth_mm and source.fan_depth_mm and target.geometry.fan_depth_mm
          and target.geometry.source and not target.geometry.source.startswith("assumed")):
        # fan depths in px: their mm over their own spacing's rows
        px_s = source.fan_depth_mm / float(np.asarray(source.spacing_mm, float)[1])
        px_t = target.geometry.fan_depth_mm / float(np.asarray(target.geometry.spacing_mm, float)[1])
        fan_zoom = (float(target.depth_mm) / px_t) / (float(src_depth) / px_s)
        fan_what = "the declared depths over the fans' depths in pixels"
    if src_nominal is not None and target.nominal_spacing_mm is not None:
        z = np.asarray(target.nominal_spacing_mm, float) / np.asarray(src_nominal, float)
        assumptions.append(f"the scanner's nominal spacing is right in ratio at both depths: "
                           f"{np.round(src_nominal, 5).tolist()} -> {np.round(target.nominal_spacing_mm, 5).tolist()} mm/px "
                           f"(zoom x {z[0]:.4f}, y {z[1]:.4f}); the frame grabber's resampling is the same")
        if fan_zoom is not None:
            rel = float(z[1] / fan_zoom - 1.0)
            checks["zoom_from_fan"] = {"zoom": fan_zoom, "from": fan_what, "declared_zoom": float(z[1]), "difference": rel}
            if abs(rel) > ZOOM_TOL:
                raise DatasetError(
                    f"{target.name}: ultrasound.nominal_spacing_mm: the declared spacing zooms the image x {z[1]:.4f} "
                    f"from the calibration's ({src_name}), but the target's own fan ({fan_what}) says x {fan_zoom:.4f} "
                    f"({100 * rel:+.1f} %): correct the nominal spacing of one of them, or give none and let the fan decide")
        return z, "the declared nominal spacings"
    if fan_zoom is None:
        raise DatasetError(
            f"{target.name}: the zoom from the calibration's images ({src_name}) to these cannot be told: give the target's "
            "ultrasound.nominal_spacing_mm (and the calibration's dataset its own), or a fan mask of a curvilinear probe")
    assumptions.append(f"the zoom is the same on both axes, read off {fan_what}: x {fan_zoom:.4f}")
    return np.array([fan_zoom, fan_zoom]), fan_what


def _check_probe(source: ScanGeometry, target: TargetImages, zoom, src_name: str, checks: dict) -> None:
    """Refuse a target whose probe geometry contradicts the calibration's (naming both)."""
    tg = target.geometry
    if source.kind != tg.kind:
        raise DatasetError(f"{target.name}: its images are those of a {tg.kind} probe, the calibration ({src_name}) "
                           f"is of a {source.kind} one: another probe; calibrate it")
    if source.kind != "curvilinear":
        return
    if source.half_angle_rad is not None and tg.half_angle_rad is not None:
        a_s, a_t = np.degrees(2 * source.half_angle_rad), np.degrees(2 * tg.half_angle_rad)
        checks["fan_angle_deg"] = {"calibration": float(a_s), "target": float(a_t)}
        if abs(a_s - a_t) > FAN_ANGLE_TOL_DEG:
            raise DatasetError(f"{target.name}: its fan opens {a_t:.1f} deg, the calibration's ({src_name}) {a_s:.1f} deg: "
                               "another probe (or another field of view); calibrate it")
    # the target's face radius in mm at the zoomed spacing
    r_t = _face_px(tg) * float(np.asarray(source.spacing_mm, float)[1]) * float(zoom[1])
    r_s = float(source.radius_mm)
    checks["face_radius_mm"] = {"calibration": r_s, "target": r_t}
    if abs(r_t / r_s - 1.0) > RADIUS_TOL:
        raise DatasetError(f"{target.name}: its fan's face lies {r_t:.1f} mm from the apex at its spacing, the "
                           f"calibration's ({src_name}) {r_s:.1f} mm: another probe, or a wrong nominal spacing")


def apply_transfer(cal: Calibration, o_src, o_tgt, zoom) -> Calibration:
    """``cal`` with its origin pixel ``o_src`` moved to ``o_tgt`` and its scales times ``zoom`` (the module docstring)."""
    t_origin = cal.translation + cal.rotation @ np.array([cal.scale[0] * o_src[0], cal.scale[1] * o_src[1], 0.0])
    scale = cal.scale * zoom
    t = t_origin - cal.rotation @ np.array([scale[0] * o_tgt[0], scale[1] * o_tgt[1], 0.0])
    return Calibration(cal.rotation, t, scale)


def transfer_calibration(cal: Calibration, source: ScanGeometry, target: TargetImages, *, source_image_size,
                         source_nominal_spacing_mm=None, source_depth_mm=None, source_name: str = "the calibration"
                         ) -> TransferResult:
    """The calibration ``cal`` (of images with the scan geometry ``source``) for ``target``'s images.

    Parameters
    ----------
    cal : Calibration
        At the scanner's own speed (the scan-geometry model's estimate): the display grid.
    source : ScanGeometry
        The calibration's images' fan (its ``spacing_mm`` the nominal spacing).
    target : TargetImages
    source_image_size : (w, h)
    source_nominal_spacing_mm, source_depth_mm : optional
        The calibration dataset's declared spacing and depth.
    source_name : str
        Names the calibration in messages.

    Raises
    ------
    DatasetError
        The target's probe geometry contradicts the calibration's, or its zoom cannot be told.
    """
    checks, assumptions = {}, []
    zoom, zoom_source = _zoom(source, source_nominal_spacing_mm, source_depth_mm, target, checks, assumptions, source_name)
    _check_probe(source, target, zoom, source_name, checks)
    o_s, o_t = origin_px(source, source_image_size), origin_px(target.geometry, target.image_size)
    for g, who in ((source, "calibration"), (target.geometry, "target")):
        if g.source and g.source.startswith("assumed"):
            assumptions.append(f"the {who}'s images outline no fan: {g.source[len('assumed: '):]}")
    if source.kind == "linear" and (source.columns is None or target.geometry.columns is None):
        assumptions.append("the linear probe's face is centred on the image's imaged columns (or its centre column)")
    out = apply_transfer(cal, o_s, o_t, zoom)
    J = conversion_jacobian(lambda c: apply_transfer(c, o_s, o_t, zoom), cal, out)
    checks["origin_px"] = {"calibration": [float(x) for x in o_s], "target": [float(x) for x in o_t]}
    return TransferResult(out, zoom, zoom_source, assumptions, checks, J)
