"""Plane-line measurements: tracked planes joined with candidate segments, per sequence.

Each candidate segment of a frame is paired with each plane of the sequence's phantom in
that frame's marker frame (one plane for the single-plane phantom); RANSAC decides which
pairs are right (paper section 5.2).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planecal.scan_geometry import ScanGeometry


@dataclass(frozen=True, eq=False)
class FrameMeasurements:
    """One frame: its marker-frame planes and its candidates.

    Attributes
    ----------
    id : int
    planes : ndarray, shape (P, 4)
        The phantom's planes in this frame's marker frame.
    segments : ndarray, shape (C, 2, 2)
        Candidate segment end points, px, best first.
    scores : ndarray, shape (C,)
    points : list of C arrays, shape (k, 2)
        Each candidate's sub-pixel echo points, px.
    shadowed_by : ndarray of int, shape (C,), optional
        The candidate that shadows each one under the physics prior
        (:mod:`planecal.measurements.prior`), -1 if none; shadowed candidates are demoted (not
        drawn into RANSAC's minimal samples). None: the prior was not applied.
    """

    id: int
    planes: np.ndarray
    segments: np.ndarray
    scores: np.ndarray
    points: list
    shadowed_by: np.ndarray | None = None

    @property
    def demoted(self) -> np.ndarray:
        """(C,) bool: candidates the prior demoted."""
        if self.shadowed_by is None:
            return np.zeros(len(self.segments), bool)
        return np.asarray(self.shadowed_by) >= 0

    def to_dict(self) -> dict:
        cands = [
            {"segment": s.tolist(), "score": float(c), "points": np.round(p, 4).tolist()}
            for s, c, p in zip(self.segments, self.scores, self.points)
        ]
        if self.shadowed_by is not None:
            for c, k in zip(cands, self.shadowed_by):
                c["shadowed_by"] = int(k)
        return {"id": int(self.id), "planes": self.planes.tolist(), "candidates": cands}

    @classmethod
    def from_dict(cls, d: dict) -> FrameMeasurements:
        cands = d["candidates"]
        return cls(
            id=int(d["id"]),
            planes=np.asarray(d["planes"], float).reshape(-1, 4),
            segments=np.asarray([c["segment"] for c in cands], float).reshape(-1, 2, 2),
            scores=np.asarray([c["score"] for c in cands], float),
            points=[np.asarray(c["points"], float).reshape(-1, 2) for c in cands],
            shadowed_by=(np.asarray([int(c["shadowed_by"]) for c in cands], int)
                         if cands and all("shadowed_by" in c for c in cands) else None),
        )


@dataclass(frozen=True)
class MeasurementArrays:
    """Flat arrays for :func:`planecal.robust.ransac` (M = pairs of candidate and plane).

    ``frames``, ``line_ids`` (candidate index within its frame) and ``plane_ids`` (plane
    index) identify each pair; ``points[m]`` are the echo points of pair m's candidate.
    """

    planes: np.ndarray
    segments: np.ndarray
    frames: np.ndarray
    line_ids: np.ndarray
    plane_ids: np.ndarray
    points: list
    sampleable: np.ndarray


@dataclass(frozen=True, eq=False)
class SequenceMeasurements:
    """The measurements of one calibration sequence.

    Attributes
    ----------
    name : str
    kind : {"single_plane", "multi_plane"}
    frames : list of FrameMeasurements
        Frames that were tracked (in dataset order), with 0 or more candidates.
    dropped : list of (frame id, reason)
        Frames with no usable pose (from the tracking stage).
    geometry : planecal.scan_geometry.ScanGeometry or None
        The images' scan lines (for the physics prior and the competing-model check).
    image_size : (w, h) or None
        The ultrasound image's size, px: the image over which mapped-point errors are judged.
    nominal_spacing_mm : (2,) or None
        The scanner's nominal pixel spacing (mm/px), for the scale plausibility check.
    speeds : dict or None
        The dataset's speeds of sound, m/s: ``scanner``, ``calibration_medium`` and
        ``imaging_medium`` (:mod:`planecal.imaging.model`); None for synthetic measurements.
    depth_mm : float or None
        The depth set on the scanner.
    display_speed_m_s : float or None
        The speed of sound of the display the pixels are in: the calibration medium's as
        recorded, the scanner's once moved along the scan lines (:meth:`displayed_for`).
    """

    name: str
    kind: str
    frames: list
    dropped: list = field(default_factory=list)
    geometry: object = None
    image_size: tuple | None = None
    nominal_spacing_mm: tuple | None = None
    speeds: dict | None = None
    depth_mm: float | None = None
    display_speed_m_s: float | None = None

    def displayed_for(self, model) -> SequenceMeasurements:
        """The measurements in the display of ``model``'s estimate (an
        :class:`~planecal.imaging.model.ImagingModel`): every candidate's end points and echo
        points moved along their scan lines (:meth:`ImagingModel.to_estimate_display`). Itself
        when already there, or when the model leaves the echoes as recorded."""
        target = model.estimate_speed
        current = self.display_speed_m_s if self.display_speed_m_s is not None else model.calibration_speed
        if current == target:
            return self
        if current != model.calibration_speed:
            raise ValueError(f"sequence {self.name}: measurements displayed at {current} m/s cannot be moved to the "
                             f"display at {target} m/s (they must be as recorded, at {model.calibration_speed} m/s)")
        frames = []
        for f in self.frames:
            segs = model.to_estimate_display(f.segments) if len(f.segments) else f.segments
            pts = [model.to_estimate_display(p) if len(p) else p for p in f.points]
            frames.append(FrameMeasurements(id=f.id, planes=f.planes, segments=np.asarray(segs, float).reshape(-1, 2, 2),
                                            scores=f.scores, points=pts, shadowed_by=f.shadowed_by))
        from dataclasses import replace

        return replace(self, frames=frames, display_speed_m_s=float(target))

    @property
    def frame_ids(self) -> list[int]:
        return [f.id for f in self.frames]

    def arrays(self, frame_ids=None) -> MeasurementArrays:
        """All (candidate, plane) pairs of the chosen frames (default: all)."""
        chosen = self.frames if frame_ids is None else [f for f in self.frames if f.id in set(frame_ids)]
        P, S, F, L, Q, pts, D = [], [], [], [], [], [], []
        for f in chosen:
            demoted = f.demoted
            for c, seg in enumerate(f.segments):
                for p, plane in enumerate(f.planes):
                    P.append(plane)
                    S.append(seg)
                    F.append(f.id)
                    L.append(c)
                    Q.append(p)
                    pts.append(f.points[c])
                    D.append(demoted[c])
        return MeasurementArrays(
            planes=np.asarray(P, float).reshape(-1, 4),
            segments=np.asarray(S, float).reshape(-1, 2, 2),
            frames=np.asarray(F, int),
            line_ids=np.asarray(L, int),
            plane_ids=np.asarray(Q, int),
            points=pts,
            sampleable=~np.asarray(D, bool),
        )

    def to_dict(self) -> dict:
        d = {
            "name": self.name,
            "kind": self.kind,
            "frames": [f.to_dict() for f in self.frames],
            "dropped": [[int(i), str(r)] for i, r in self.dropped],
        }
        if self.geometry is not None:
            d["scan_geometry"] = self.geometry.to_dict()
        if self.image_size is not None:
            d["image_size"] = [float(x) for x in self.image_size]
        if self.nominal_spacing_mm is not None:
            d["nominal_spacing_mm"] = [float(x) for x in self.nominal_spacing_mm]
        if self.speeds is not None:
            d["speeds_m_s"] = {k: (None if v is None else float(v)) for k, v in self.speeds.items()}
        if self.depth_mm is not None:
            d["depth_mm"] = float(self.depth_mm)
        if self.display_speed_m_s is not None:
            d["display_speed_m_s"] = float(self.display_speed_m_s)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> SequenceMeasurements:
        return cls(
            name=d["name"],
            kind=d["kind"],
            frames=[FrameMeasurements.from_dict(f) for f in d["frames"]],
            dropped=[(int(i), r) for i, r in d.get("dropped", [])],
            geometry=None if d.get("scan_geometry") is None else ScanGeometry.from_dict(d["scan_geometry"]),
            image_size=None if d.get("image_size") is None else tuple(d["image_size"]),
            nominal_spacing_mm=None if d.get("nominal_spacing_mm") is None else tuple(d["nominal_spacing_mm"]),
            speeds=d.get("speeds_m_s"),
            depth_mm=d.get("depth_mm"),
            display_speed_m_s=d.get("display_speed_m_s"),
        )


def build_measurements(tracking, segments: dict, kinds: dict, *, geometry=None, prior=None, image_size=None,
                       nominal_spacing_mm=None, speeds=None, depth_mm=None) -> dict[str, SequenceMeasurements]:
    """Join the tracking result with the segmentation result, and apply the physics prior.

    Parameters
    ----------
    tracking : planecal.tracking.TrackingResult
    segments : dict
        ``{sequence: {str(frame id): [candidate dicts with "segment", "score", "points"]}}``
        as the segment stage writes it.
    kinds : dict
        ``{sequence: "single_plane" | "multi_plane"}``.
    geometry : planecal.scan_geometry.ScanGeometry, optional
        The images' scan lines. With it (and ``prior`` enabled), candidates behind a
        near-parallel candidate are marked ``shadowed_by`` (:mod:`planecal.measurements.prior`).
    prior : planecal.measurements.prior.PriorOptions, optional
        Default: the prior's defaults.
    image_size, nominal_spacing_mm, speeds, depth_mm : optional
        Recorded in every sequence (see :class:`SequenceMeasurements`); a dataset's
        :func:`dataset_measurements` fills them in.

    Returns
    -------
    dict of SequenceMeasurements, by sequence name.
    """
    from planecal.measurements.prior import PriorOptions, shadowing

    prior = PriorOptions() if prior is None else prior
    out = {}
    for name, seq in tracking.sequences.items():
        frames_seg = segments.get(name, {})
        frames = []
        dropped = list(seq.dropped)
        for ft in seq.frames:
            cands = frames_seg.get(str(ft.id))
            if cands is None:
                dropped.append((ft.id, "no segmentation result for this frame"))
                continue
            segs = np.asarray([c["segment"] for c in cands], float).reshape(-1, 2, 2)
            scores = np.asarray([c["score"] for c in cands], float)
            shadowed_by = None
            if geometry is not None and prior.enabled:
                shadowed_by, _ = shadowing(segs, scores, geometry, prior)
            frames.append(
                FrameMeasurements(
                    id=ft.id,
                    planes=np.asarray(ft.planes_marker if ft.planes_marker is not None else [], float).reshape(-1, 4),
                    segments=segs,
                    scores=scores,
                    points=[np.asarray(c["points"], float).reshape(-1, 2) for c in cands],
                    shadowed_by=shadowed_by,
                )
            )
        out[name] = SequenceMeasurements(
            name=name, kind=kinds[name], frames=frames, dropped=dropped, geometry=geometry,
            image_size=None if image_size is None else tuple(float(x) for x in image_size),
            nominal_spacing_mm=None if nominal_spacing_mm is None else tuple(float(x) for x in nominal_spacing_mm),
            speeds=None if speeds is None else dict(speeds), depth_mm=None if depth_mm is None else float(depth_mm))
    return out


def dataset_measurements(ds, tracking, segments: dict, *, prior=None) -> dict[str, SequenceMeasurements]:
    """:func:`build_measurements` for a dataset: its sequences' kinds, the scan geometry of its
    first sequence, its image size, nominal spacing, depth and speeds of sound.

    Parameters
    ----------
    ds : planecal.dataset.Dataset
    tracking : planecal.tracking.TrackingResult
    segments : dict
        ``{sequence: {str(frame id): [candidates]}}`` (the segment stage's ``sequences``).
    prior : planecal.measurements.prior.PriorOptions, optional
    """
    from planecal.measurements.prior import sequence_geometry

    geometry = sequence_geometry(ds, next(iter(ds.sequences)))
    return build_measurements(tracking, segments, {k: ds.sequence_kind(k) for k in ds.sequences}, geometry=geometry,
                              prior=prior, image_size=ds.ultrasound.image_size,
                              nominal_spacing_mm=ds.ultrasound.nominal_spacing_mm, speeds=dataset_speeds(ds),
                              depth_mm=ds.ultrasound.depth_mm)


def dataset_speeds(ds) -> dict:
    """``{"scanner", "calibration_medium", "imaging_medium"}`` of a dataset, m/s (the imaging
    medium defaults to the scanner's own speed)."""
    sos = ds.speed_of_sound
    imaging = getattr(sos, "imaging_medium", None)
    return {"scanner": float(sos.scanner), "calibration_medium": float(sos.calibration_medium),
            "imaging_medium": float(sos.scanner if imaging is None else imaging)}


def save_measurements(path, meas: dict[str, SequenceMeasurements]) -> None:
    from planecal.io.atomic import write_json

    write_json(path, {"format_version": 1, "sequences": {k: v.to_dict() for k, v in meas.items()}})


def load_measurements(path) -> dict[str, SequenceMeasurements]:
    import json
    from pathlib import Path

    d = json.loads(Path(path).read_text())
    return {k: SequenceMeasurements.from_dict(v) for k, v in d["sequences"].items()}
