"""Plane-line measurements: tracked planes joined with candidate segments, per sequence.

Each candidate segment of a frame is paired with each plane of the sequence's phantom in
that frame's marker frame (one plane for the single-plane phantom); RANSAC decides which
pairs are right (paper section 5.2).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
    """

    id: int
    planes: np.ndarray
    segments: np.ndarray
    scores: np.ndarray
    points: list

    def to_dict(self) -> dict:
        return {
            "id": int(self.id),
            "planes": self.planes.tolist(),
            "candidates": [
                {"segment": s.tolist(), "score": float(c), "points": np.round(p, 4).tolist()}
                for s, c, p in zip(self.segments, self.scores, self.points)
            ],
        }

    @classmethod
    def from_dict(cls, d: dict) -> FrameMeasurements:
        cands = d["candidates"]
        return cls(
            id=int(d["id"]),
            planes=np.asarray(d["planes"], float).reshape(-1, 4),
            segments=np.asarray([c["segment"] for c in cands], float).reshape(-1, 2, 2),
            scores=np.asarray([c["score"] for c in cands], float),
            points=[np.asarray(c["points"], float).reshape(-1, 2) for c in cands],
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
    """

    name: str
    kind: str
    frames: list
    dropped: list = field(default_factory=list)

    @property
    def frame_ids(self) -> list[int]:
        return [f.id for f in self.frames]

    def arrays(self, frame_ids=None) -> MeasurementArrays:
        """All (candidate, plane) pairs of the chosen frames (default: all)."""
        chosen = self.frames if frame_ids is None else [f for f in self.frames if f.id in set(frame_ids)]
        P, S, F, L, Q, pts = [], [], [], [], [], []
        for f in chosen:
            for c, seg in enumerate(f.segments):
                for p, plane in enumerate(f.planes):
                    P.append(plane)
                    S.append(seg)
                    F.append(f.id)
                    L.append(c)
                    Q.append(p)
                    pts.append(f.points[c])
        return MeasurementArrays(
            planes=np.asarray(P, float).reshape(-1, 4),
            segments=np.asarray(S, float).reshape(-1, 2, 2),
            frames=np.asarray(F, int),
            line_ids=np.asarray(L, int),
            plane_ids=np.asarray(Q, int),
            points=pts,
        )

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "kind": self.kind,
            "frames": [f.to_dict() for f in self.frames],
            "dropped": [[int(i), str(r)] for i, r in self.dropped],
        }

    @classmethod
    def from_dict(cls, d: dict) -> SequenceMeasurements:
        return cls(
            name=d["name"],
            kind=d["kind"],
            frames=[FrameMeasurements.from_dict(f) for f in d["frames"]],
            dropped=[(int(i), r) for i, r in d.get("dropped", [])],
        )


def build_measurements(tracking, segments: dict, kinds: dict) -> dict[str, SequenceMeasurements]:
    """Join the tracking result with the segmentation result.

    Parameters
    ----------
    tracking : planecal.tracking.TrackingResult
    segments : dict
        ``{sequence: {str(frame id): [candidate dicts with "segment", "score", "points"]}}``
        as the segment stage writes it.
    kinds : dict
        ``{sequence: "single_plane" | "multi_plane"}``.

    Returns
    -------
    dict of SequenceMeasurements, by sequence name.
    """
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
            frames.append(
                FrameMeasurements(
                    id=ft.id,
                    planes=np.asarray(ft.planes_marker if ft.planes_marker is not None else [], float).reshape(-1, 4),
                    segments=np.asarray([c["segment"] for c in cands], float).reshape(-1, 2, 2),
                    scores=np.asarray([c["score"] for c in cands], float),
                    points=[np.asarray(c["points"], float).reshape(-1, 2) for c in cands],
                )
            )
        out[name] = SequenceMeasurements(name=name, kind=kinds[name], frames=frames, dropped=dropped)
    return out


def save_measurements(path, meas: dict[str, SequenceMeasurements]) -> None:
    from planecal.io.atomic import write_json

    write_json(path, {"format_version": 1, "sequences": {k: v.to_dict() for k, v in meas.items()}})


def load_measurements(path) -> dict[str, SequenceMeasurements]:
    import json
    from pathlib import Path

    d = json.loads(Path(path).read_text())
    return {k: SequenceMeasurements.from_dict(v) for k, v in d["sequences"].items()}
