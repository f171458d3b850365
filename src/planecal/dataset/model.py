"""The typed, frozen objects a loaded dataset is made of (see ``docs/dataset_format.md``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

DATASET_FILE = "dataset.yaml"
GROUND_TRUTH_FILE = "ground_truth.yaml"


@dataclass(frozen=True)
class Board:
    """A checkerboard: ``rows`` x ``columns`` inner corners, squares ``square_mm`` wide.

    The board's frame (the marker frame): origin at the first inner corner, x along the
    first row of inner corners, y along the first column, z = x cross y.
    ``square_tolerance_mm``: the square is declared as measured, known to +- this (mm); None:
    the nominal printed size (docs/dataset_format.md, "Declared as measured").
    """

    rows: int
    columns: int
    square_mm: float
    square_tolerance_mm: float | None = None

    def object_points(self) -> np.ndarray:
        """Inner corners in the board frame, shape (rows*columns, 3), mm.

        Row-major over (row i, column j): point ``i*columns + j`` is ``(j*s, i*s, 0)``, the
        order of OpenCV's corners for ``patternSize = (columns, rows)``.
        """
        i, j = np.mgrid[0 : self.rows, 0 : self.columns]
        s = float(self.square_mm)
        return np.stack([j.ravel() * s, i.ravel() * s, np.zeros(i.size)], axis=1).astype(float)

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's ``patternSize``: (columns, rows) inner corners."""
        return (self.columns, self.rows)


@dataclass(frozen=True, eq=False)
class CameraSpec:
    """The stationary camera.

    Attributes
    ----------
    image_size : (int, int)
        (width, height), px.
    matrix : ndarray (3, 3) or None
        Given intrinsics ``K``; None when they are to be computed from ``calibration_images``.
    distortion : ndarray (k,) or None
        OpenCV distortion coefficients (k in 4, 5, 8, 12, 14), or None.
    calibration_board : Board or None
        The intrinsics checkerboard, when ``calibration_images`` are given.
    calibration_images : list of Path
        Images of ``calibration_board`` at varied poses (empty when intrinsics are given).
    """

    image_size: tuple[int, int]
    matrix: np.ndarray | None
    distortion: np.ndarray | None
    calibration_board: Board | None
    calibration_images: list[Path]


@dataclass(frozen=True, eq=False)
class UltrasoundSpec:
    """Ultrasound image geometry: ``image_size`` (w, h) px, the scanner's ``nominal_spacing_mm``
    (ax, ay) shape (2,), the imaging ``depth_mm`` and an optional fan ``mask`` image."""

    image_size: tuple[int, int]
    nominal_spacing_mm: np.ndarray
    depth_mm: float
    mask: Path | None


@dataclass(frozen=True)
class SpeedOfSound:
    """Speeds of sound, m/s: assumed by the ``scanner``; in the ``calibration_medium``; in the
    ``validation_medium`` (None when the dataset has no validation frames); in the
    ``imaging_medium`` the exported calibration is for (None: the scanner's own speed)."""

    scanner: float
    calibration_medium: float
    validation_medium: float | None
    imaging_medium: float | None = None

    @property
    def imaging(self) -> float:
        """The imaging medium's speed, m/s (the scanner's own unless declared)."""
        return float(self.scanner if self.imaging_medium is None else self.imaging_medium)


@dataclass(frozen=True, eq=False)
class Wire:
    """A straight wire in its phantom's marker frame: ``point`` (3,) mm, unit ``direction`` (3,)."""

    id: str
    point: np.ndarray
    direction: np.ndarray


@dataclass(frozen=True, eq=False)
class Phantom:
    """A physical object located in the station frame.

    Attributes
    ----------
    name : str
    marker : str or None
        Key in :attr:`Dataset.markers` of the checkerboard attached to it (camera mode).
    pose_image : Path or None
        One camera image of its marker (camera mode).
    pose : ndarray (4, 4) or None
        ``station_from_phantom`` when given directly.
    planes : ndarray (P, 4) or None
        Planes ``(n, d)`` with ``|n| = 1`` in the phantom's marker frame (plane phantoms).
    wires : list of Wire or None
        Wires in the phantom's marker frame (wire phantoms).
    pose_unknown : bool
        ``pose: unknown``: one flat plane whose pose in the station frame is estimated with
        the calibration (``pose`` and ``planes`` are then None).
    plane_tolerances : tuple or None
        Per plane, ``(offset_mm, normal_deg)`` it is declared as measured to (either may be
        None); None when no ``plane_tolerance`` is declared.
    """

    name: str
    marker: str | None
    pose_image: Path | None
    pose: np.ndarray | None
    planes: np.ndarray | None
    wires: list[Wire] | None
    pose_unknown: bool = False
    plane_tolerances: tuple | None = None


@dataclass(frozen=True, eq=False)
class Frame:
    """One acquisition: ``ultrasound`` image, ``camera`` image (camera mode), ``pose``
    (4, 4) ``station_from_marker`` (tracker mode), or ``plus_index`` into a PLUS file (set by
    the tracking stage when it expands a :class:`PlusSource`). ``problem`` is why the frame
    is unusable (an unreadable or wrongly sized image, an invalid pose), found by the loader;
    the tracking stage drops such a frame with this reason."""

    id: int
    ultrasound: Path | None
    camera: Path | None
    pose: np.ndarray | None
    plus_index: int | None = None
    problem: str = ""


@dataclass(frozen=True)
class PlusSource:
    """Frames and poses from a PLUS sequence file: ``transform`` e.g. ``"ProbeToReference"``,
    ``frames`` ``"all"`` or a list of frame indices. ``tracker``: a separate tracker stream whose
    poses are interpolated at the frames' time stamps + ``tracker_lag_s`` (s, PLUS convention:
    positive when the tracker lags the video; ``"estimate"``: computed by
    :func:`planecal.temporal.lag.temporal_calibration`). ``lag_document``: the ``lag.json`` of
    ``planecal temporal`` for this scanner and tracker: its ``tracker_lag_s`` (unless
    ``tracker_lag_s`` is given) and its scan lines' firing times, which the calibration models
    (:mod:`planecal.measurements.moving_frames`)."""

    file: Path
    transform: str
    frames: Literal["all"] | list[int]
    tracker: Path | None = None
    tracker_lag_s: float | Literal["estimate"] | None = None
    lag_document: Path | None = None


@dataclass(frozen=True, eq=False)
class Sequence:
    """A calibration sequence on one plane phantom. ``frames`` is empty for a ``plus`` source."""

    name: str
    phantom: str
    frames: list[Frame]
    plus: PlusSource | None = None


@dataclass(frozen=True, eq=False)
class Validation:
    """Wire-phantom frames for the point reconstruction accuracy."""

    phantom: str
    frames: list[Frame]


@dataclass(frozen=True, eq=False)
class Dataset:
    """A validated dataset. Paths are absolute (resolved against :attr:`root`)."""

    root: Path
    name: str
    description: str
    tracking: Literal["camera", "tracker"]
    camera: CameraSpec | None
    markers: dict[str, Board]
    ultrasound: UltrasoundSpec
    speed_of_sound: SpeedOfSound
    phantoms: dict[str, Phantom]
    sequences: dict[str, Sequence]
    validation: Validation | None
    raw: dict = field(default_factory=dict, repr=False)

    @property
    def file(self) -> Path:
        """The ``dataset.yaml`` this was loaded from."""
        return self.root / DATASET_FILE

    def sequence_kind(self, name: str) -> Literal["single_plane", "multi_plane", "unknown_plane"]:
        """``"single_plane"`` if the sequence's phantom has one plane, ``"unknown_plane"`` if its
        pose is unknown (the plane is estimated), else ``"multi_plane"``."""
        if name not in self.sequences:
            raise KeyError(f"{self.name}: no sequence {name!r} (have: {', '.join(self.sequences)})")
        if self.phantoms[self.sequences[name].phantom].pose_unknown:
            return "unknown_plane"
        planes = self.phantoms[self.sequences[name].phantom].planes
        return "single_plane" if planes is not None and len(planes) == 1 else "multi_plane"
