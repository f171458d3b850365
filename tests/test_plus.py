"""PLUS sequence files: the real test recording, round trips, orientation, corrupt input."""

from __future__ import annotations

import re
import zlib
from pathlib import Path

import numpy as np
import pytest

from planecal import DatasetError
from planecal.io.plus import read_sequence, write_sequence

REAL = Path(__file__).resolve().parents[1] / "data" / "plus-single-wall" / "SingleWallCalibrationTest.mha"


def _header_and_data(path: Path):
    """Independent parse of a MetaImage header: (dict of raw fields, bytes after the header)."""
    raw = path.read_bytes()
    m = re.search(rb"^ElementDataFile = LOCAL\r?\n", raw, flags=re.M)
    assert m is not None
    fields = {}
    for line in raw[: m.start()].decode("ascii").splitlines():
        k, v = line.split("=", 1)
        fields[k.strip()] = v.strip()
    return fields, raw[m.end() :]


def _random_rigid(rng, n):
    T = np.tile(np.eye(4), (n, 1, 1))
    for k in range(n):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        if np.linalg.det(q) < 0:
            q[:, 0] = -q[:, 0]
        T[k, :3, :3] = q
        T[k, :3, 3] = rng.uniform(-500, 500, 3)
    return T


# ---------------------------------------------------------------------------- real file


def test_real_file_shape_pixels_and_header():
    seq = read_sequence(REAL)
    fields, data = _header_and_data(REAL)
    W, H, F = (int(x) for x in fields["DimSize"].split())
    assert (W, H, F) == (488, 356, 100)
    assert seq.images.shape == (F, H, W) and seq.images.dtype == np.uint8
    assert seq.n_frames == F
    # pixels: inflate the block ourselves
    block = data[: int(fields["CompressedDataSize"])]
    ref = np.frombuffer(zlib.decompress(block), np.uint8).reshape(F, H, W)
    np.testing.assert_array_equal(seq.images, ref)
    assert seq.header["UltrasoundImageOrientation"] == "MF"
    assert seq.orientation_in_file == "MF"
    assert set(seq.transforms) == {"ProbeToReference"}


@pytest.mark.parametrize("k", [0, 1, 37, 99])
def test_real_file_transforms_match_header_text(k):
    seq = read_sequence(REAL)
    fields, _ = _header_and_data(REAL)
    text = fields[f"Seq_Frame{k:04d}_ProbeToReferenceTransform"]
    expected = np.array([float(x) for x in text.split()]).reshape(4, 4)
    np.testing.assert_array_equal(seq.transforms["ProbeToReference"][k], expected)
    assert seq.timestamps[k] == float(fields[f"Seq_Frame{k:04d}_Timestamp"])


def test_real_file_transforms_are_rigid_and_valid():
    seq = read_sequence(REAL)
    T = seq.transforms["ProbeToReference"]
    R = T[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-5)
    np.testing.assert_array_equal(T[:, 3], np.broadcast_to([0, 0, 0, 1], (len(T), 4)))
    assert seq.valid["ProbeToReference"].all()
    assert seq.image_valid.all()
    assert seq.dropped("ProbeToReference") == []
    assert np.all(np.diff(seq.timestamps) > 0)


def test_invalid_status_in_real_file_is_dropped_with_reason(tmp_path):
    raw = REAL.read_bytes()
    raw = raw.replace(b"Seq_Frame0005_ProbeToReferenceTransformStatus = OK",
                      b"Seq_Frame0005_ProbeToReferenceTransformStatus = INVALID", 1)
    raw = raw.replace(b"Seq_Frame0042_ProbeToReferenceTransformStatus = OK",
                      b"Seq_Frame0042_ProbeToReferenceTransformStatus = OUT_OF_VIEW", 1)
    p = tmp_path / "edited.mha"
    p.write_bytes(raw)
    seq = read_sequence(p)
    v = seq.valid["ProbeToReference"]
    assert not v[5] and not v[42] and v.sum() == 98
    assert seq.dropped("ProbeToReference") == [(5, "status INVALID"), (42, "status OUT_OF_VIEW")]
    with pytest.raises(KeyError):
        seq.dropped("StylusToReference")


# ---------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("name", ["seq.mha", "seq.igs.mha", "seq.nrrd", "seq.seq.nrrd"])
@pytest.mark.parametrize("compress", [True, False])
def test_round_trip(tmp_path, name, compress):
    rng = np.random.default_rng(3)
    F, H, W = 5, 23, 31  # odd sizes on purpose
    images = rng.integers(0, 256, size=(F, H, W), dtype=np.uint8)
    probe = _random_rigid(rng, F)
    stylus = _random_rigid(rng, F)
    valid = {"ProbeToReference": np.array([1, 1, 0, 1, 1], bool)}
    ts = np.array([0.0, 0.1, 0.25, 0.3, 1.5])
    p = write_sequence(tmp_path / name, images, {"ProbeToReference": probe, "StylusToReference": stylus},
                       valid=valid, compress=compress, timestamps=ts,
                       image_valid=np.array([1, 1, 1, 0, 1], bool))
    seq = read_sequence(p)
    np.testing.assert_array_equal(seq.images, images)
    np.testing.assert_array_equal(seq.transforms["ProbeToReference"], probe)  # repr() round-trips floats
    np.testing.assert_array_equal(seq.transforms["StylusToReference"], stylus)
    np.testing.assert_array_equal(seq.valid["ProbeToReference"], valid["ProbeToReference"])
    assert seq.valid["StylusToReference"].all()
    assert seq.dropped("ProbeToReference") == [(2, "status INVALID")]
    np.testing.assert_array_equal(seq.timestamps, ts)
    np.testing.assert_array_equal(seq.image_valid, [1, 1, 1, 0, 1])
    if name.endswith("nrrd"):
        assert p.read_bytes().startswith(b"NRRD0004")
    else:
        assert b"ElementDataFile = LOCAL" in p.read_bytes()


def test_missing_and_nonfinite_transforms(tmp_path):
    rng = np.random.default_rng(1)
    images = rng.integers(0, 256, size=(4, 6, 7), dtype=np.uint8)
    T = _random_rigid(rng, 4)
    T[3, 0, 0] = np.nan
    p = write_sequence(tmp_path / "a.mha", images, {"ProbeToReference": T}, compress=False)
    text = p.read_bytes()
    # drop frame 1's transform (and status) entirely
    text = re.sub(rb"Seq_Frame0001_ProbeToReferenceTransform(Status)? = [^\n]*\n", b"", text)
    p.write_bytes(text)
    seq = read_sequence(p)
    assert np.isnan(seq.transforms["ProbeToReference"][1]).all()
    np.testing.assert_array_equal(seq.valid["ProbeToReference"], [True, False, True, False])
    assert seq.dropped("ProbeToReference") == [(1, "missing"), (3, "non-finite values")]


def test_sixteen_bit_pixels_are_converted(tmp_path):
    img16 = (np.arange(2 * 3 * 4, dtype=np.uint16).reshape(2, 3, 4) * 2731).astype(np.uint16)
    header = (
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
        "CompressedData = False\nDimSize = 4 3 2\nElementType = MET_USHORT\n"
        "UltrasoundImageOrientation = MF\nElementDataFile = LOCAL\n"
    )
    p = tmp_path / "u16.mha"
    p.write_bytes(header.encode() + img16.astype("<u2").tobytes())
    seq = read_sequence(p)
    np.testing.assert_array_equal(seq.images, (img16 >> 8).astype(np.uint8))


@pytest.mark.parametrize(
    "orient, convert",
    [
        ("MF", lambda a: a),
        ("MN", lambda a: a[:, ::-1, :]),
        ("UF", lambda a: a[:, :, ::-1]),
        ("UN", lambda a: a[:, ::-1, ::-1]),
        ("FM", lambda a: np.swapaxes(a, 1, 2)),
        ("NU", lambda a: np.swapaxes(a, 1, 2)[:, ::-1, ::-1]),
    ],
)
def test_orientation_is_converted_to_mf(tmp_path, orient, convert):
    rng = np.random.default_rng(0)
    stored = rng.integers(0, 256, size=(2, 5, 8), dtype=np.uint8)
    p = write_sequence(tmp_path / "o.mha", stored, compress=False)
    p.write_bytes(p.read_bytes().replace(b"UltrasoundImageOrientation = MF",
                                         f"UltrasoundImageOrientation = {orient}".encode()))
    seq = read_sequence(p)
    np.testing.assert_array_equal(seq.images, convert(stored))
    assert seq.orientation_in_file == orient
    # one more physical check: in MN the first stored row is the deepest one
    if orient == "MN":
        np.testing.assert_array_equal(seq.images[:, -1, :], stored[:, 0, :])


def test_nrrd_plus_style_header(tmp_path):
    """A header as PLUS's vtkPlusNrrdSequenceIO writes it (lower-case orientation field)."""
    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, size=(3, 4, 5), dtype=np.uint8)
    T = _random_rigid(rng, 3)
    lines = [
        "NRRD0004", "# Complete NRRD file format specification at:", "type: unsigned char",
        "dimension: 3", "space dimension: 2", "sizes: 5 4 3", "kinds: domain domain list",
        "endian: little", "encoding: gz", "ultrasound image orientation:=MN",
        "ultrasound image type:=BRIGHTNESS",
    ]
    for k in range(3):
        lines.append(f"Seq_Frame{k:04d}_ProbeToTrackerTransform:=" + " ".join(repr(float(x)) for x in T[k].ravel()))
        lines.append(f"Seq_Frame{k:04d}_ProbeToTrackerTransformStatus:=OK")
        lines.append(f"Seq_Frame{k:04d}_Timestamp:={k * 0.5}")
    import gzip

    p = tmp_path / "plus.seq.nrrd"
    p.write_bytes(("\n".join(lines) + "\n\n").encode() + gzip.compress(img.tobytes()))
    seq = read_sequence(p)
    np.testing.assert_array_equal(seq.images, img[:, ::-1, :])
    np.testing.assert_array_equal(seq.transforms["ProbeToTracker"], T)
    np.testing.assert_array_equal(seq.timestamps, [0.0, 0.5, 1.0])


# ---------------------------------------------------------------------------- corrupt input


def _good(tmp_path, name="g.mha", compress=True):
    rng = np.random.default_rng(5)
    images = rng.integers(0, 256, size=(3, 10, 12), dtype=np.uint8)
    return write_sequence(tmp_path / name, images, {"ProbeToReference": _random_rigid(rng, 3)}, compress=compress)


def _expect(p, *words):
    with pytest.raises(DatasetError) as e:
        read_sequence(p)
    msg = str(e.value)
    assert str(p) in msg or p.name in msg
    for w in words:
        assert w.lower() in msg.lower(), msg
    return msg


@pytest.mark.parametrize("name, compress", [("t.mha", True), ("t.mha", False), ("t.nrrd", True), ("t.nrrd", False)])
def test_truncated_pixel_data(tmp_path, name, compress):
    p = _good(tmp_path, name, compress)
    raw = p.read_bytes()
    p.write_bytes(raw[:-50])
    _expect(p, "truncated")


def test_truncated_header(tmp_path):
    p = _good(tmp_path)
    raw = p.read_bytes()
    p.write_bytes(raw[: raw.index(b"ElementDataFile")])
    _expect(p, "header")


def test_dimsize_mismatch(tmp_path):
    p = _good(tmp_path, compress=True)
    p.write_bytes(p.read_bytes().replace(b"DimSize = 12 10 3", b"DimSize = 12 10 2"))
    _expect(p, "DimSize 12 x 10 x 2", "mismatch")
    p = _good(tmp_path, compress=False)
    raw = p.read_bytes().replace(b"DimSize = 12 10 3", b"DimSize = 12 11 3")
    p.write_bytes(raw)
    _expect(p, "truncated")
    p = _good(tmp_path, compress=False)
    p.write_bytes(p.read_bytes() + b"\0" * 7)
    _expect(p, "mismatch")


def test_corrupt_compressed_block(tmp_path):
    p = _good(tmp_path)
    raw = bytearray(p.read_bytes())
    start = raw.index(b"ElementDataFile = LOCAL\n") + len(b"ElementDataFile = LOCAL\n")
    raw[start + 10 : start + 40] = b"\xff" * 30
    p.write_bytes(bytes(raw))
    _expect(p, "compressed")


@pytest.mark.parametrize("offset", [1000, 19000, 64000])
def test_corrupt_bytes_in_a_real_recording_are_called_corrupt_not_a_size_mismatch(tmp_path, offset):
    """400 bytes flipped inside the real single-wall recording's compressed block (the file's
    length kept): the garbled stream decodes as more data than DimSize before zlib's checksum
    fails; it is corrupt data, not a header whose sizes are wrong."""
    raw = bytearray(REAL.read_bytes())
    start = raw.index(b"ElementDataFile = LOCAL") + len(b"ElementDataFile = LOCAL") + 1
    raw[start + offset: start + offset + 400] = bytes(x ^ 0x5A for x in raw[start + offset: start + offset + 400])
    p = tmp_path / "corrupt.mha"
    p.write_bytes(bytes(raw))
    with pytest.raises(DatasetError) as exc:
        read_sequence(p)
    msg = str(exc.value)
    assert "compressed pixel data is corrupt" in msg and "incorrect data check" in msg and "mismatch" not in msg, msg
    with pytest.raises(zlib.error, match="incorrect data check"):  # zlib's own reading of the block
        zlib.decompress(bytes(raw[start:]))


def test_unknown_element_type(tmp_path):
    p = _good(tmp_path, compress=False)
    p.write_bytes(p.read_bytes().replace(b"ElementType = MET_UCHAR", b"ElementType = MET_FLOAT"))
    _expect(p, "ElementType", "MET_FLOAT")


@pytest.mark.parametrize("bad, words", [(b"1.0 abc", ("frame 1", "not a list of numbers")),
                                        (b"1 2 3", ("frame 1", "16"))])
def test_malformed_transform(tmp_path, bad, words):
    p = _good(tmp_path)
    raw = re.sub(rb"(Seq_Frame0001_ProbeToReferenceTransform = )[^\n]*", rb"\g<1>" + bad, p.read_bytes())
    p.write_bytes(raw)
    _expect(p, *words)


def test_not_a_sequence_file(tmp_path):
    p = tmp_path / "noise.mha"
    p.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    _expect(p)
    e = tmp_path / "empty.mha"
    e.write_bytes(b"")
    _expect(e, "empty")
    _expect(tmp_path / "missing.mha", "not found")
    t = tmp_path / "text.mha"
    t.write_bytes(b"hello world\nthis is not a header\n")
    _expect(t)
