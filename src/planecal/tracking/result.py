"""The tracking stage's output: poses, drops and marker-frame phantom geometry, as JSON."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planecal.tracking.intrinsics import Intrinsics

__all__ = ["FrameTrack", "PhantomPose", "SequenceTrack", "TrackingResult"]

FORMAT_VERSION = 1


def _arr(x, shape=None):
    if x is None:
        return None
    a = np.asarray(x, dtype=float)
    return a.reshape(shape) if shape is not None else a


def _list(x):
    return None if x is None else np.asarray(x).tolist()


@dataclass(frozen=True, eq=False)
class FrameTrack:
    """One tracked frame.

    Attributes
    ----------
    id : int
        The frame id (for a PLUS source: the frame index in the file).
    camera_from_marker : ndarray, shape (4, 4)
        Probe marker pose in the station frame (the camera, or the tracker's reference).
    rms_px : float or None
        Reprojection RMS of the probe board (None for tracker poses).
    n_points : int or None
        Corners used for the pose (None for tracker poses).
    planes_marker : ndarray, shape (P, 4), or None
        The sequence phantom's planes in this frame's marker frame (plane phantoms).
    wires_marker : ndarray, shape (W, 2, 3), or None
        Wire phantom: per wire (order of :attr:`SequenceTrack.wire_ids`) a point and the unit
        direction, in this frame's marker frame, mm.
    ultrasound : str or None
        The ultrasound image, relative to the dataset root (None for a PLUS source).
    plus_index : int or None
        Frame index in the sequence's PLUS file.
    corners : ndarray, shape (rows*columns, 2), or None
        The probe board's detected corners in canonical order, px (camera mode).
    """

    id: int
    camera_from_marker: np.ndarray
    rms_px: float | None = None
    n_points: int | None = None
    planes_marker: np.ndarray | None = None
    wires_marker: np.ndarray | None = None
    ultrasound: str | None = None
    plus_index: int | None = None
    corners: np.ndarray | None = None

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "camera_from_marker": _list(self.camera_from_marker),
            "rms_px": self.rms_px,
            "n_points": self.n_points,
            "planes_marker": _list(self.planes_marker),
            "wires_marker": _list(self.wires_marker),
            "ultrasound": self.ultrasound,
            "plus_index": self.plus_index,
            "corners": _list(self.corners),
        }

    @classmethod
    def from_dict(cls, d: dict) -> FrameTrack:
        return cls(
            id=d["id"],
            camera_from_marker=_arr(d["camera_from_marker"], (4, 4)),
            rms_px=d.get("rms_px"),
            n_points=d.get("n_points"),
            planes_marker=_arr(d.get("planes_marker")),
            wires_marker=_arr(d.get("wires_marker")),
            ultrasound=d.get("ultrasound"),
            plus_index=d.get("plus_index"),
            corners=_arr(d.get("corners")),
        )


@dataclass(frozen=True, eq=False)
class SequenceTrack:
    """The tracked frames of one sequence (or of the validation frames).

    Attributes
    ----------
    name : str
        Sequence name (``"validation"`` for the validation frames).
    phantom : str
    frames : list of FrameTrack
        The frames kept, in dataset order.
    dropped : list of (frame id, reason)
        Every frame not kept, with why.
    wire_ids : list of str or None
        Wire order of ``FrameTrack.wires_marker`` (wire phantoms).
    plus_file : str or None
        The PLUS file the frames come from, relative to the dataset root.
    tracker_lag_s : float or None
        The tracker lag (s, PLUS convention) applied when the poses were interpolated at the
        frames' time stamps; None when they were taken frame by frame.
    """

    name: str
    phantom: str
    frames: list
    dropped: list = field(default_factory=list)
    wire_ids: list | None = None
    plus_file: str | None = None
    tracker_lag_s: float | None = None

    @property
    def ids(self) -> list:
        """Ids of the kept frames."""
        return [f.id for f in self.frames]

    @property
    def poses(self) -> np.ndarray:
        """``camera_from_marker`` of the kept frames, shape (F, 4, 4)."""
        return np.array([f.camera_from_marker for f in self.frames]).reshape(-1, 4, 4)

    @property
    def planes_marker(self) -> np.ndarray:
        """Marker-frame planes of the kept frames, shape (F, P, 4) (plane phantoms)."""
        return np.array([f.planes_marker for f in self.frames], dtype=float)

    @property
    def rms_px(self) -> np.ndarray:
        """Reprojection RMS of the kept frames, shape (F,) (NaN for tracker poses)."""
        return np.array([np.nan if f.rms_px is None else f.rms_px for f in self.frames], dtype=float)

    def frame(self, frame_id) -> FrameTrack:
        """The kept frame with this id (KeyError if it was dropped or does not exist)."""
        for f in self.frames:
            if f.id == frame_id:
                return f
        why = dict((i, r) for i, r in self.dropped).get(frame_id)
        raise KeyError(f"{self.name}: frame {frame_id!r} " + (f"was dropped: {why}" if why else "not tracked"))

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "phantom": self.phantom,
            "frames": [f.to_dict() for f in self.frames],
            "dropped": [[i, r] for i, r in self.dropped],
            "wire_ids": self.wire_ids,
            "plus_file": self.plus_file,
            "tracker_lag_s": self.tracker_lag_s,
        }

    @classmethod
    def from_dict(cls, d: dict) -> SequenceTrack:
        return cls(
            name=d["name"],
            phantom=d["phantom"],
            frames=[FrameTrack.from_dict(f) for f in d["frames"]],
            dropped=[(i, str(r)) for i, r in d.get("dropped", [])],
            wire_ids=d.get("wire_ids"),
            plus_file=d.get("plus_file"),
            tracker_lag_s=d.get("tracker_lag_s"),
        )


@dataclass(frozen=True, eq=False)
class PhantomPose:
    """A phantom located in the station frame.

    Attributes
    ----------
    name : str
    camera_from_phantom : ndarray, shape (4, 4)
        Maps the phantom's marker frame to the station frame.
    source : str
        ``"pose_image"`` (estimated from its marker) or ``"given"``.
    rms_px : float or None
        Reprojection RMS of its board (None when given).
    n_points : int or None
    """

    name: str
    camera_from_phantom: np.ndarray
    source: str
    rms_px: float | None = None
    n_points: int | None = None

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "camera_from_phantom": _list(self.camera_from_phantom),
            "source": self.source,
            "rms_px": self.rms_px,
            "n_points": self.n_points,
        }

    @classmethod
    def from_dict(cls, d: dict) -> PhantomPose:
        return cls(d["name"], _arr(d["camera_from_phantom"], (4, 4)), d["source"], d.get("rms_px"), d.get("n_points"))


@dataclass(frozen=True, eq=False)
class TrackingResult:
    """Everything the tracking stage measured on a dataset.

    Attributes
    ----------
    dataset : str
        Dataset name.
    tracking : str
        ``"camera"`` or ``"tracker"``.
    max_rms_px : float or None
        The reprojection-RMS threshold frames were dropped at (camera mode).
    intrinsics : Intrinsics or None
        Camera mode only.
    phantoms : dict[str, PhantomPose]
        The phantoms the sequences and the validation use.
    sequences : dict[str, SequenceTrack]
    validation : SequenceTrack or None
    """

    dataset: str
    tracking: str
    max_rms_px: float | None
    intrinsics: Intrinsics | None
    phantoms: dict
    sequences: dict
    validation: SequenceTrack | None = None

    @property
    def dropped(self) -> list:
        """All drops as (sequence name, frame id, reason)."""
        out = []
        for s in list(self.sequences.values()) + ([self.validation] if self.validation else []):
            out.extend((s.name, i, r) for i, r in s.dropped)
        return out

    def to_dict(self) -> dict:
        """JSON-ready dict (inverse: :meth:`from_dict`)."""
        return {
            "format_version": FORMAT_VERSION,
            "dataset": self.dataset,
            "tracking": self.tracking,
            "max_rms_px": self.max_rms_px,
            "intrinsics": None if self.intrinsics is None else self.intrinsics.to_dict(),
            "phantoms": {k: p.to_dict() for k, p in self.phantoms.items()},
            "sequences": {k: s.to_dict() for k, s in self.sequences.items()},
            "validation": None if self.validation is None else self.validation.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> TrackingResult:
        if d.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"TrackingResult: format_version {d.get('format_version')!r}, expected {FORMAT_VERSION}")
        return cls(
            dataset=d["dataset"],
            tracking=d["tracking"],
            max_rms_px=d.get("max_rms_px"),
            intrinsics=None if d.get("intrinsics") is None else Intrinsics.from_dict(d["intrinsics"]),
            phantoms={k: PhantomPose.from_dict(p) for k, p in d["phantoms"].items()},
            sequences={k: SequenceTrack.from_dict(s) for k, s in d["sequences"].items()},
            validation=None if d.get("validation") is None else SequenceTrack.from_dict(d["validation"]),
        )

    def save(self, path) -> Path:
        """Write as JSON; returns the path."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_dict(), indent=1) + "\n", encoding="utf-8")
        return p

    @classmethod
    def load(cls, path) -> TrackingResult:
        """Read a file written by :meth:`save`."""
        return cls.from_dict(json.loads(Path(path).read_text(encoding="utf-8")))
