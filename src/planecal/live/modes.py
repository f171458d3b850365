"""What a live session calibrates: a plane whose pose is unknown, or the known plane of a dataset.

A mode turns one kept frame (its tracked pose and its line candidates) into the measurement the
offline calibration of a saved recording builds from the same frame, byte for byte, and runs
the recalibration on a list of them:

- :class:`UnknownPlaneMode` (``--plane unknown``): :class:`planecal.unknown_plane.PoseFrame`,
  as :func:`planecal.unknown_plane.plus_recording.frames_from_plus` builds them, calibrated by
  :func:`planecal.live.recalibrate.recalibrate_unknown`;
- :class:`KnownPlaneMode` (``--dataset data/<name>``): the dataset's single-plane phantom (its
  plane(s) in the tracker's reference frame from the phantom's ``pose``), the ultrasound spec and
  fan mask; :class:`planecal.measurements.FrameMeasurements` as ``dataset_measurements`` builds
  them from the segment stage's records, calibrated by
  :func:`planecal.live.recalibrate.recalibrate_known`.
"""

from __future__ import annotations

import numpy as np

from planecal.errors import DatasetError
from planecal.geometry import invert_rigid, transform_planes

__all__ = ["UnknownPlaneMode", "KnownPlaneMode"]


class UnknownPlaneMode:
    """A flat plane (a water-tank floor) whose pose is estimated with the calibration.

    Parameters
    ----------
    image_size : (w, h), optional
        Known once the first image arrives (:meth:`set_image_size`).
    nominal_spacing_mm : (2,), optional
        For the scale plausibility check only.
    options : PlaneUnknownOptions, optional
    speeds : dict, optional
        ``scanner``, ``calibration_medium``, ``imaging_medium`` (m/s); default 1540, water at 20 C
        (1482) and 1540, as ``planecal calibrate RECORDING.mha`` takes them.
    """

    plane_unknown = True
    kind = "unknown_plane"
    mask = None
    min_frames = 12

    def __init__(self, image_size=None, nominal_spacing_mm=None, options=None, speeds=None):
        self.image_size = None if image_size is None else tuple(int(x) for x in image_size)
        self.nominal_spacing_mm = None if nominal_spacing_mm is None else tuple(float(x) for x in nominal_spacing_mm)
        self.options = options
        from planecal.live.defaults import SCANNER_M_S, WATER_20C_M_S

        # as planecal calibrate RECORDING.mha takes them when not told: water at 20 C, the scanner's 1540 m/s
        self.speeds = {"scanner": SCANNER_M_S, "calibration_medium": WATER_20C_M_S, "imaging_medium": SCANNER_M_S,
                       **{k: float(v) for k, v in (speeds or {}).items() if v is not None}}
        self._union = None  # the pixels nonzero in any kept frame: the fan, as offline of the saved recording

    def set_image_size(self, size) -> None:
        self.image_size = tuple(int(x) for x in size)

    def for_geometry(self, size):
        """The mode of a new segment whose images are ``size`` (w, h): the same options and speeds,
        no nominal spacing (the one given describes the first geometry; the scale check is off)."""
        return UnknownPlaneMode(size, None, self.options, self.speeds)

    def observe(self, image) -> bool:
        """Take a kept frame's image into the fan the images outline (the frames themselves do not
        depend on it: the recalibration moves their echoes); never asks for a rebuild."""
        nz = np.asarray(image) > 0
        self._union = nz if self._union is None else (self._union | nz)
        return False

    def imaging(self):
        """The :class:`~planecal.imaging.model.ImagingModel` of the kept frames so far (None before
        the first, or without speeds)."""
        if self.image_size is None:
            return None
        from planecal.scan_geometry import fan_from_images

        spacing = self.nominal_spacing_mm or (1.0, 1.0)
        geometry = fan_from_images([self._union] if self._union is not None else [], spacing)
        return imaging_of(self, geometry)

    def frame(self, fid: int, pose, cands):
        """The PoseFrame of kept frame ``fid`` with its candidates (``detect_segments`` output)."""
        from planecal.unknown_plane.model import PoseFrame

        return PoseFrame(int(fid), np.asarray(pose, float),
                         np.asarray([c.segment for c in cands], float).reshape(-1, 2, 2),
                         [np.asarray(c.points, float) for c in cands])

    @staticmethod
    def lines(frame):
        """(segments (C, 2, 2), points list) of a frame."""
        return frame.segments, frame.points

    def job(self, frames):
        """(function, args, kwargs) of the recalibration of ``frames``, for a worker process."""
        from planecal.live.recalibrate import recalibrate_unknown

        return recalibrate_unknown, (list(frames),), {"options": self.options, "image_size": self.image_size,
                                                      "nominal_spacing_mm": self.nominal_spacing_mm,
                                                      "imaging": self.imaging()}

    def plane_reference(self):
        return None


class KnownPlaneMode:
    """The single-plane phantom of a tracker-mode dataset, located in the tracker's reference frame.

    Parameters
    ----------
    dataset : path or Dataset
        A dataset folder (``tracking: tracker``; its phantom has a ``pose``).
    sequence : str, optional
        Whose phantom (default: the first sequence on a single-plane phantom with a pose).
    options : CalibrationOptions, optional
    """

    plane_unknown = False
    kind = "single_plane"
    min_frames = 4

    def __init__(self, dataset, sequence: str | None = None, options=None, speeds=None):
        from planecal.dataset import load
        from planecal.dataset.frames import ultrasound_mask
        from planecal.measurements.plane_lines import dataset_speeds

        ds = dataset if hasattr(dataset, "sequences") else load(dataset)
        names = [k for k in ds.sequences if ds.sequence_kind(k) == "single_plane"
                 and ds.phantoms[ds.sequences[k].phantom].pose is not None]
        if sequence is not None:
            if sequence not in names:
                raise DatasetError(f"{ds.file}: sequence {sequence!r} is not on a single-plane phantom with a 'pose' "
                                   f"(have: {', '.join(names) or 'none'})")
            names = [sequence]
        if not names:
            raise DatasetError(
                f"{ds.file}: planecal live --dataset needs a sequence on a single-plane phantom whose 'pose' "
                "(station_from_phantom, in the tracker's reference frame) is given (tracking: tracker); this dataset "
                "has none: use --plane unknown for a plane whose pose is not known")
        self.dataset, self.sequence = ds, names[0]
        self.phantom_name = ds.sequences[self.sequence].phantom
        ph = ds.phantoms[self.phantom_name]
        self.station_from_phantom = np.asarray(ph.pose, float)
        self.planes_phantom = np.asarray(ph.planes, float)
        self.image_size = tuple(int(x) for x in ds.ultrasound.image_size)
        self.nominal_spacing_mm = tuple(float(x) for x in ds.ultrasound.nominal_spacing_mm)
        self.mask = ultrasound_mask(ds)
        self.options = options
        self.speeds = {**dataset_speeds(ds), **{k: float(v) for k, v in (speeds or {}).items() if v is not None}}
        self.geometry = None
        self._union = None  # without a fan mask: the pixels nonzero in any kept frame (as offline)
        if self.mask is not None:
            from planecal.scan_geometry import estimate_scan_geometry

            self.geometry = estimate_scan_geometry(self.mask, ds.ultrasound.nominal_spacing_mm)

    def observe(self, image) -> bool:
        """Take a kept frame's image into the scan geometry when the dataset has no fan mask (the
        geometry is then that of the pixels nonzero in any kept frame, as
        :func:`planecal.measurements.prior.sequence_geometry` finds it offline). True when the
        geometry changed: the frames built before must be rebuilt (:meth:`frame`)."""
        if self.mask is not None:
            return False
        from planecal.scan_geometry import fan_from_images

        nz = np.asarray(image) > 0
        grown = self._union is None or bool(np.any(nz & ~self._union))
        if not grown:
            return False
        self._union = nz if self._union is None else (self._union | nz)
        self.geometry = fan_from_images([self._union], self.dataset.ultrasound.nominal_spacing_mm)
        return True

    def for_geometry(self, size):
        """The mode of a new segment whose images are ``size`` (w, h): the phantom (its pose and
        planes do not depend on the image) without what the dataset says of its images, which
        describe another geometry: no fan mask (the scan geometry then comes from the frames'
        nonzero pixels, as offline for a dataset without a mask) and no nominal spacing (no scale
        plausibility check); the geometry is estimated with the dataset's nominal spacing."""
        import copy

        m = copy.copy(self)
        m.image_size = tuple(int(x) for x in size)
        m.mask, m.geometry, m._union = None, None, None
        m.nominal_spacing_mm = None
        m.new_geometry = True
        return m

    new_geometry = False

    def set_image_size(self, size) -> None:
        if tuple(int(x) for x in size) != self.image_size:
            raise DatasetError(f"{self.dataset.file}: the stream's images are {size[0]}x{size[1]} px, the dataset's "
                               f"ultrasound.image_size is {self.image_size[0]}x{self.image_size[1]} px")

    def plane_reference(self) -> np.ndarray:
        """The phantom's (first) plane in the reference frame (4,)."""
        return transform_planes(self.station_from_phantom, self.planes_phantom)[0]

    def frame(self, fid: int, pose, cands):
        """The FrameMeasurements of kept frame ``fid``, as the tracking, segment and measurement
        stages build it from a saved recording."""
        from planecal.measurements.plane_lines import FrameMeasurements
        from planecal.measurements.prior import PriorOptions, shadowing
        from planecal.segmentation.driver import candidate_records

        recs = candidate_records(cands)
        segs = np.asarray([c["segment"] for c in recs], float).reshape(-1, 2, 2)
        scores = np.asarray([c["score"] for c in recs], float)
        prior = PriorOptions()
        shadowed = shadowing(segs, scores, self.geometry, prior)[0] if self.geometry is not None and prior.enabled else None
        planes = transform_planes(invert_rigid(np.asarray(pose, float)) @ self.station_from_phantom, self.planes_phantom)
        return FrameMeasurements(int(fid), np.asarray(planes, float).reshape(-1, 4), segs, scores,
                                 [np.asarray(c["points"], float).reshape(-1, 2) for c in recs], shadowed)

    @staticmethod
    def lines(frame):
        return frame.segments, frame.points

    def measurements(self, frames):
        from planecal.measurements.plane_lines import SequenceMeasurements

        return SequenceMeasurements(self.sequence, "single_plane", list(frames), [], self.geometry,
                                    tuple(float(x) for x in self.image_size), self.nominal_spacing_mm,
                                    speeds=dict(self.speeds), depth_mm=float(self.dataset.ultrasound.depth_mm))

    def job(self, frames):
        from planecal.live.recalibrate import recalibrate_known

        return recalibrate_known, (self.measurements(frames), self.plane_reference()), {"options": self.options}


def imaging_of(mode, geometry):
    """The :class:`~planecal.imaging.model.ImagingModel` of a live mode's images with ``geometry``."""
    from planecal.imaging.model import ImagingModel
    from planecal.imaging.options import ImagingModelOptions

    kind = getattr(getattr(mode.options, "imaging", None), "kind", None) or ImagingModelOptions().kind
    sp = mode.speeds
    return ImagingModel(kind=kind, geometry=geometry, scanner_speed=float(sp["scanner"]),
                        calibration_speed=float(sp["calibration_medium"]),
                        imaging_speed=float(sp.get("imaging_medium") or sp["scanner"]),
                        image_size=tuple(int(x) for x in mode.image_size),
                        nominal_spacing_mm=mode.nominal_spacing_mm)
