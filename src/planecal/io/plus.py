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
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planecal.errors import DatasetError

__all__ = ["PlusSequence", "read_sequence", "write_sequence"]

_FRAME_FIELD = re.compile(r"^Seq_Frame(\d+)_(.+)$", re.IGNORECASE)

# MetaImage element types -> numpy dtype (little endian base; byte order applied later).
_MET_TYPES = {
    "MET_UCHAR": np.uint8,
    "MET_USHORT": np.uint16,
}
_NRRD_TYPES = {
    "uchar": np.uint8, "unsigned char": np.uint8, "uint8": np.uint8, "uint8_t": np.uint8,
    "ushort": np.uint16, "unsigned short": np.uint16, "uint16": np.uint16,
    "uint16_t": np.uint16, "unsigned short int": np.uint16,
}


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
        meta = _parse_nrrd(p, raw)
    else:
        meta = _parse_metaimage(p, raw)
    return _assemble(p, meta)


@dataclass
class _Meta:
    header: dict
    frames: dict  # frame index -> {field: value}
    width: int
    height: int
    n_frames: int
    channels: int
    dtype: np.dtype
    pixels: bytes | None  # decoded (decompressed) pixel bytes


def _split_header_lines(p: Path, raw: bytes, is_end):
    """Yield (line_number, text) header lines; return the byte offset after the last one.

    ``is_end(text)`` says whether a line ends the header (it is yielded too).
    """
    pos = 0
    n = 0
    lines = []
    while True:
        nl = raw.find(b"\n", pos)
        if nl < 0:
            raise DatasetError(
                f"{p}: header ends without its terminating line (truncated file, or not a PLUS "
                f"sequence file)"
            )
        chunk = raw[pos:nl]
        pos = nl + 1
        n += 1
        try:
            text = chunk.decode("utf-8").rstrip("\r")
        except UnicodeDecodeError:
            raise DatasetError(
                f"{p}: header line {n} is not text (truncated or corrupt header, or not a "
                f"PLUS sequence file)"
            ) from None
        lines.append((n, text))
        if is_end(text):
            return lines, pos


def _parse_metaimage(p: Path, raw: bytes) -> _Meta:
    lines, data_offset = _split_header_lines(
        p, raw, lambda t: t.split("=", 1)[0].strip().lower() == "elementdatafile"
    )
    header: dict[str, str] = {}
    frames: dict[int, dict[str, str]] = {}
    for n, text in lines:
        if not text.strip():
            continue
        if "=" not in text:
            raise DatasetError(f"{p}: header line {n} is not 'key = value': {text[:80]!r}")
        key, value = (s.strip() for s in text.split("=", 1))
        _store_field(p, header, frames, key, value)
    hk = {k.lower(): k for k in header}

    def get(name, default=None):
        k = hk.get(name.lower())
        return header[k] if k is not None else default

    if get("ObjectType", "Image").lower() != "image":
        raise DatasetError(f"{p}: ObjectType is {get('ObjectType')!r}, expected 'Image'")
    dims = _ints(p, "DimSize", get("DimSize"))
    ndims = int(_ints(p, "NDims", get("NDims", str(len(dims))))[0])
    if len(dims) != ndims:
        raise DatasetError(f"{p}: DimSize has {len(dims)} values but NDims = {ndims}")
    width, height, n_frames = _frame_dims(p, "DimSize", dims)
    etype = get("ElementType")
    if etype is None:
        raise DatasetError(f"{p}: header has no ElementType")
    if width * height == 0 and etype.upper() == "MET_OTHER":
        # A tracker-only buffer (DimSize = 0 0 N): PLUS writes MET_OTHER, there are no pixels.
        etype = "MET_UCHAR"
    if etype.upper() not in _MET_TYPES:
        raise DatasetError(
            f"{p}: unsupported ElementType {etype!r} (supported: MET_UCHAR; MET_USHORT is "
            f"converted to 8 bits)"
        )
    dtype = np.dtype(_MET_TYPES[etype.upper()])
    msb = _bool(p, "BinaryDataByteOrderMSB", get("BinaryDataByteOrderMSB", get("ElementByteOrderMSB", "False")))
    dtype = dtype.newbyteorder(">" if msb else "<")
    channels = int(_ints(p, "ElementNumberOfChannels", get("ElementNumberOfChannels", "1"))[0])
    if get("BinaryData", "True").lower() != "true":
        raise DatasetError(f"{p}: BinaryData = {get('BinaryData')}: ASCII pixel data is not supported")
    compressed = _bool(p, "CompressedData", get("CompressedData", "False"))

    data_file = get("ElementDataFile")
    if data_file.upper() == "LOCAL":
        block = raw[data_offset:]
        where = f"{p} (pixel block after the header)"
    elif data_file.upper() in ("LIST",) or "%" in data_file:
        raise DatasetError(f"{p}: ElementDataFile = {data_file}: multi-file pixel data is not supported")
    else:
        block, where = _read_detached(p, data_file)
    expected = width * height * n_frames * channels * dtype.itemsize
    if expected == 0:
        pixels = b""
    elif compressed:
        csize = get("CompressedDataSize")
        if csize is not None:
            csize = int(_ints(p, "CompressedDataSize", csize)[0])
            if csize > len(block):
                raise DatasetError(
                    f"{where}: truncated: CompressedDataSize = {csize} bytes but only "
                    f"{len(block)} follow the header"
                )
            block = block[:csize]
        pixels = _inflate(where, block, expected, zlib.MAX_WBITS | 32,  # zlib or gzip header
                          f"DimSize {width} x {height} x {n_frames} ({etype}, {channels} channel(s))")
    else:
        pixels = _raw_block(where, block, expected, f"DimSize {width} x {height} x {n_frames} ({etype}, {channels} channel(s))")
    return _Meta(header, frames, width, height, n_frames, channels, dtype, pixels)


def _read_detached(header_path: Path, data_file: str) -> tuple[bytes, str]:
    """The bytes of a pixel file named in a header (relative to it), and its path for messages."""
    ext = header_path.parent / data_file
    try:
        return ext.read_bytes(), str(ext)
    except OSError as exc:
        raise DatasetError(f"{header_path}: cannot read the detached pixel data file {data_file!r} ({exc})") from exc


def _raw_block(where: str, block: bytes, expected: int, what: str) -> bytes:
    """An uncompressed pixel block of exactly ``expected`` bytes, or a DatasetError saying
    whether it is truncated or too long for ``what`` (the header's size fields)."""
    if len(block) < expected:
        raise DatasetError(f"{where}: truncated pixel data: {what} needs {expected} bytes, the file has {len(block)}")
    if len(block) > expected:
        raise DatasetError(f"{where}: {len(block)} bytes of pixel data but {what} needs {expected}: size mismatch")
    return block


def _parse_nrrd(p: Path, raw: bytes) -> _Meta:
    lines, data_offset = _split_header_lines(p, raw, lambda t: t.strip() == "")
    magic = lines[0][1].strip()
    if not re.fullmatch(r"NRRD000\d", magic):
        raise DatasetError(f"{p}: bad NRRD magic line {magic!r}")
    header: dict[str, str] = {}
    frames: dict[int, dict[str, str]] = {}
    for n, text in lines[1:]:
        if not text.strip() or text.lstrip().startswith("#"):
            continue
        if ":=" in text:
            key, value = (s.strip() for s in text.split(":=", 1))
        elif ": " in text or text.rstrip().endswith(":"):
            key, value = (s.strip() for s in text.split(":", 1))
            key = key.lower()  # NRRD field names are case-insensitive
        else:
            raise DatasetError(f"{p}: NRRD header line {n} is neither 'field: value' nor 'key:=value': {text[:80]!r}")
        _store_field(p, header, frames, key, value)

    def get(name, default=None):
        return header.get(name, default)

    sizes = _ints(p, "sizes", get("sizes"))
    kinds = (get("kinds") or "").split()
    if kinds and len(kinds) != len(sizes):
        raise DatasetError(f"{p}: 'kinds' has {len(kinds)} entries but 'sizes' has {len(sizes)}")
    channels = 1
    if kinds:
        spatial = [s for s, k in zip(sizes, kinds) if k.lower() == "domain"]
        listed = [s for s, k in zip(sizes, kinds) if k.lower() in ("list", "time")]
        vec = [s for s, k in zip(sizes, kinds) if k.lower() not in ("domain", "list", "time")]
        if vec:
            if sizes[0] != vec[0] or len(vec) > 1:
                raise DatasetError(f"{p}: unsupported 'kinds: {get('kinds')}' (one leading vector axis at most)")
            channels = vec[0]
        dims = spatial + (listed[:1] if listed else [1])
        if len(listed) > 1:
            raise DatasetError(f"{p}: more than one list/time axis in 'kinds: {get('kinds')}'")
    else:
        dims = list(sizes)
    width, height, n_frames = _frame_dims(p, "sizes", dims)
    tname = (get("type") or "").strip().lower()
    if tname not in _NRRD_TYPES:
        raise DatasetError(
            f"{p}: unsupported NRRD type {get('type')!r} (supported: unsigned char; unsigned "
            f"short is converted to 8 bits)"
        )
    dtype = np.dtype(_NRRD_TYPES[tname])
    endian = (get("endian") or "little").lower()
    dtype = dtype.newbyteorder(">" if endian == "big" else "<")
    encoding = (get("encoding") or "").lower()
    if encoding not in ("raw", "gzip", "gz"):
        raise DatasetError(f"{p}: unsupported NRRD encoding {get('encoding')!r} (supported: raw, gzip)")
    data_file = get("data file") or get("datafile")
    if data_file:
        block, where = _read_detached(p, data_file)
    else:
        block = raw[data_offset:]
        where = f"{p} (pixel block after the header)"
    expected = width * height * n_frames * channels * dtype.itemsize
    if expected == 0:
        pixels = b""
    elif encoding == "raw":
        pixels = _raw_block(where, block, expected, f"sizes {get('sizes')} ({tname})")
    else:
        pixels = _inflate(where, block, expected, zlib.MAX_WBITS | 32, f"sizes {get('sizes')} ({tname})")
    header.setdefault("UltrasoundImageOrientation", header.get("ultrasound image orientation", "MF"))
    return _Meta(header, frames, width, height, n_frames, channels, dtype, pixels)


def _inflate(where: str, block: bytes, expected: int, wbits: int, dims: str) -> bytes:
    d = zlib.decompressobj(wbits)
    try:
        out = d.decompress(block, expected + 1)
    except zlib.error as exc:
        raise DatasetError(f"{where}: compressed pixel data is corrupt ({exc})") from exc
    if len(out) > expected:
        raise DatasetError(
            f"{where}: decompressed pixel data is larger than {dims} ({expected} bytes): "
            f"size mismatch"
        )
    if not d.eof:
        raise DatasetError(
            f"{where}: truncated compressed pixel data: the stream ends after {len(out)} of "
            f"the {expected} bytes of {dims}"
        )
    if len(out) != expected:
        raise DatasetError(
            f"{where}: decompressed pixel data has {len(out)} bytes but {dims} needs "
            f"{expected}: size mismatch"
        )
    return out


def _store_field(p, header, frames, key, value):
    m = _FRAME_FIELD.match(key)
    if m:
        frames.setdefault(int(m.group(1)), {})[m.group(2)] = value
    else:
        header[key] = value


def _ints(p: Path, name: str, text) -> list[int]:
    if text is None:
        raise DatasetError(f"{p}: header has no {name}")
    try:
        vals = [int(s) for s in text.split()]
    except ValueError:
        raise DatasetError(f"{p}: {name} = {text!r} is not a list of integers") from None
    if not vals or any(v < 0 for v in vals):
        raise DatasetError(f"{p}: {name} = {text!r}: expected non-negative integers")
    return vals


def _bool(p: Path, name: str, text: str) -> bool:
    t = text.strip().lower()
    if t in ("true", "1", "yes"):
        return True
    if t in ("false", "0", "no"):
        return False
    raise DatasetError(f"{p}: {name} = {text!r}: expected True or False")


def _frame_dims(p: Path, name: str, dims: list[int]) -> tuple[int, int, int]:
    if len(dims) == 2:
        return dims[0], dims[1], 1
    if len(dims) == 3:
        return dims[0], dims[1], dims[2]
    if len(dims) == 4 and dims[2] == 1:
        return dims[0], dims[1], dims[3]
    raise DatasetError(
        f"{p}: {name} = {' '.join(map(str, dims))}: expected 2D frames (W H F, or W H 1 F)"
    )


def _assemble(p: Path, m: _Meta) -> PlusSequence:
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
    names = sorted(
        {f[: -len("Transform")] for fr in frame_fields for f in fr if f.endswith("Transform")}
    )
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


def _decode_pixels(p: Path, m: _Meta) -> np.ndarray:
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
