"""The headers of PLUS sequence files: MetaImage (``.mha``) and NRRD, and their pixel blocks.

:func:`parse_metaimage` and :func:`parse_nrrd` turn a file's bytes into a :class:`Header`
(global fields, per-frame fields, the pixel block and its element type);
:mod:`planecal.io.plus` assembles a :class:`~planecal.io.plus.PlusSequence` from it.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planecal.errors import DatasetError

FRAME_FIELD = re.compile(r"^Seq_Frame(\d+)_(.+)$", re.IGNORECASE)


# MetaImage element types -> numpy dtype (little endian base; byte order applied later).
MET_TYPES = {
    "MET_UCHAR": np.uint8,
    "MET_USHORT": np.uint16,
}


NRRD_TYPES = {
    "uchar": np.uint8, "unsigned char": np.uint8, "uint8": np.uint8, "uint8_t": np.uint8,
    "ushort": np.uint16, "unsigned short": np.uint16, "uint16": np.uint16,
    "uint16_t": np.uint16, "unsigned short int": np.uint16,
}


@dataclass
class Header:
    header: dict
    frames: dict  # frame index -> {field: value}
    width: int
    height: int
    n_frames: int
    channels: int
    dtype: np.dtype
    pixels: bytes | None  # decoded (decompressed) pixel bytes
    data_offset: int | None = None  # read_header: bytes up to the end of the header (where a local pixel block starts)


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


def parse_metaimage(p: Path, raw: bytes, pixels: bool = True) -> Header:
    """A MetaImage file's header and (``pixels``) its decoded pixel block; with ``pixels``
    False, ``raw`` may end after the header and :attr:`Header.pixels` is None."""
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
    dims = parse_ints(p, "DimSize", get("DimSize"))
    ndims = int(parse_ints(p, "NDims", get("NDims", str(len(dims))))[0])
    if len(dims) != ndims:
        raise DatasetError(f"{p}: DimSize has {len(dims)} values but NDims = {ndims}")
    width, height, n_frames = frame_dims(p, "DimSize", dims)
    etype = get("ElementType")
    if etype is None:
        raise DatasetError(f"{p}: header has no ElementType")
    if width * height == 0 and etype.upper() == "MET_OTHER":
        # A tracker-only buffer (DimSize = 0 0 N): PLUS writes MET_OTHER, there are no pixels.
        etype = "MET_UCHAR"
    if etype.upper() not in MET_TYPES:
        raise DatasetError(
            f"{p}: unsupported ElementType {etype!r} (supported: MET_UCHAR; MET_USHORT is "
            f"converted to 8 bits)"
        )
    dtype = np.dtype(MET_TYPES[etype.upper()])
    msb = parse_bool(p, "BinaryDataByteOrderMSB", get("BinaryDataByteOrderMSB", get("ElementByteOrderMSB", "False")))
    dtype = dtype.newbyteorder(">" if msb else "<")
    channels = int(parse_ints(p, "ElementNumberOfChannels", get("ElementNumberOfChannels", "1"))[0])
    if get("BinaryData", "True").lower() != "true":
        raise DatasetError(f"{p}: BinaryData = {get('BinaryData')}: ASCII pixel data is not supported")
    compressed = parse_bool(p, "CompressedData", get("CompressedData", "False"))
    if not pixels:
        return Header(header, frames, width, height, n_frames, channels, dtype, None)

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
            csize = int(parse_ints(p, "CompressedDataSize", csize)[0])
            if csize > len(block):
                raise DatasetError(
                    f"{where}: truncated: CompressedDataSize = {csize} bytes but only "
                    f"{len(block)} follow the header"
                )
            block = block[:csize]
        pixels = inflate(where, block, expected, zlib.MAX_WBITS | 32,  # zlib or gzip header
                          f"DimSize {width} x {height} x {n_frames} ({etype}, {channels} channel(s))")
    else:
        pixels = raw_block(where, block, expected, f"DimSize {width} x {height} x {n_frames} ({etype}, {channels} channel(s))")
    return Header(header, frames, width, height, n_frames, channels, dtype, pixels)


def _read_detached(header_path: Path, data_file: str) -> tuple[bytes, str]:
    """The bytes of a pixel file named in a header (relative to it), and its path for messages."""
    ext = header_path.parent / data_file
    try:
        return ext.read_bytes(), str(ext)
    except OSError as exc:
        raise DatasetError(f"{header_path}: cannot read the detached pixel data file {data_file!r} ({exc})") from exc


def raw_block(where: str, block: bytes, expected: int, what: str) -> bytes:
    """An uncompressed pixel block of exactly ``expected`` bytes, or a DatasetError saying
    whether it is truncated or too long for ``what`` (the header's size fields)."""
    if len(block) < expected:
        raise DatasetError(f"{where}: truncated pixel data: {what} needs {expected} bytes, the file has {len(block)}")
    if len(block) > expected:
        raise DatasetError(f"{where}: {len(block)} bytes of pixel data but {what} needs {expected}: size mismatch")
    return block


def parse_nrrd(p: Path, raw: bytes, pixels: bool = True) -> Header:
    """A NRRD file's header and (``pixels``) its decoded pixel block; with ``pixels`` False,
    ``raw`` may end after the header and :attr:`Header.pixels` is None."""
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

    sizes = parse_ints(p, "sizes", get("sizes"))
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
    width, height, n_frames = frame_dims(p, "sizes", dims)
    tname = (get("type") or "").strip().lower()
    if tname not in NRRD_TYPES:
        raise DatasetError(
            f"{p}: unsupported NRRD type {get('type')!r} (supported: unsigned char; unsigned "
            f"short is converted to 8 bits)"
        )
    dtype = np.dtype(NRRD_TYPES[tname])
    endian = (get("endian") or "little").lower()
    dtype = dtype.newbyteorder(">" if endian == "big" else "<")
    encoding = (get("encoding") or "").lower()
    if encoding not in ("raw", "gzip", "gz"):
        raise DatasetError(f"{p}: unsupported NRRD encoding {get('encoding')!r} (supported: raw, gzip)")
    if not pixels:
        header.setdefault("UltrasoundImageOrientation", header.get("ultrasound image orientation", "MF"))
        return Header(header, frames, width, height, n_frames, channels, dtype, None)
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
        pixels = raw_block(where, block, expected, f"sizes {get('sizes')} ({tname})")
    else:
        pixels = inflate(where, block, expected, zlib.MAX_WBITS | 32, f"sizes {get('sizes')} ({tname})")
    header.setdefault("UltrasoundImageOrientation", header.get("ultrasound image orientation", "MF"))
    return Header(header, frames, width, height, n_frames, channels, dtype, pixels)


def inflate(where: str, block: bytes, expected: int, wbits: int, dims: str) -> bytes:
    d = zlib.decompressobj(wbits)
    try:
        out = d.decompress(block, expected + 1)
    except zlib.error as exc:
        raise DatasetError(f"{where}: compressed pixel data is corrupt ({exc})") from exc
    if len(out) > expected:
        broken = _stream_error(d)
        if broken:  # corrupt bytes decode as more data than the stream held: say what it is
            raise DatasetError(f"{where}: compressed pixel data is corrupt ({broken})")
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


def _stream_error(d, chunk: int = 1 << 20, limit: int = 1 << 31) -> str | None:
    """The error zlib finds in the rest of the stream of decompressor ``d`` (read on in
    ``chunk``-byte pieces and discarded, at most ``limit`` bytes), or None for a sound stream."""
    total = 0
    try:
        while not d.eof and d.unconsumed_tail and total < limit:
            total += len(d.decompress(d.unconsumed_tail, chunk))
    except zlib.error as exc:
        return str(exc)
    return None


def _store_field(p, header, frames, key, value):
    m = FRAME_FIELD.match(key)
    if m:
        frames.setdefault(int(m.group(1)), {})[m.group(2)] = value
    else:
        header[key] = value


def parse_ints(p: Path, name: str, text) -> list[int]:
    if text is None:
        raise DatasetError(f"{p}: header has no {name}")
    try:
        vals = [int(s) for s in text.split()]
    except ValueError:
        raise DatasetError(f"{p}: {name} = {text!r} is not a list of integers") from None
    if not vals or any(v < 0 for v in vals):
        raise DatasetError(f"{p}: {name} = {text!r}: expected non-negative integers")
    return vals


def parse_bool(p: Path, name: str, text: str) -> bool:
    t = text.strip().lower()
    if t in ("true", "1", "yes"):
        return True
    if t in ("false", "0", "no"):
        return False
    raise DatasetError(f"{p}: {name} = {text!r}: expected True or False")


def frame_dims(p: Path, name: str, dims: list[int]) -> tuple[int, int, int]:
    if len(dims) == 2:
        return dims[0], dims[1], 1
    if len(dims) == 3:
        return dims[0], dims[1], dims[2]
    if len(dims) == 4 and dims[2] == 1:
        return dims[0], dims[1], dims[3]
    raise DatasetError(
        f"{p}: {name} = {' '.join(map(str, dims))}: expected 2D frames (W H F, or W H 1 F)"
    )


def read_header(path) -> Header:
    """The header of a PLUS sequence file (MetaImage or NRRD), without reading its pixels.

    Only the bytes up to the header's last line are read (the ``ElementDataFile`` line of a
    MetaImage, the blank line of a NRRD), so this is cheap on a large recording: a check of
    the file's per-frame fields (its transforms, its frame count) before any pixel is decoded.

    Returns
    -------
    Header
        With ``pixels`` None.

    Raises
    ------
    DatasetError
        The file is missing, unreadable or its header is malformed (as :func:`parse_metaimage`
        and :func:`parse_nrrd` say).
    """
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"{p}: PLUS sequence file not found")
    chunks = []
    try:
        with open(p, "rb") as fh:
            first = fh.readline()
            nrrd = first.startswith(b"NRRD")
            line = first
            while line:
                chunks.append(line)
                text = line.rstrip(b"\r\n")
                if (nrrd and len(chunks) > 1 and not text.strip()) or (
                        not nrrd and text.split(b"=", 1)[0].strip().lower() == b"elementdatafile"):
                    break
                line = fh.readline()
    except OSError as exc:
        raise DatasetError(f"{p}: cannot read the PLUS sequence file ({exc})") from exc
    raw = b"".join(chunks)
    if not raw:
        raise DatasetError(f"{p}: empty file, not a PLUS sequence file")
    h = parse_nrrd(p, raw, pixels=False) if nrrd else parse_metaimage(p, raw, pixels=False)
    h.data_offset = len(raw)
    return h


def transform_names(frames: dict) -> list[str]:
    """The per-frame transforms of a header's frame fields (``<From>To<To>``, without the
    ``Transform`` suffix), sorted."""
    return sorted({f[: -len("Transform")] for fr in frames.values() for f in fr if f.endswith("Transform")})
