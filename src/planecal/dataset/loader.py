"""Loading and validating a drop-in dataset (``data/<name>/dataset.yaml``).

The format is fixed by ``docs/dataset_format.md``; its JSON schema ships as
``planecal/schemas/dataset.schema.json``.
:func:`load` validates the file against the schema, then enforces the rules the schema cannot
express (files exist, references resolve, board parity, finite numbers in plausible ranges,
...), and returns a frozen, typed :class:`Dataset`. A bad *frame* (a corrupt or wrongly sized
image, checked from the file's header; an invalid pose) is not refused: it is loaded with
:attr:`Frame.problem` set and the tracking stage drops it with that reason; the dataset is
refused only when a sequence has no usable frame left or every pose is the same. Every problem raises :class:`planecal.errors.DatasetError` with a message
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
from planecal.dataset.names import plain_name_problem
from planecal.dataset.ranges import pose_unit_problem, range_problem
from planecal.dataset.yaml_schema import describe_value, load_yaml, non_finite_numbers, schema, validate_schema
from planecal.errors import DatasetError
from planecal.geometry import normalize_planes, pose_problem
from planecal.io.images import image_problem

__all__ = ["load", "load_ground_truth"]

_RIGID_TOL = 1e-4  # orthonormality tolerance for given poses (trackers export ~1e-6 noise)


# --------------------------------------------------------------------------- loading
class _Ctx:
    """Carries the file and root so every check can name them."""

    def __init__(self, file: Path):
        self.file = file
        self.root = file.parent
        self.image_sizes: dict[str, tuple[int, int] | None] = {}  # "ultrasound", "camera": (w, h)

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
        """A given 4x4 pose, refused unless rigid."""
        T, why = self.pose(m)
        if why:
            self.fail(field_path, f"expected a rigid 4x4 transform (rotation part orthonormal, det +1): {why}")
        return T

    @staticmethod
    def pose(m) -> tuple[np.ndarray | None, str]:
        """A given 4x4 pose (read-only) and why it is unusable ("" if it is rigid)."""
        if m is None:
            return None, ""
        T = np.array(m, dtype=float)
        why = pose_problem(T, rigid_tol=_RIGID_TOL)
        T.setflags(write=False)
        return T, why

    def image(self, path: Path | None, kind: str) -> str:
        """Why an ``"ultrasound"`` or ``"camera"`` image is unusable (corrupt, wrong size), or ""."""
        if path is None:
            return ""
        why = image_problem(path, self.image_sizes.get(kind))
        return f"{path.relative_to(self.root) if path.is_relative_to(self.root) else path}: {why}" if why else ""

    def plausible(self, value, field_path: str, quantity: str) -> None:
        """Refuse a physical quantity outside its plausible range (see :mod:`planecal.dataset.ranges`)."""
        why = range_problem(value, quantity)
        if why:
            self.fail(field_path, why)


def _board(ctx: _Ctx, b: dict, fp: str, *, marker: bool = True) -> Board:
    """A checkerboard; ``marker``: its frame is a marker frame (not only an intrinsics target)."""
    rows, cols, s = int(b["rows"]), int(b["columns"]), float(b["square_mm"])
    ctx.plausible(s, f"{fp}.square_mm", "square")
    if (rows % 2) == (cols % 2):
        ctx.fail(fp, f"expected one inner-corner count even and the other odd, got rows={rows}, columns={cols}: "
                     "with both even or both odd the board looks the same after a 180-degree turn, so its "
                     "corner order, and hence the marker frame, would be ambiguous")
    if marker and rows > cols:
        # A rows x columns board is a columns x rows board turned 90 degrees: no image can tell
        # the two declarations apart, so the convention fixes one (x along the longer side).
        ctx.fail(fp, f"expected rows < columns, got rows={rows}, columns={cols}: rows and columns count inner "
                     "corners along the marker's y and x axes, and x runs along the board's longer side "
                     f"(the larger count is 'columns'); declare this board as rows: {cols}, columns: {rows}. "
                     "Swapped counts would be accepted by the detector and turn the marker frame by 90 degrees")
    tol = b.get("square_tolerance_mm")
    if tol is not None and not float(tol) < 0.1 * s:
        ctx.fail(f"{fp}.square_tolerance_mm", f"expected a tolerance below a tenth of the square ({s:g} mm), got {tol:g} mm: "
                                              "it is how well the measured square is known, e.g. 0.01-0.05 mm")
    return Board(rows, cols, s, None if tol is None else float(tol))


def _plane_tolerances(ctx: _Ctx, p: dict, fp: str) -> tuple | None:
    """A plane phantom's ``plane_tolerance``: per plane ``(offset_mm, normal_deg)``, or None."""
    tol = p.get("plane_tolerance")
    if tol is None:
        return None
    if "planes" not in p:
        ctx.fail(f"{fp}.plane_tolerance", "given for a phantom without 'planes'")
    n = len(p["planes"])
    items = [tol] * n if isinstance(tol, dict) else list(tol)
    if len(items) != n:
        ctx.fail(f"{fp}.plane_tolerance", f"expected one mapping for every plane or a list of {n} (one per plane), "
                                          f"got a list of {len(items)}")
    for k, t in enumerate(items):
        if float(t.get("normal_deg", 0.0)) >= 10.0:
            ctx.fail(f"{fp}.plane_tolerance" + ("" if isinstance(tol, dict) else f"[{k}]") + ".normal_deg",
                     f"expected an angle below 10 deg, got {t['normal_deg']:g}: it is how well the measured normal is known")
    return tuple((None if "offset_mm" not in t else float(t["offset_mm"]),
                  None if "normal_deg" not in t else float(t["normal_deg"])) for t in items)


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
        us = ctx.file_path(f.get("ultrasound"), f"{ffp}.ultrasound")
        cam = ctx.file_path(f.get("camera"), f"{ffp}.camera")
        pose, why = ctx.pose(f.get("pose"))
        # A bad frame is dropped downstream with its reason, not refused (see _usable_frames).
        problems = [(f"{ffp}.ultrasound", ctx.image(us, "ultrasound")), (f"{ffp}.camera", ctx.image(cam, "camera")),
                    (f"{ffp}.pose", why)]
        problem = next((f"{where}: {what}" for where, what in problems if what), "")
        out.append(Frame(id=fid, ultrasound=us, camera=cam, pose=pose, problem=problem))
    _usable_frames(ctx, out, fp)
    return out


def _usable_frames(ctx: _Ctx, frames: list[Frame], fp: str) -> None:
    """Refuse a list of frames that leaves nothing to calibrate with: every frame bad, every
    given pose the same (a tracker that did not update), or poses in metres
    (:func:`planecal.dataset.ranges.pose_unit_problem`)."""
    bad = [f for f in frames if f.problem]
    if frames and len(bad) == len(frames):
        ctx.fail(fp, f"every one of the {len(frames)} frames is unusable (first: {bad[0].problem})")
    poses = [f.pose for f in frames if f.pose is not None and not f.problem]
    if len(poses) > 1 and all(np.array_equal(p, poses[0]) for p in poses[1:]):
        ctx.fail(fp, f"all {len(poses)} frames have the same pose: the tracker did not update (a frozen or "
                     "disconnected tool?); a calibration needs the probe moved between frames")
    metres = pose_unit_problem([f.pose for f in frames if f.pose is not None and not f.problem])
    if metres:
        ctx.fail(f"{fp}[*].pose", metres)


def _resolve_file(path) -> Path:
    p = Path(path)
    if p.is_dir():
        p = p / DATASET_FILE
    return p


def _markers(ctx: _Ctx, raw: dict) -> dict[str, Board]:
    """The ``markers`` section: every checkerboard seen by the camera, by name."""
    return {k: _board(ctx, b, f"markers.{k}") for k, b in (raw.get("markers") or {}).items()}


def _camera(ctx: _Ctx, raw: dict, markers: dict[str, Board]) -> CameraSpec | None:
    """The ``camera`` section: given intrinsics or calibration images (None without a camera)."""
    tracking = raw["tracking"]
    if tracking == "camera":
        if "camera" not in raw:
            ctx.fail("camera", "missing: with tracking: camera the dataset needs a 'camera' section")
        if "probe" not in markers:
            ctx.fail("markers", "missing 'probe': with tracking: camera the probe's checkerboard must be given "
                                f"(have: {', '.join(markers) or 'none'})")
    if "camera" not in raw:
        return None
    c = raw["camera"]
    for k, n in enumerate(c["image_size"]):
        ctx.plausible(n, f"camera.image_size[{k}]", "image_size")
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
        board = _board(ctx, c["calibration"]["board"], "camera.calibration.board", marker=False)
        images = [ctx.file_path(p, f"camera.calibration.images[{k}]") for k, p in enumerate(c["calibration"]["images"])]
    return CameraSpec(tuple(c["image_size"]), matrix, dist, board, images)


def _ultrasound(ctx: _Ctx, raw: dict) -> UltrasoundSpec:
    """The ``ultrasound`` section: image geometry and the optional fan mask."""
    u = raw["ultrasound"]
    for k, n in enumerate(u["image_size"]):
        ctx.plausible(n, f"ultrasound.image_size[{k}]", "image_size")
    for k, a in enumerate(u["nominal_spacing_mm"]):
        ctx.plausible(a, f"ultrasound.nominal_spacing_mm[{k}]", "spacing")
    ctx.plausible(u["depth_mm"], "ultrasound.depth_mm", "depth")
    spacing = np.array(u["nominal_spacing_mm"], dtype=float)
    spacing.setflags(write=False)
    return UltrasoundSpec(tuple(u["image_size"]), spacing, float(u["depth_mm"]),
                          ctx.file_path(u.get("mask"), "ultrasound.mask"))


def _refuse_bad_image(ctx: _Ctx, path: Path | None, kind: str, field_path: str) -> None:
    """An image that is not a frame (the fan mask, a phantom's pose image) must be usable."""
    why = ctx.image(path, kind)
    if why:
        ctx.fail(field_path, why)


def _speed_of_sound(ctx: _Ctx, raw: dict) -> SpeedOfSound:
    """The ``speed_of_sound_m_s`` section."""
    sos = raw["speed_of_sound_m_s"]
    if "validation" in raw and "validation_medium" not in sos:
        ctx.fail("speed_of_sound_m_s", "missing 'validation_medium': needed because the dataset has validation frames")
    for key, v in sos.items():
        ctx.plausible(v, f"speed_of_sound_m_s.{key}", "imaging_speed" if key == "imaging_medium" else "speed_of_sound")
    return SpeedOfSound(float(sos["scanner"]), float(sos["calibration_medium"]),
                        float(sos["validation_medium"]) if "validation_medium" in sos else None,
                        float(sos["imaging_medium"]) if "imaging_medium" in sos else None)


def _planes(ctx: _Ctx, planes: list, fp: str) -> np.ndarray:
    """A plane phantom's ``planes``: (P, 4) with unit normals."""
    P = np.array(planes, dtype=float)
    norms = np.linalg.norm(P[:, :3], axis=1)
    for k, nrm in enumerate(norms):
        if not np.isfinite(P[k]).all() or nrm < 1e-9:
            ctx.fail(f"{fp}[{k}]", f"expected a plane [nx, ny, nz, d] with a non-zero normal, got {P[k].tolist()}")
    P = normalize_planes(P)
    P.setflags(write=False)
    return P


def _wires(ctx: _Ctx, wires: list, fp: str) -> list[Wire]:
    """A wire phantom's ``wires``, with unit directions and unique ids."""
    out, ids = [], set()
    for k, w in enumerate(wires):
        d = np.array(w["direction"], dtype=float)
        pt = np.array(w["point"], dtype=float)
        if not np.isfinite(d).all() or np.linalg.norm(d) < 1e-9:
            ctx.fail(f"{fp}[{k}].direction", f"expected a non-zero direction, got {d.tolist()}")
        wid = str(w["id"])
        if wid in ids:
            ctx.fail(f"{fp}[{k}].id", f"duplicate wire id {wid!r}")
        ids.add(wid)
        d = d / np.linalg.norm(d)
        d.setflags(write=False)
        pt.setflags(write=False)
        out.append(Wire(wid, pt, d))
    return out


def _phantom(ctx: _Ctx, name: str, p: dict, markers: dict[str, Board], tracking: str) -> Phantom:
    """One entry of the ``phantoms`` section."""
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
    if p.get("pose") == "unknown":
        if tracking != "tracker" or "planes" in p or "wires" in p or "pose_image" in p:
            ctx.fail(f"{fp}.pose", "'pose: unknown' (a flat plane estimated with the calibration) needs "
                                   "tracking: tracker and no 'planes', 'wires' or 'pose_image'")
        return Phantom(name, p.get("marker"), None, None, None, None, pose_unknown=True)
    return Phantom(
        name=name,
        marker=p.get("marker"),
        pose_image=ctx.file_path(p.get("pose_image"), f"{fp}.pose_image"),
        pose=ctx.rigid(p.get("pose"), f"{fp}.pose"),
        planes=_planes(ctx, p["planes"], f"{fp}.planes") if "planes" in p else None,
        wires=_wires(ctx, p["wires"], f"{fp}.wires") if "wires" in p else None,
        plane_tolerances=_plane_tolerances(ctx, p, fp),
    )


def _phantoms(ctx: _Ctx, raw: dict, markers: dict[str, Board]) -> dict[str, Phantom]:
    """The ``phantoms`` section."""
    phantoms = {name: _phantom(ctx, name, p, markers, raw["tracking"]) for name, p in raw["phantoms"].items()}
    for name, ph in phantoms.items():
        _refuse_bad_image(ctx, ph.pose_image, "camera", f"phantoms.{name}.pose_image")
    return phantoms


def _sequence(ctx: _Ctx, name: str, s: dict, phantoms: dict[str, Phantom], tracking: str) -> Sequence:
    """One entry of the ``sequences`` section: listed frames or a PLUS source."""
    fp = f"sequences.{name}"
    ph = s["phantom"]
    if ph not in phantoms:
        ctx.fail(f"{fp}.phantom", f"unknown phantom {ph!r} (phantoms: {', '.join(phantoms)})")
    if phantoms[ph].planes is None and not phantoms[ph].pose_unknown:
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
        if lag not in (None, "estimate"):
            ctx.plausible(lag, f"{fp}.plus.tracker_lag_s", "lag")
        doc = ctx.file_path(pl.get("lag_document"), f"{fp}.plus.lag_document")  # its fields: read by tracking
        plus = PlusSource(ctx.file_path(pl["file"], f"{fp}.plus.file"), pl["transform"],
                          "all" if sel == "all" else [int(i) for i in sel],
                          ctx.file_path(pl.get("tracker"), f"{fp}.plus.tracker"),
                          lag if lag in (None, "estimate") else float(lag), doc)
    else:
        frames = _frames(ctx, s["frames"], f"{fp}.frames", tracking)
    return Sequence(name, ph, frames, plus)


def _sequences(ctx: _Ctx, raw: dict, phantoms: dict[str, Phantom]) -> dict[str, Sequence]:
    """The ``sequences`` section."""
    return {name: _sequence(ctx, name, s, phantoms, raw["tracking"]) for name, s in raw["sequences"].items()}


def _validation(ctx: _Ctx, raw: dict, phantoms: dict[str, Phantom]) -> Validation | None:
    """The ``validation`` section (None when absent): wire-phantom frames."""
    if "validation" not in raw:
        return None
    v = raw["validation"]
    ph = v["phantom"]
    if ph not in phantoms:
        ctx.fail("validation.phantom", f"unknown phantom {ph!r} (phantoms: {', '.join(phantoms)})")
    if phantoms[ph].wires is None:
        ctx.fail("validation.phantom", f"phantom {ph!r} has no 'wires': the validation phantom must be a wire phantom")
    return Validation(ph, _frames(ctx, v["frames"], "validation.frames", raw["tracking"]))


def _check_numbers_and_name(ctx: _Ctx, raw: dict) -> None:
    """Every number finite; ``name`` a plain name (output file names are built from it)."""
    bad = non_finite_numbers(raw)
    if bad:
        ctx.fail(bad[0][0], f"expected a finite number, got {bad[0][1]}"
                            + (f" (also non-finite: {', '.join(f for f, _ in bad[1:4])})" if len(bad) > 1 else ""))
    if "name" in raw:
        why = plain_name_problem(raw["name"])
        if why:
            ctx.fail("name", why + ": planecal builds output file names from it")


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
    if raw is None:
        raise DatasetError(f"{file}: the file is empty (or only comments): a dataset.yaml is a mapping of fields, at "
                           f"least {', '.join(schema()['required'])} (docs/dataset_format.md)")
    if not isinstance(raw, dict):
        raise DatasetError(f"{file}: (top level): expected a mapping of fields, got {describe_value(raw)}")
    validate_schema(raw, file)
    ctx = _Ctx(file)
    _check_numbers_and_name(ctx, raw)
    markers = _markers(ctx, raw)
    camera = _camera(ctx, raw, markers)
    ultrasound = _ultrasound(ctx, raw)
    ctx.image_sizes = {"ultrasound": ultrasound.image_size, "camera": camera.image_size if camera else None}
    _refuse_bad_image(ctx, ultrasound.mask, "ultrasound", "ultrasound.mask")
    speed = _speed_of_sound(ctx, raw)
    phantoms = _phantoms(ctx, raw, markers)
    sequences = _sequences(ctx, raw, phantoms)
    validation = _validation(ctx, raw, phantoms)
    return Dataset(
        root=ctx.root,
        name=raw.get("name", ctx.root.name),
        description=raw.get("description", ""),
        tracking=raw["tracking"],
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
        raise DatasetError(f"{p}: format_version: expected 1, got {describe_value(gt.get('format_version') if isinstance(gt, dict) else gt)}")
    for key in ("calibration", "calibration_nominal"):
        if key in gt:
            try:
                gt[key + "_obj"] = Calibration.from_dict(gt[key])
            except (KeyError, TypeError, ValueError) as exc:
                raise DatasetError(f"{p}: {key}: expected rotation (3x3), translation (3), scale (2): {exc}") from None
    return gt
