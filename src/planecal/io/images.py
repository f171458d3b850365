"""Reading dataset images with errors that name the file and say what was expected."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planecal.errors import DatasetError


def read_image(path, *, expected_size: tuple[int, int] | None = None, what: str = "image") -> np.ndarray:
    """Read an image file as 8-bit greyscale.

    Parameters
    ----------
    path : str or Path
        Image file (any format OpenCV reads: PNG, TIFF, JPEG, BMP, ...).
    expected_size : (width, height), optional
        If given, the image must have exactly this size.
    what : str
        What the image is, for the error message (e.g. ``"ultrasound frame 12"``).

    Returns
    -------
    ndarray, shape (H, W), uint8

    Raises
    ------
    DatasetError
        If the file is missing, unreadable or corrupt, or has the wrong size.
    """
    import cv2

    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"{p}: {what}: file not found")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"{p}: {what}: not a readable image (corrupt or unsupported format)")
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    if img.dtype != np.uint8:
        if img.dtype == np.uint16:
            img = (img >> 8).astype(np.uint8)
        else:
            raise DatasetError(f"{p}: {what}: expected an 8- or 16-bit image, got dtype {img.dtype}")
    if expected_size is not None:
        w, h = expected_size
        if img.shape != (h, w):
            raise DatasetError(
                f"{p}: {what}: expected {w}x{h} px (width x height), got {img.shape[1]}x{img.shape[0]}"
            )
    return img


def image_problem(path, expected_size: tuple[int, int] | None = None) -> str:
    """Why an image file cannot be used, from its header and chunk checksums, or ``""``.

    Much faster than decoding (on the default simulated session about 1 ms per file against
    33 ms for ``cv2.imread``), so the loader can check every image before any job runs: Pillow reads
    the size from the header and ``verify()`` checks the file's structure (PNG chunk CRCs,
    truncation) without decompressing it. A file Pillow does not know is decoded with OpenCV.

    Parameters
    ----------
    path : str or Path
        An existing image file.
    expected_size : (width, height), optional
        The size the image must have.

    Returns
    -------
    str
        Empty if the image looks usable; else what is wrong (unreadable, corrupt, wrong size,
        unsupported bit depth).
    """
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            size, mode = im.size, im.mode
            im.verify()
    except UnidentifiedImageError:
        import cv2

        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            return "not a readable image (corrupt or unsupported format)"
        size, mode = (img.shape[1], img.shape[0]), "L" if img.dtype in (np.uint8, np.uint16) else "F"
    except (OSError, SyntaxError, ValueError) as exc:  # truncated, bad checksum, broken header
        return f"corrupt image ({exc})"
    if mode in ("F", "CMYK", "YCbCr", "LAB", "HSV"):
        return f"expected an 8- or 16-bit grey or colour image, got Pillow mode {mode!r}"
    if expected_size is not None and tuple(size) != tuple(expected_size):
        w, h = expected_size
        return f"expected {w}x{h} px (width x height), got {size[0]}x{size[1]}"
    return ""
