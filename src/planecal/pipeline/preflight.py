"""What a dry run can check of a dataset beyond :func:`planecal.dataset.load`, before any job.

:func:`planecal.dataset.load` validates ``dataset.yaml`` and that every file it names exists;
what it does not open are the PLUS sequence files. :func:`check_plus_sources` reads their
headers (never their pixels, see :func:`planecal.io.plus_header.read_header`) and checks what a
job would otherwise find out with a traceback: the header parses, the pixel block the header
announces is all there (:func:`pixel_block_problem`: from the header and the file's size, a
file cut short is refused), the listed frame indices exist, and the probe's pose
(``plus.transform``) is one of the file's transforms or composes from them
(:func:`planecal.io.plus_transforms.transform_factors`). :func:`temporal_problem` does the same
for an entry of the configuration's ``temporal`` list.
"""

from __future__ import annotations

import zlib
from pathlib import Path

from planecal.errors import DatasetError
from planecal.io.plus_header import read_header, transform_names
from planecal.io.plus_transforms import DEFAULT_TRANSFORM, missing_transform_message, transform_factors

__all__ = ["check_plus_sources", "pixel_block_problem", "temporal_problem", "transform_problem"]

SUFFIX = "Transform"


def _field(header: dict, name: str, default=None):
    """A header field, its name matched case-insensitively (MetaImage keys, NRRD's lower case)."""
    for k, v in header.items():
        if k.lower() == name.lower():
            return v
    return default


def pixel_block_problem(path, h) -> str:
    """Why the pixel block a PLUS file's header announces is not all there, or ``""``.

    From the header (:func:`~planecal.io.plus_header.read_header`: sizes, element type,
    compression) and the size of the file (or of its detached data file) alone, no pixel
    decoded: an uncompressed block shorter or longer than ``width x height x frames x
    channels x bytes``, a compressed block shorter than its ``CompressedDataSize``; a gzip
    block without that field is inflated (the pixels discarded) only when its trailer's length
    (the last 4 bytes) is not the header's. What only decoding sees (a corrupt stream of the
    right length) is left to the job.
    """
    p = Path(path)
    with open(p, "rb") as fh:
        nrrd = fh.read(4) == b"NRRD"
    fields = h.header
    detached = _field(fields, "data file", _field(fields, "datafile")) if nrrd else _field(fields, "ElementDataFile", "LOCAL")
    if detached is None or str(detached).upper() == "LOCAL":
        data, start = p, int(h.data_offset or 0)
    else:
        data, start = p.parent / str(detached), 0
        if not data.is_file():
            return f"{p}: the detached pixel data file {detached!r} is missing"
    available = data.stat().st_size - start
    expected = h.width * h.height * h.n_frames * h.channels * h.dtype.itemsize
    if expected == 0:
        return ""
    dims = f"{h.width} x {h.height} x {h.n_frames} frames"
    if nrrd:
        compressed = str(_field(fields, "encoding", "raw")).lower() in ("gzip", "gz")
        csize = None
    else:
        compressed = str(_field(fields, "CompressedData", "False")).strip().lower() in ("true", "1", "yes")
        csize = _field(fields, "CompressedDataSize")
    if not compressed:
        if available != expected:
            what = "truncated" if available < expected else "size mismatch"
            return (f"{data}: {what}: the header's {dims} need {expected} bytes of pixel data, "
                    f"the file has {available}" + (" after the header" if data == p else ""))
        return ""
    if csize is not None:
        try:
            csize = int(str(csize).split()[0])
        except ValueError:
            return ""  # the decoder names a malformed field
        if available < csize:
            return (f"{data}: truncated: CompressedDataSize = {csize} bytes but only {available} follow the header "
                    f"(the file was cut short: {dims})")
        return ""
    with open(data, "rb") as fh:
        fh.seek(start)
        magic = fh.read(2)
        if magic != b"\x1f\x8b" or available < 18:
            return ""
        fh.seek(-4, 2)
        if int.from_bytes(fh.read(4), "little") == expected % (1 << 32):
            return ""
        # the trailer disagrees (cut short, or bytes after the stream): inflate to be sure, discarding the pixels
        fh.seek(start)
        d, n = zlib.decompressobj(zlib.MAX_WBITS | 32), 0
        try:
            while not d.eof and (chunk := fh.read(1 << 20)):
                n += len(d.decompress(chunk))
        except zlib.error as exc:
            return f"{data}: the gzip pixel data are corrupt ({exc})"
    if not d.eof or n != expected:
        return f"{data}: truncated: the gzip pixel data end after {n} of the {expected} bytes the header's {dims} need"
    return ""


def transform_problem(name: str | None, available, file_name: str) -> str:
    """Why the pose ``name`` cannot be had from a file's transforms ``available``, or ``""``.

    The message names the file and the transforms it has, and what a name looks like; a
    name given with PLUS's field suffix (``ProbeToReferenceTransform``) is told to drop it.
    """
    if transform_factors(available, name) is not None:
        return ""
    name = name or DEFAULT_TRANSFORM
    hint = ("; drop the 'Transform' suffix" if name.endswith(SUFFIX) and transform_factors(available, name[: -len(SUFFIX)])
            else "; expected <From>To<To> without the 'Transform' suffix, e.g. ProbeToReference, or a pose composed "
                 "through a common frame (ProbeToTracker and ReferenceToTracker give ProbeToReference)")
    return f"{file_name}: {missing_transform_message(name, available)}{hint}"


def check_plus_sources(ds) -> None:
    """Check every PLUS source of a loaded dataset from its files' headers.

    Parameters
    ----------
    ds : planecal.dataset.Dataset

    Raises
    ------
    DatasetError
        Naming the dataset file and the field (``sequences.<name>.plus.transform``,
        ``.frames``, ``.file``, ``.tracker``, ``.lag_document``) and what was expected: a header
        that does not parse, a frame index beyond the file's frames, a pose the file neither has
        nor composes (listing the transforms it has), a lag document with a missing or malformed field.
    """
    for key, seq in ds.sequences.items():
        src = seq.plus
        if src is None:
            continue
        fp = f"sequences.{key}.plus"
        headers = {}
        for field, path in (("file", src.file), ("tracker", src.tracker)):
            if path is None:
                continue
            try:
                headers[field] = read_header(path)
            except DatasetError as exc:
                raise DatasetError(f"{ds.file}: {fp}.{field}: {exc}") from None
            why = pixel_block_problem(path, headers[field])
            if why:
                raise DatasetError(f"{ds.file}: {fp}.{field}: {why}")
        n = headers["file"].n_frames
        if src.frames != "all":
            bad = [i for i in src.frames if not 0 <= int(i) < n]
            if bad:
                raise DatasetError(f"{ds.file}: {fp}.frames: frame index {bad[0]} is out of range: "
                                   f"{Path(src.file).name} has {n} frame(s), indices 0 to {n - 1}")
        field = "tracker" if src.tracker is not None else "file"
        why = transform_problem(src.transform, transform_names(headers[field].frames), Path(src.tracker or src.file).name)
        if why:
            raise DatasetError(f"{ds.file}: {fp}.transform: {why}")
        if src.lag_document is not None:
            from planecal.measurements.moving_frames import read_lag_document

            try:
                read_lag_document(src.lag_document)
            except DatasetError as exc:
                raise DatasetError(f"{ds.file}: {fp}.lag_document: {exc}") from None


def temporal_problem(entry, where: str, root=".") -> str:
    """Why an entry of the configuration's ``temporal`` list cannot run, or ``""``.

    Parameters
    ----------
    entry : planecal.pipeline.datasets.TemporalOptions
    where : str
        How to name the entry (e.g. ``"config/config.yaml: temporal[0]"``).
    root : path-like
        The working directory the paths are relative to.

    Returns
    -------
    str
        One line naming the entry, the field and what was expected; "" when the files exist,
        their headers parse and the tracker file has (or composes) the transform.
    """
    root = Path(root)
    headers = {}
    for field in ("video", "tracker"):
        rel = getattr(entry, field)
        path = Path(rel) if Path(rel).is_absolute() else root / rel
        if not path.is_file():
            return f"{where}.{field}: file not found: {rel!r}"
        try:
            headers[field] = read_header(path)
        except DatasetError as exc:
            return f"{where}.{field}: {exc}"
        why = pixel_block_problem(path, headers[field])
        if why:
            return f"{where}.{field}: {why}"
    why = transform_problem(entry.transform, transform_names(headers["tracker"].frames), Path(entry.tracker).name)
    return f"{where}.transform: {why}" if why else ""
