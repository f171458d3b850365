"""The calibration in the forms PLUS reads: one ``ImageToProbe``, or a rigid ``TransducerToProbe``.

PLUS's transform repository chains what it is given (IGSIO ``vtkIGSIOTransformRepository``); a
depth-independent calibration is the product ``ImageToProbe = TransducerToProbe x ImageToTransducer``
(docs/plus_and_slicer.md, "Every depth"). Three forms:

- ``image-to-probe`` (fCal's, every PLUS version and device): ``<Transform From="Image"
  To="Probe">``, the calibration for one depth and zoom;
- ``transducer`` (every version and device, a frame grabber included): a static ``Image ->
  Transducer`` for this depth, ``[[sx, 0, 0, -ox sx], [0, sy, 0, -oy sy], [0, 0, (sx + sy) / 2, 0],
  [0, 0, 0, 1]]`` as PLUS's ultrasound devices compute it (``vtkPlusUsDevice::CalculateImageToTransducer``),
  with ``(ox, oy)`` the centre of the transducer's face in pixels, and the rigid ``Transducer ->
  Probe``: the same at every depth, so another depth's file differs only in ``Image -> Transducer``
  (``planecal transfer`` gives its spacing and origin);
- ``device``: only the rigid ``Transducer -> Probe`` (``Transd -> Probe`` for ClariusOEM), for a
  device that computes ``Image -> Transducer`` for every frame from the scanner's geometry
  (SonixVideo with ``ImageToTransducerTransformName``, PLUS 2.2 and later; ClariusOEM's ``Transd``
  tool, PLUS 2.10 and later): it is ``ImageToProbe x inv(ImageToTransducer)`` with the device's own
  ``ImageToTransducer`` at the calibration's depth, read from a recording the device made.

A repository must not hold two paths between two frames: writing the transducer forms removes
the file's ``Image -> Probe`` (and the reverse).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.errors import DatasetError

__all__ = ["FORMS", "PlusTransform", "device_form", "image_to_transducer", "transducer_form", "transducer_origin_px"]

FORMS = ("image-to-probe", "transducer", "device")

#: Largest departure of the device form's ``TransducerToProbe`` from a rotation (columns' norms
#: and dot products): the device's pixel spacing against the calibration's scales.
RIGID_TOL = 0.01


@dataclass(frozen=True)
class PlusTransform:
    """One ``<Transform From=.. To=.. Matrix=..>`` to write (``Error``/``Date`` when given)."""

    from_frame: str
    to_frame: str
    matrix: np.ndarray
    error_mm: float | None = None
    date: str | None = None


def transducer_origin_px(geometry, image_size) -> np.ndarray:
    """The centre of the transducer's face in pixels (PLUS's ``Transducer`` origin, "the centre of
    the transducer crystal array"): on the fan's axis at the face radius (curvilinear), or the
    middle of the face row (linear)."""
    if geometry.kind == "curvilinear":
        s = np.asarray(geometry.spacing_mm, float)
        return np.asarray(geometry.apex_px, float) + np.array([0.0, float(geometry.radius_mm) / s[1]])
    from planecal.imaging.transfer import origin_px

    return origin_px(geometry, image_size)


def image_to_transducer(scale, origin_px) -> np.ndarray:
    """PLUS's ``ImageToTransducer`` (4, 4) for pixel spacing ``scale`` (sx, sy) and the face centre
    ``origin_px`` (ox, oy): a scale and a shift, z scaled by the mean spacing."""
    sx, sy = (float(x) for x in scale)
    ox, oy = (float(x) for x in origin_px)
    return np.array([[sx, 0, 0, -ox * sx], [0, sy, 0, -oy * sy], [0, 0, 0.5 * (sx + sy), 0], [0, 0, 0, 1.0]])


def transducer_form(cal, geometry, image_size) -> tuple[np.ndarray, np.ndarray]:
    """``(ImageToTransducer, TransducerToProbe)`` of a calibration (marker_from_image) whose
    images have the scan geometry ``geometry``; the second is exactly rigid."""
    o = transducer_origin_px(geometry, image_size)
    it = image_to_transducer(cal.scale, o)
    tp = np.eye(4)
    tp[:3, :3] = cal.rotation
    tp[:3, 3] = cal.image_to_marker(o)
    return it, tp


def device_form(cal, device_image_to_transducer, *, source: str = "the device") -> np.ndarray:
    """The rigid ``TransducerToProbe`` for a device that gives its own ``ImageToTransducer`` (4, 4)
    at the calibration's depth: ``ImageToProbe x inv(ImageToTransducer)``.

    Raises
    ------
    DatasetError
        The product is not a rotation to within :data:`RIGID_TOL`: the device's pixel spacing is
        not the calibration's (another depth, a resampled image, or a wrong calibration).
    """
    T = np.asarray(device_image_to_transducer, float).reshape(4, 4)
    sx, sy = float(np.linalg.norm(T[:3, 0])), float(np.linalg.norm(T[:3, 1]))
    if not (np.all(np.isfinite(T)) and sx > 0 and sy > 0):
        raise DatasetError(f"{source}: ImageToTransducer is not a finite scale-and-shift transform")
    M = np.asarray(cal.matrix, float).copy()
    M[:3, 2] *= 0.5 * (float(cal.scale[0]) + float(cal.scale[1]))  # as the repository's product has it
    tp = M @ np.linalg.inv(T)
    R = tp[:3, :3]
    off = float(np.abs(R.T @ R - np.eye(3)).max())
    if off > RIGID_TOL:
        raise DatasetError(
            f"{source}: its ImageToTransducer has pixel spacing {sx:.5f} x {sy:.5f} mm, the calibration "
            f"{cal.scale[0]:.5f} x {cal.scale[1]:.5f} mm/px: their product is not rigid (max |R^T R - I| = {off:.3f}); "
            "record with the device at the calibration's depth, or transfer the calibration to the device's depth first")
    U, _, Vt = np.linalg.svd(R)
    tp[:3, :3] = U @ Vt
    return tp


def device_set_frames(doc) -> list[str]:
    """Every coordinate frame a device set names (a :class:`planecal.io.plus_config.DeviceSetFile`):
    its transforms' ``From``/``To``, its tools (``DataSource Type="Tool"``: ``Id``), the devices'
    ``ToolReferenceFrame`` and the ``*CoordinateFrame`` attributes of its algorithms."""
    names = set()
    for t in doc.tags:
        a = t.attrs
        if t.name == "Transform":
            names.update(x for x in (a.get("From"), a.get("To")) if x)
        elif t.name == "DataSource" and a.get("Type", "").lower() == "tool" and a.get("Id"):
            names.add(a["Id"])
        if a.get("ToolReferenceFrame"):
            names.add(a["ToolReferenceFrame"])
        names.update(v for k, v in a.items() if k.endswith("CoordinateFrame") and v)
    return sorted(names, key=str.lower)


@dataclass(frozen=True)
class TransducerDevice:
    """A device that computes ``Image -> <frame>`` for every frame from the scanner's geometry."""

    device_id: str
    device_type: str
    from_frame: str
    to_frame: str
    how: str


def transducer_device(doc) -> TransducerDevice | None:
    """The device set's device that gives ``ImageToTransducer`` per frame, or None: an ultrasound
    device with ``ImageToTransducerTransformName`` (SonixVideo: PLUS 2.2 and later), or a
    ClariusOEM device with a ``Transd`` tool (PLUS 2.10 and later)."""
    import re

    for i, t in enumerate(doc.tags):
        if t.name != "Device":
            continue
        a = t.attrs
        name = a.get("ImageToTransducerTransformName")
        if name:
            m = re.fullmatch(r"(\w+?)To(\w+?)(?:Transform)?", name)
            if m:
                return TransducerDevice(a.get("Id", "?"), a.get("Type", "?"), m.group(1), m.group(2),
                                        f"ImageToTransducerTransformName=\"{name}\"")
        if a.get("Type") == "ClariusOEM":
            tools = [doc.tags[s].attrs for ds in doc.find("DataSources", i)
                     for s in doc.find("DataSource", ds)]
            for ta in tools:
                if ta.get("Type", "").lower() == "tool" and ta.get("PortName") == "Transd":
                    ref = a.get("ToolReferenceFrame", "Transd")
                    return TransducerDevice(a.get("Id", "?"), "ClariusOEM", ta.get("Id", "Image"), ref,
                                            "its Transd tool (ToolReferenceFrame)")
    return None
