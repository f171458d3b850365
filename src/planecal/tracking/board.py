"""Checkerboard corner detection with the canonical corner order of docs/dataset_format.md.

The marker frame of a board has its origin at the first inner corner, x along the first row
of inner corners, y along the first column, z = x cross y, and the outer square diagonally
beside the origin is black. OpenCV returns the ``rows x columns`` grid in one of four orders
(as printed, reversed, or mirrored either way); :func:`canonical_order` picks the printed one
from two observations that need no pose: the board is seen from its front, so the grid's
x -> y turn is clockwise in the image (z points away from the camera, as in OpenCV's own
convention), and the interior squares have the colours of the printed pattern (with one corner
count even and the other odd, a 180-degree turn swaps every interior square's colour).
"""

from __future__ import annotations

import numpy as np

__all__ = ["detect_board", "find_board", "canonical_order", "refine_corners"]

# Relative contrast (white minus black interior squares, over their pooled spread) below
# which the square colours do not decide the orientation.
_MIN_COLOUR_SEPARATION = 2.0


def _gray_u8(image) -> np.ndarray:
    import cv2

    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    if img.ndim != 2:
        raise ValueError(f"expected a (H, W) or (H, W, 3) image, got shape {img.shape}")
    if img.dtype == np.uint8:
        return img
    if img.dtype == np.uint16:
        return (img >> 8).astype(np.uint8)
    f = img.astype(float)
    lo, hi = np.nanmin(f), np.nanmax(f)
    return np.zeros(f.shape, np.uint8) if hi <= lo else ((f - lo) * (255.0 / (hi - lo))).astype(np.uint8)


def _check_board(board) -> tuple[int, int]:
    rows, cols = int(board.rows), int(board.columns)
    if rows < 2 or cols < 2:
        raise ValueError(f"board {rows}x{cols}: need at least 2 x 2 inner corners")
    if rows % 2 == cols % 2:
        raise ValueError(
            f"board {rows}x{cols}: one inner-corner count must be even and the other odd, "
            "otherwise the corner order is ambiguous"
        )
    return rows, cols


def _signed_area(grid: np.ndarray) -> float:
    """Shoelace area of the outer corner quadrilateral, origin -> row end -> last -> column end.

    Positive when x -> y turns clockwise on screen (u right, v down).
    """
    q = np.array([grid[0, 0], grid[0, -1], grid[-1, -1], grid[-1, 0]])
    return 0.5 * float(np.sum(q[:, 0] * np.roll(q[:, 1], -1) - np.roll(q[:, 0], -1) * q[:, 1]))


def _square_intensities(image: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Mean grey level inside each interior square, shape (rows-1, columns-1).

    Each square is sampled at its centre and half-way from the centre to its four corners,
    bilinearly, which keeps the samples well inside the square under any perspective.
    """
    from scipy.ndimage import map_coordinates

    c00, c01 = grid[:-1, :-1], grid[:-1, 1:]
    c10, c11 = grid[1:, :-1], grid[1:, 1:]
    centre = 0.25 * (c00 + c01 + c10 + c11)
    pts = [centre] + [centre + 0.5 * (c - centre) for c in (c00, c01, c10, c11)]
    pts = np.stack(pts, axis=0)  # (5, R-1, C-1, 2) as (u, v)
    vals = map_coordinates(image.astype(float), [pts[..., 1].ravel(), pts[..., 0].ravel()], order=1, mode="nearest")
    return vals.reshape(pts.shape[:-1]).mean(axis=0)


def canonical_order(image, corners, board) -> tuple[np.ndarray | None, str]:
    """Reorder detected corners into the board's canonical (printed) order.

    Parameters
    ----------
    image : ndarray, shape (H, W)
        The grey image the corners were found in.
    corners : ndarray, shape (rows*columns, 2)
        Corners (u, v) in OpenCV's order for ``patternSize = (columns, rows)``.
    board : Board
        ``rows``, ``columns`` inner corners (one even, one odd).

    Returns
    -------
    corners : ndarray, shape (rows*columns, 2), or None
        Row-major over (row i, column j), corner (i, j) at object point ``(j*s, i*s, 0)``;
        None if the square colours do not decide the orientation.
    reason : str
        Empty on success, else why the order could not be fixed.
    """
    rows, cols = _check_board(board)
    grid = np.asarray(corners, dtype=float).reshape(rows, cols, 2)
    area = _signed_area(grid)
    if area == 0.0:
        return None, "degenerate corner grid (zero area)"
    if area < 0:  # mirrored: the board would be seen from behind
        grid = grid[:, ::-1]
    vals = _square_intensities(_gray_u8(image), grid)
    i, j = np.mgrid[0 : rows - 1, 0 : cols - 1]
    black = (i + j) % 2 == 0  # the square (+x, +y) of the origin is black, like the outer one
    b, w = vals[black], vals[~black]
    spread = np.sqrt(0.5 * (b.var() + w.var())) + 1.0  # +1 grey level: quantisation floor
    separation = (w.mean() - b.mean()) / spread
    if abs(separation) < _MIN_COLOUR_SEPARATION:
        return None, f"square colours do not decide the board's orientation (separation {separation:+.2f})"
    if separation < 0:
        grid = grid[::-1, ::-1]
    return grid.reshape(-1, 2).copy(), ""


#: Shorter image side (px) from which :func:`find_board` searches a half-size image first.
COARSE_MIN_SIDE_PX = 720


def find_board(image, board, *, exhaustive: bool = True, refine: bool = True) -> tuple[np.ndarray | None, str]:
    """Find a checkerboard's inner corners, with the reason when it is not found.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        Camera image (uint8, uint16 or float; colour is converted to grey).
    board : Board
        ``rows`` x ``columns`` inner corners (one even, one odd); ``square_mm`` is not used.
    exhaustive : bool
        If the fast search fails, retry with ``CALIB_CB_EXHAUSTIVE | CALIB_CB_ACCURACY``
        (slower; finds boards under strong blur, small size or uneven light).
    refine : bool
        Refine the corners with :func:`refine_corners`.

    Returns
    -------
    corners : ndarray, shape (rows*columns, 2), float64, or None
        Sub-pixel corners (u, v) in canonical order (see :func:`canonical_order`).
    reason : str
        Empty on success; otherwise what failed, for the drop record.

    Notes
    -----
    With ``refine``, an image of at least :data:`COARSE_MIN_SIDE_PX` on its shorter side is first
    searched at half size; the grid found there is refined on the full image, and kept only if
    every corner's refinement stays within a quarter of the corner spacing (otherwise the full
    image is searched as without it). The refined corners are those of the full-size search
    (docs/performance.md, "Checkerboard detection"), at a quarter of its time.
    """
    rows, cols = _check_board(board)
    img = _gray_u8(image)
    corners = _coarse_grid(img, rows, cols) if refine and min(img.shape) >= COARSE_MIN_SIDE_PX else None
    if corners is None:
        corners, reason = _full_size_grid(img, rows, cols, exhaustive, refine)
        if corners is None:
            return None, reason
    return canonical_order(img, corners, board)


def _full_size_grid(img: np.ndarray, rows: int, cols: int, exhaustive: bool, refine: bool):
    """The grid found on the whole image ((rows*columns, 2), OpenCV's order; refined if ``refine``)
    and "", or None and the reason."""
    import cv2

    # CALIB_CB_ACCURACY (internal upsampling) costs ~4x and is no better after
    # refine_corners (0.036 px either way on renders), so only the fallback uses it, for
    # the boards the fast search misses.
    base = cv2.CALIB_CB_NORMALIZE_IMAGE
    slow = base | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    for flags in [base] + ([slow] if exhaustive else []):
        corners = _sb_grid(img, rows, cols, flags)
        if corners is not None:
            break
    else:
        return None, (f"board {rows}x{cols} (rows x columns of inner corners: {cols} along the marker's x axis, "
                      f"{rows} along y) not found")
    if not np.all(np.isfinite(corners)):
        return None, f"board {rows}x{cols}: non-finite corners"
    return (refine_corners(img, corners, rows, cols) if refine else corners), ""


def _coarse_grid(img: np.ndarray, rows: int, cols: int) -> np.ndarray | None:
    """The grid found by the fast search on the half-size image, its corners refined on ``img``
    (shape (rows*columns, 2), OpenCV's order), or None if it is not found or a corner does not
    converge there (then the full image is searched)."""
    import cv2

    small = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
    raw = _sb_grid(small, rows, cols, cv2.CALIB_CB_NORMALIZE_IMAGE)
    if raw is None:
        return None
    coarse = (raw + 0.5) * 2.0 - 0.5  # pixel centres: (u + 0.5) scales
    if not np.all(np.isfinite(coarse)):
        return None
    fine, converged = _refined(img, coarse, rows, cols)
    return fine if converged.all() else None


def _sb_grid(img: np.ndarray, rows: int, cols: int, flags: int) -> np.ndarray | None:
    """``cv2.findChessboardCornersSB`` with ``flags``: the whole grid, shape (rows*columns, 2) in
    OpenCV's order, or None when it is not found or incomplete."""
    import cv2

    found, raw = cv2.findChessboardCornersSB(img, (cols, rows), flags=flags)
    if not found or raw is None or len(raw) != rows * cols:
        return None
    return raw.reshape(-1, 2).astype(float)


def refine_corners(image: np.ndarray, corners: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """Saddle-point refinement (``cv2.cornerSubPix``) of a detected grid, shape (N, 2).

    On renders with known corners this brings findChessboardCornersSB's corners from
    ~0.1 px to ~0.04 px mean error. The half-window is 0.4 x the smallest corner spacing
    (so it never reaches a neighbouring corner); a corner that moves more than a quarter
    of that spacing keeps its unrefined position.
    """
    return _refined(image, corners, rows, cols)[0]


def _refined(image: np.ndarray, corners: np.ndarray, rows: int, cols: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`refine_corners` and, shape (N,), whether each corner's refinement was kept."""
    import cv2

    grid = corners.reshape(rows, cols, 2)
    spacing = min(
        np.linalg.norm(np.diff(grid, axis=0), axis=-1).min(),
        np.linalg.norm(np.diff(grid, axis=1), axis=-1).min(),
    )
    half = int(np.clip(round(0.4 * spacing), 2, 15))
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-4)
    out = cv2.cornerSubPix(image, corners.astype(np.float32).reshape(-1, 1, 2).copy(), (half, half), (-1, -1), crit)
    out = out.reshape(-1, 2).astype(float)
    moved = np.linalg.norm(out - corners, axis=1)
    keep = ~np.isfinite(moved) | (moved > 0.25 * spacing)
    out[keep] = corners[keep]
    return out, ~keep


def detect_board(image, board, *, exhaustive: bool = True, refine: bool = True) -> np.ndarray | None:
    """Inner corners of a checkerboard in canonical order, or None if it is not found.

    Uses ``cv2.findChessboardCornersSB`` (``CALIB_CB_NORMALIZE_IMAGE``: on the half-size image
    first when the image is large, see :func:`find_board`; then with ``CALIB_CB_EXHAUSTIVE |
    CALIB_CB_ACCURACY`` if needed), refines the corners with ``cv2.cornerSubPix``
    (:func:`refine_corners`) and makes their order canonical (:func:`canonical_order`).

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        Camera image.
    board : Board
        ``rows`` x ``columns`` inner corners (one even, one odd).
    exhaustive : bool
        Retry with the exhaustive search if the fast one fails.
    refine : bool
        Saddle-point refinement of the corners.

    Returns
    -------
    ndarray, shape (rows*columns, 2), or None
        Corner ``i*columns + j`` is the image (u, v) of object point ``(j*s, i*s, 0)``.
    """
    corners, _ = find_board(image, board, exhaustive=exhaustive, refine=refine)
    return corners
