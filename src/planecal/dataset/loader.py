"""Loading and validating a drop-in dataset (``data/<name>/dataset.yaml``).

The format is fixed by ``docs/dataset_format.md``; its JSON schema ships as
``planecal/schemas/dataset.schema.json`` (a byte-identical copy is in ``workflow/schemas/``).
:func:`load` validates the file against the schema, then enforces the rules the schema cannot
express (files exist, references resolve, board parity, ...), and returns a frozen, typed
:class:`Dataset`. Every problem raises :class:`planecal.errors.DatasetError` with a message
naming the file, the field (as a path such as ``sequences.single_plane.frames[3].ultrasound``)
and what was expected.

:func:`load_ground_truth` reads ``ground_truth.yaml`` (simulated datasets only). It is for
evaluation code; :func:`load` never reads it.

Examples
--------
>>> ds = load("data/sim_default")                      # doctest: +SKIP
>>> ds.sequences["single_plane"].frames[0].ultrasound  # doctest: +SKIP
PosixPath('.../data/sim_default/us/single_plane/0000.png')
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from planecal.dataset.model import (
    DATASET_FILE,
    GROUND_TRUTH_FILE,
    Board,
    CameraSpec,
    Dataset,
    Frame,
    Phantom,
    PlusSource,
    Sequence,
    SpeedOfSound,
    UltrasoundSpec,
    Validation,
    Wire,
)
from planecal.dataset.yaml_schema import _got, _validate_schema, load_yaml
from planecal.errors import DatasetError
from planecal.geometry import normalize_planes

__all__ = ["load", "load_ground_truth"]

_RIGID_TOL = 1e-4  # orthonormality tolerance for given poses (trackers export ~1e-6 noise)


# --------------------------------------------------------------------------- loading
class _Ctx:
    """Carries the file and root so every check can name them."""

    def __init__(self, file: Path):
        self.file = file
        self.root = file.parent

    def fail(self, field_path: str, what: str):
        raise DatasetError(f"{self.file}: {field_path}: {what}")

    def file_path(self, rel: str | None, field_path: str) -> Path | None:
        if rel is None:
            return None
        p = Path(rel)
        p = p if p.is_absolute() else self.root / p
        if not p.is_file():
            self.fail(field_path, f"file not found: {rel!r} (looked for {p})")
        if not os.access(p, os.R_OK):
            self.fail(field_path, f"file not readable: {rel!r}")
        return p

    def rigid(self, m, field_path: str) -> np.ndarray | None:
        if m is None:
            return None
        T = np.array(m, dtype=float)
        if not np.all(np.isfinite(T)):
            self.fail(field_path, "expected finite numbers in the 4x4 transform")
        if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
            self.fail(field_path, f"expected a rigid 4x4 transform with last row [0, 0, 0, 1], got {T[3].tolist()}")
        R = T[:3, :3]
        err = np.abs(R.T @ R - np.eye(3)).max()
        if err > _RIGID_TOL or np.linalg.det(R) < 0:
            self.fail(field_path, f"expected a rigid transform (rotation part orthonormal, det +1); "
                                  f"max |R^T R - I| = {err:.2e}, det = {np.linalg.det(R):.4f}")
        T.setflags(write=False)
        return T


def _board(ctx: _Ctx, b: dict, fp: str) -> Board:
    rows, cols, s = int(b["rows"]), int(b["columns"]), float(b["square_mm"])
    if (rows % 2) == (cols % 2):
        ctx.fail(fp, f"expected one inner-corner count even and the other odd, got rows={rows}, columns={cols}: "
                     "with both even or both odd the board looks the same after a 180-degree turn, so its "
                     "corner order, and hence the marker frame, would be ambiguous")
    return Board(rows, cols, s)


def _frames(ctx: _Ctx, frames: list, fp: str, tracking: str) -> list[Frame]:
    out, seen = [], {}
    for k, f in enumerate(frames):
        ffp = f"{fp}[{k}]"
        fid = int(f["id"])
        if fid in seen:
            ctx.fail(f"{ffp}.id", f"duplicate frame id {fid} (also at {fp}[{seen[fid]}])")
        seen[fid] = k
        if tracking == "camera" and "camera" not in f:
            ctx.fail(ffp, "missing field 'camera': with tracking: camera every frame needs a camera image")
        if tracking == "tracker" and "pose" not in f:
            ctx.fail(ffp, "missing field 'pose': with tracking: tracker every listed frame needs a 4x4 pose "
                          "(or give the sequence a 'plus' source)")
        out.append(Frame(
            id=fid,
            ultrasound=ctx.file_path(f.get("ultrasound"), f"{ffp}.ultrasound"),
            camera=ctx.file_path(f.get("camera"), f"{ffp}.camera"),
            pose=ctx.rigid(f.get("pose"), f"{ffp}.pose"),
        ))
    return out


def _resolve_file(path) -> Path:
    p = Path(path)
    if p.is_dir():
        p = p / DATASET_FILE
    return p


def load(path) -> Dataset:
    """Load and validate a dataset.

    Parameters
    ----------
    path : str or Path
        The dataset folder or its ``dataset.yaml``.

    Returns
    -------
    Dataset

    Raises
    ------
    DatasetError
        If the file is missing or invalid; the message names the file, the field and what
        was expected.
    """
    file = _resolve_file(path).absolute()
    raw = load_yaml(file)
    if not isinstance(raw, dict):
        raise DatasetError(f"{file}: (top level): expected a mapping of fields, got {_got(raw)}")
    _validate_schema(raw, file)
    ctx = _Ctx(file)
    tracking = raw["tracking"]

    # markers
    markers = {k: _board(ctx, b, f"markers.{k}") for k, b in (raw.get("markers") or {}).items()}

    # camera
    camera = None
    if tracking == "camera":
        if "camera" not in raw:
            ctx.fail("camera", "missing: with tracking: camera the dataset needs a 'camera' section")
        if "probe" not in markers:
            ctx.fail("markers", "missing 'probe': with tracking: camera the probe's checkerboard must be given "
                                f"(have: {', '.join(markers) or 'none'})")
    if "camera" in raw:
        c = raw["camera"]
        has_i, has_c = "intrinsics" in c, "calibration" in c
        if has_i == has_c:
            ctx.fail("camera", "expected exactly one of 'intrinsics' (matrix + distortion) or 'calibration' "
                               f"(board + images), got {'both' if has_i else 'neither'}")
        matrix = dist = board = None
        images: list[Path] = []
        if has_i:
            matrix = np.array(c["intrinsics"]["matrix"], dtype=float)
            dist = np.array(c["intrinsics"]["distortion"], dtype=float)
            if len(dist) not in (4, 5, 8, 12, 14):
                ctx.fail("camera.intrinsics.distortion", f"expected 4, 5, 8, 12 or 14 coefficients (OpenCV order), got {len(dist)}")
            if not (matrix[0, 0] > 0 and matrix[1, 1] > 0 and np.allclose(matrix[2], [0, 0, 1])):
                ctx.fail("camera.intrinsics.matrix", "expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
            matrix.setflags(write=False)
            dist.setflags(write=False)
        else:
            board = _board(ctx, c["calibration"]["board"], "camera.calibration.board")
            images = [ctx.file_path(p, f"camera.calibration.images[{k}]") for k, p in enumerate(c["calibration"]["images"])]
        camera = CameraSpec(tuple(c["image_size"]), matrix, dist, board, images)

    # ultrasound
    u = raw["ultrasound"]
    spacing = np.array(u["nominal_spacing_mm"], dtype=float)
    spacing.setflags(write=False)
    ultrasound = UltrasoundSpec(tuple(u["image_size"]), spacing, float(u["depth_mm"]),
                                ctx.file_path(u.get("mask"), "ultrasound.mask"))

    sos = raw["speed_of_sound_m_s"]
    if "validation" in raw and "validation_medium" not in sos:
        ctx.fail("speed_of_sound_m_s", "missing 'validation_medium': needed because the dataset has validation frames")
    speed = SpeedOfSound(float(sos["scanner"]), float(sos["calibration_medium"]),
                         float(sos["validation_medium"]) if "validation_medium" in sos else None)

    # phantoms
    phantoms: dict[str, Phantom] = {}
    for name, p in raw["phantoms"].items():
        fp = f"phantoms.{name}"
        if "planes" in p and "wires" in p:
            ctx.fail(fp, "expected either 'planes' (a plane phantom) or 'wires' (a wire phantom), got both")
        if "marker" in p and p["marker"] not in markers:
            ctx.fail(f"{fp}.marker", f"unknown marker {p['marker']!r} (markers: {', '.join(markers) or 'none'})")
        if tracking == "camera" and "pose" not in p:
            if "pose_image" not in p:
                ctx.fail(fp, "expected 'pose_image' (a camera image of its marker) or 'pose' with tracking: camera")
            if "marker" not in p:
                ctx.fail(fp, "missing 'marker': a phantom located from 'pose_image' needs its board in 'markers'")
        if tracking == "tracker" and "pose" not in p:
            ctx.fail(fp, "missing 'pose': with tracking: tracker every phantom needs its 4x4 station_from_phantom")
        planes = None
        if "planes" in p:
            P = np.array(p["planes"], dtype=float)
            norms = np.linalg.norm(P[:, :3], axis=1)
            for k, nrm in enumerate(norms):
                if not np.isfinite(P[k]).all() or nrm < 1e-9:
                    ctx.fail(f"{fp}.planes[{k}]", f"expected a plane [nx, ny, nz, d] with a non-zero normal, got {P[k].tolist()}")
            planes = normalize_planes(P)
            planes.setflags(write=False)
        wires = None
        if "wires" in p:
            wires, ids = [], set()
            for k, w in enumerate(p["wires"]):
                d = np.array(w["direction"], dtype=float)
                pt = np.array(w["point"], dtype=float)
                if not np.isfinite(d).all() or np.linalg.norm(d) < 1e-9:
                    ctx.fail(f"{fp}.wires[{k}].direction", f"expected a non-zero direction, got {d.tolist()}")
                wid = str(w["id"])
                if wid in ids:
                    ctx.fail(f"{fp}.wires[{k}].id", f"duplicate wire id {wid!r}")
                ids.add(wid)
                d = d / np.linalg.norm(d)
                d.setflags(write=False)
                pt.setflags(write=False)
                wires.append(Wire(wid, pt, d))
        phantoms[name] = Phantom(
            name=name,
            marker=p.get("marker"),
            pose_image=ctx.file_path(p.get("pose_image"), f"{fp}.pose_image"),
            pose=ctx.rigid(p.get("pose"), f"{fp}.pose"),
            planes=planes,
            wires=wires,
        )

    # sequences
    sequences: dict[str, Sequence] = {}
    for name, s in raw["sequences"].items():
        fp = f"sequences.{name}"
        ph = s["phantom"]
        if ph not in phantoms:
            ctx.fail(f"{fp}.phantom", f"unknown phantom {ph!r} (phantoms: {', '.join(phantoms)})")
        if phantoms[ph].planes is None:
            ctx.fail(f"{fp}.phantom", f"phantom {ph!r} has no 'planes': a calibration sequence needs a plane phantom")
        has_f, has_p = "frames" in s, "plus" in s
        if has_f == has_p:
            ctx.fail(fp, f"expected exactly one of 'frames' or 'plus', got {'both' if has_f else 'neither'}")
        plus = None
        frames: list[Frame] = []
        if has_p:
            if tracking != "tracker":
                ctx.fail(f"{fp}.plus", "a PLUS source gives tracker poses: it needs tracking: tracker")
            pl = s["plus"]
            sel = pl.get("frames", "all")
            lag = pl.get("tracker_lag_s")
            plus = PlusSource(ctx.file_path(pl["file"], f"{fp}.plus.file"), pl["transform"],
                              "all" if sel == "all" else [int(i) for i in sel],
                              ctx.file_path(pl.get("tracker"), f"{fp}.plus.tracker"),
                              lag if lag in (None, "estimate") else float(lag))
        else:
            frames = _frames(ctx, s["frames"], f"{fp}.frames", tracking)
        sequences[name] = Sequence(name, ph, frames, plus)

    validation = None
    if "validation" in raw:
        v = raw["validation"]
        ph = v["phantom"]
        if ph not in phantoms:
            ctx.fail("validation.phantom", f"unknown phantom {ph!r} (phantoms: {', '.join(phantoms)})")
        if phantoms[ph].wires is None:
            ctx.fail("validation.phantom", f"phantom {ph!r} has no 'wires': the validation phantom must be a wire phantom")
        validation = Validation(ph, _frames(ctx, v["frames"], "validation.frames", tracking))

    return Dataset(
        root=ctx.root,
        name=raw.get("name", ctx.root.name),
        description=raw.get("description", ""),
        tracking=tracking,
        camera=camera,
        markers=markers,
        ultrasound=ultrasound,
        speed_of_sound=speed,
        phantoms=phantoms,
        sequences=sequences,
        validation=validation,
        raw=raw,
    )


def load_ground_truth(path) -> dict:
    """Read ``ground_truth.yaml`` of a simulated dataset (for evaluation code only).

    Parameters
    ----------
    path : str or Path
        The dataset folder, its ``dataset.yaml`` or the ``ground_truth.yaml`` itself.

    Returns
    -------
    dict
        The parsed file (nested lists, as documented in docs/dataset_format.md), with two
        conveniences added: ``gt["calibration_obj"]`` and ``gt["calibration_nominal_obj"]``, the
        :class:`planecal.Calibration` objects of ``calibration`` / ``calibration_nominal``.

    Raises
    ------
    DatasetError
        If the file is missing (e.g. a real, non-simulated dataset) or malformed.
    """
    from planecal.calibration import Calibration

    p = Path(path)
    if p.is_dir():
        p = p / GROUND_TRUTH_FILE
    elif p.name == DATASET_FILE:
        p = p.with_name(GROUND_TRUTH_FILE)
    gt = load_yaml(p)
    if not isinstance(gt, dict) or gt.get("format_version") != 1:
        raise DatasetError(f"{p}: format_version: expected 1, got {_got(gt.get('format_version') if isinstance(gt, dict) else gt)}")
    for key in ("calibration", "calibration_nominal"):
        if key in gt:
            try:
                gt[key + "_obj"] = Calibration.from_dict(gt[key])
            except (KeyError, TypeError, ValueError) as exc:
                raise DatasetError(f"{p}: {key}: expected rotation (3x3), translation (3), scale (2): {exc}") from None
    return gt
