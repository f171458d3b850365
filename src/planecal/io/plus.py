"""Reading and writing PLUS toolkit sequence files (tracked ultrasound recordings).

Two containers are supported, as written by PLUS (``vtkPlusMetaImageSequenceIO``,
``vtkPlusNrrdSequenceIO``) and by its successor library IGSIO:

- MetaImage, ``.mha`` / ``.igs.mha``: a text header of ``key = value`` lines ending with
  ``ElementDataFile = LOCAL`` (or the name of a separate pixel file), then the pixel block,
  zlib-compressed when ``CompressedData = True``.
- NRRD, ``.nrrd`` / ``.seq.nrrd`` / ``.igs.nrrd`` (or a detached ``.nhdr``): a ``NRRD000x``
  magic line, ``field: value`` lines, custom ``key:=value`` lines, a blank line, then the
  pixel block (``encoding: raw`` or ``gzip``/``gz``).

Per-frame fields are named ``Seq_Frame%04d_<Field>``; a field ``<From>To<To>Transform``
(16 numbers, row-major 4x4) is a pose and ``<From>To<To>TransformStatus`` its status
(``OK``; anything else, e.g. ``INVALID``, marks the pose unusable).

Image orientation: PLUS's ``UltrasoundImageOrientation`` has two letters, the direction of
increasing column index then of increasing row index: ``M``/``U`` (towards the probe's
marked / unmarked side), ``F``/``N`` (far from / near the transducer). ``MF`` (columns towards
the marked side, rows increasing with depth) is the standard B-mode orientation in memory, and
:func:`read_sequence` always returns MF images, like PLUS does: ``MN`` is flipped vertically,
``UF`` horizontally, ``UN`` both, and the transposed RF-style orientations (``FM``, ``FU``,
``NM``, ``NU``) are transposed first. A missing or ``??`` orientation is taken as MF. The
original value is kept in ``header["UltrasoundImageOrientation"]`` and the applied conversion in
:attr:`PlusSequence.orientation_in_file`. Tracker poses (``ProbeToReference`` etc.) do not
depend on the image and are returned unchanged; a calibration computed from the returned
images is one of MF pixel coordinates, as in PLUS.
"""

from __future__ import annotations

import gzip
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planecal.errors import DatasetError
from planecal.io.plus_header import (
    Header,
    parse_metaimage,
    parse_nrrd,
    transform_names,
)

__all__ = ["PlusSequence", "read_sequence", "write_sequence"]


@dataclass(frozen=True)
class PlusSequence:
    """A tracked ultrasound sequence read from a PLUS file.

    Attributes
    ----------
    path : Path
        The file read.
    images : ndarray, shape (F, H, W), uint8
        The frames, in MF orientation (see the module docstring).
    transforms : dict[str, ndarray of shape (F, 4, 4)]
        Every per-frame transform, keyed by its name without the ``Transform`` suffix (e.g.
        ``"ProbeToReference"``). Frames where it is missing or non-finite hold NaN.
    valid : dict[str, ndarray of shape (F,), bool]
        Per transform: True where the value is present, finite and its status is OK (a
        missing status counts as OK).
    timestamps : ndarray, shape (F,), float
        ``Timestamp`` per frame, seconds; NaN where missing.
    image_valid : ndarray, shape (F,), bool
        From ``ImageStatus`` (missing = valid).
    header : dict[str, str]
        Global (non-frame) header fields, raw strings.
    frame_fields : list[dict[str, str]]
        All per-frame fields, raw strings (length F).
    orientation_in_file : str
        The ``UltrasoundImageOrientation`` the pixel block was stored in.
    """

    path: Path
    images: np.ndarray
    transforms: dict
    valid: dict
    timestamps: np.ndarray
    image_valid: np.ndarray
    header: dict
    frame_fields: list = field(repr=False)
    orientation_in_file: str = "MF"
    _reasons: dict = field(default_factory=dict, repr=False)

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.images.shape[0])

    def dropped(self, name: str) -> list[tuple[int, str]]:
        """Frames whose transform ``name`` is unusable, with the reason.

        Parameters
        ----------
        name : str
            Transform name without the ``Transform`` suffix, e.g. ``"ProbeToReference"``.

        Returns
        -------
        list of (frame_index, reason)
            Ascending frame index; reason is e.g. ``"status INVALID"``, ``"missing"`` or
            ``"non-finite values"``.

        Raises
        ------
        KeyError
            If no frame of the file has that transform.
        """
        if name not in self.transforms:
            raise KeyError(
                f"{self.path}: no transform {name!r} in the file (available: "
                f"{sorted(self.transforms)})"
            )
        return list(self._reasons.get(name, []))


# --------------------------------------------------------------------------------------
# reading


def read_sequence(path) -> PlusSequence:
    """Read a PLUS sequence file (``.mha``, ``.igs.mha``, ``.nrrd``, ``.seq.nrrd``, ``.nhdr``).

    Parameters
    ----------
    path : str or Path
        The sequence file. The container is recognised by its content (a ``NRRD`` magic line,
        otherwise MetaImage), not by its extension.

    Returns
    -------
    PlusSequence
        ``images`` (F, H, W) uint8 in MF orientation; ``transforms`` {name: (F, 4, 4)};
        ``valid`` {name: (F,) bool}; ``timestamps`` (F,); ``image_valid`` (F,); ``header``.
        16-bit pixels are converted to 8 bits by keeping the high byte (as
        :func:`planecal.io.images.read_image` does); 3- or 4-channel pixels are converted to
        grey (ITU-R BT.601 luma).

    Raises
    ------
    DatasetError
        If the file is missing or unreadable, the header is malformed, the pixel block is
        truncated, does not decompress or does not match the header's dimensions, the element
        type is unsupported, or a per-frame value is malformed (the message names the file,
        the frame and the field).
    """
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"{p}: PLUS sequence file not found")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise DatasetError(f"{p}: cannot read the PLUS sequence file ({exc})") from exc
    if not raw:
        raise DatasetError(f"{p}: empty file, not a PLUS sequence file")
    if raw.startswith(b"NRRD"):
        meta = parse_nrrd(p, raw)
    else:
        meta = parse_metaimage(p, raw)
    return _assemble(p, meta)


def _assemble(p: Path, m: Header) -> PlusSequence:
    F = m.n_frames
    bad = [k for k in m.frames if k >= F]
    if bad:
        raise DatasetError(
            f"{p}: per-frame fields for frame {min(bad)} but the header's dimensions give "
            f"{F} frame(s): dimension mismatch"
        )
    images = _decode_pixels(p, m)
    orient_raw = m.header.get("UltrasoundImageOrientation", "MF").strip().upper()
    images = _to_mf(p, images, orient_raw)

    frame_fields = [dict(m.frames.get(k, {})) for k in range(F)]
    names = transform_names(dict(enumerate(frame_fields)))
    transforms, valid, reasons = {}, {}, {}
    for name in names:
        T = np.full((F, 4, 4), np.nan)
        ok = np.zeros(F, dtype=bool)
        why: list[tuple[int, str]] = []
        for k, fr in enumerate(frame_fields):
            text = fr.get(name + "Transform")
            status = fr.get(name + "TransformStatus", "OK").strip()
            if text is None:
                why.append((k, "missing"))
                continue
            try:
                vals = np.array([float(s) for s in text.split()])
            except ValueError:
                raise DatasetError(
                    f"{p}: frame {k}: {name}Transform = {text[:80]!r} is not a list of numbers"
                ) from None
            if vals.size != 16:
                raise DatasetError(
                    f"{p}: frame {k}: {name}Transform has {vals.size} numbers, expected 16 "
                    f"(row-major 4x4)"
                )
            T[k] = vals.reshape(4, 4)
            if status.upper() != "OK":
                why.append((k, f"status {status}"))
            elif not np.all(np.isfinite(vals)):
                why.append((k, "non-finite values"))
            else:
                ok[k] = True
        transforms[name], valid[name], reasons[name] = T, ok, why

    timestamps = np.full(F, np.nan)
    image_valid = np.ones(F, dtype=bool)
    for k, fr in enumerate(frame_fields):
        if "Timestamp" in fr:
            try:
                timestamps[k] = float(fr["Timestamp"])
            except ValueError:
                raise DatasetError(f"{p}: frame {k}: Timestamp = {fr['Timestamp']!r} is not a number") from None
        status = fr.get("ImageStatus")
        if status is not None and status.strip().upper() != "OK":
            image_valid[k] = False
    return PlusSequence(
        path=p,
        images=images,
        transforms=transforms,
        valid=valid,
        timestamps=timestamps,
        image_valid=image_valid,
        header=dict(m.header),
        frame_fields=frame_fields,
        orientation_in_file=orient_raw if orient_raw not in ("", "??") else "MF",
        _reasons=reasons,
    )


def _decode_pixels(p: Path, m: Header) -> np.ndarray:
    F, H, W, C = m.n_frames, m.height, m.width, m.channels
    a = np.frombuffer(m.pixels, dtype=m.dtype).reshape(F, H, W, C) if m.pixels else np.zeros((F, H, W, C), m.dtype)
    if C == 1:
        a = a[..., 0]
    elif C in (3, 4):
        a = a[..., 0] * 0.299 + a[..., 1] * 0.587 + a[..., 2] * 0.114
        a = np.rint(a).astype(m.dtype.newbyteorder("="))
    else:
        raise DatasetError(f"{p}: {C} channels per pixel: expected 1 (grey), 3 or 4 (colour)")
    kind = m.dtype.newbyteorder("=")
    if kind == np.uint8:
        return np.ascontiguousarray(a, dtype=np.uint8)
    if kind == np.uint16:
        return np.ascontiguousarray(a.astype(np.uint16) >> 8, dtype=np.uint8)
    raise DatasetError(
        f"{p}: pixel type {kind} is not supported: expected unsigned 8-bit (or 16-bit, "
        f"converted to 8 bits)"
    )


def _to_mf(p: Path, images: np.ndarray, orient: str) -> np.ndarray:
    """Convert (F, H, W) images stored in ``orient`` to MF (see the module docstring).

    A third letter (``MFA``, ``UND``, ...: PLUS's direction of the frame axis, ascending or
    descending) does not change a 2-D frame and is ignored; ``XX`` (PLUS: undefined) is accepted
    for a file without pixels (a tracker-only buffer).
    """
    if len(orient) == 3 and orient[2] in "AD":
        orient = orient[:2]
    if orient == "XX" and images.size == 0:
        return images
    if orient in ("", "??", "MF"):
        return images
    if len(orient) != 2 or set(orient) - set("MUFN") or (orient[0] in "MU") == (orient[1] in "MU"):
        raise DatasetError(f"{p}: unknown UltrasoundImageOrientation {orient!r}")
    if orient[0] in "FN":  # first (column) axis along depth: transpose to put depth on rows
        images = np.swapaxes(images, 1, 2)
        orient = orient[::-1]
    if orient[0] == "U":
        images = images[:, :, ::-1]
    if orient[1] == "N":
        images = images[:, ::-1, :]
    return np.ascontiguousarray(images)


# --------------------------------------------------------------------------------------
# writing


def write_sequence(
    path,
    images,
    transforms: dict | None = None,
    valid: dict | None = None,
    compress: bool = True,
    *,
    timestamps=None,
    image_valid=None,
    header: dict | None = None,
) -> Path:
    """Write a PLUS sequence file (MetaImage or NRRD, chosen by the file name).

    Parameters
    ----------
    path : str or Path
        ``*.nrrd`` / ``*.seq.nrrd`` writes NRRD (``encoding: gzip`` or ``raw``); anything else
        (``*.mha``, ``*.igs.mha``) writes MetaImage with ``ElementDataFile = LOCAL``.
    images : array_like, shape (F, H, W), uint8
        Frames in MF orientation.
    transforms : dict[str, array_like of shape (F, 4, 4)], optional
        Per-frame poses, keyed by name without the ``Transform`` suffix. NaN entries are
        written as ``nan`` (and read back as invalid).
    valid : dict[str, array_like of shape (F,), bool], optional
        Per transform: False writes ``TransformStatus = INVALID``. Default: all OK.
    compress : bool
        zlib (MetaImage, ``CompressedData = True``) / gzip (NRRD) the pixel block.
    timestamps : array_like, shape (F,), optional
        Default: 0, 1, 2, ... seconds.
    image_valid : array_like, shape (F,), bool, optional
        False writes ``ImageStatus = INVALID``. Default: all OK.
    header : dict[str, str], optional
        Extra global fields.

    Returns
    -------
    Path
        The file written.
    """
    p = Path(path)
    imgs = np.asarray(images)
    if imgs.ndim != 3 or imgs.dtype != np.uint8:
        raise ValueError(f"images must be (F, H, W) uint8, got {imgs.shape} {imgs.dtype}")
    F, H, W = imgs.shape
    transforms = transforms or {}
    valid = valid or {}
    ts = np.arange(F, dtype=float) if timestamps is None else np.asarray(timestamps, float)
    iv = np.ones(F, bool) if image_valid is None else np.asarray(image_valid, bool)
    frame_lines = []
    for k in range(F):
        fields = []
        for name, T in transforms.items():
            T = np.asarray(T, dtype=float)
            if T.shape != (F, 4, 4):
                raise ValueError(f"transform {name!r} must be ({F}, 4, 4), got {T.shape}")
            ok = bool(np.asarray(valid.get(name, np.ones(F, bool)))[k])
            fields.append((f"{name}Transform", " ".join(repr(float(x)) for x in T[k].ravel())))
            fields.append((f"{name}TransformStatus", "OK" if ok else "INVALID"))
        fields.append(("Timestamp", repr(float(ts[k]))))
        fields.append(("ImageStatus", "OK" if iv[k] else "INVALID"))
        frame_lines.append([(f"Seq_Frame{k:04d}_{n}", v) for n, v in fields])
    pixels = imgs.tobytes()
    is_nrrd = p.name.lower().endswith((".nrrd", ".nhdr"))
    extra = dict(header or {})
    if is_nrrd:
        data = gzip.compress(pixels, mtime=0) if compress else pixels
        out = [
            "NRRD0004",
            "# PLUS sequence written by planecal",
            "type: unsigned char",
            "dimension: 3",
            "space dimension: 2",
            f"sizes: {W} {H} {F}",
            "kinds: domain domain list",
            "space directions: (1,0) (0,1) none",
            "space origin: (0,0)",
            "endian: little",
            f"encoding: {'gzip' if compress else 'raw'}",
            "UltrasoundImageOrientation:=MF",
            "UltrasoundImageType:=BRIGHTNESS",
        ]
        out += [f"{k}:={v}" for k, v in extra.items()]
        out += [f"{k}:={v}" for fl in frame_lines for k, v in fl]
        text = "\n".join(out) + "\n\n"
    else:
        data = zlib.compress(pixels) if compress else pixels
        out = [
            "ObjectType = Image",
            "NDims = 3",
            "AnatomicalOrientation = RAI",
            "BinaryData = True",
            "BinaryDataByteOrderMSB = False",
            "CenterOfRotation = 0 0 0",
            f"CompressedData = {'True' if compress else 'False'}",
        ]
        if compress:
            out.append(f"CompressedDataSize = {len(data)}")
        out += [
            f"DimSize = {W} {H} {F}",
            "ElementSpacing = 1 1 1",
            "ElementType = MET_UCHAR",
            "Offset = 0 0 0",
            "TransformMatrix = 1 0 0 0 1 0 0 0 1",
            "UltrasoundImageOrientation = MF",
            "UltrasoundImageType = BRIGHTNESS",
        ]
        out += [f"{k} = {v}" for k, v in extra.items()]
        out += [f"{k} = {v}" for fl in frame_lines for k, v in fl]
        out.append("ElementDataFile = LOCAL")
        text = "\n".join(out) + "\n"
    p.write_bytes(text.encode("utf-8") + data)
    return p
