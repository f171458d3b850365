"""Weighted, orientation-gated Hough transform for line proposals."""

from __future__ import annotations

import numpy as np

from planecal.segmentation import kernels


def hough_lines(
    uv: np.ndarray,
    normal: np.ndarray,
    weights: np.ndarray,
    shape,
    *,
    theta_step_deg: float = 1.0,
    rho_step: float = 1.0,
    orientation_tol_deg: float = 12.0,
    n_peaks: int = 12,
    min_rel: float = 0.05,
    band: float = 3.0,
    compiled: bool | None = None,
) -> np.ndarray:
    """Line proposals from a weighted, oriented Hough accumulator, peak by peak.

    Each point votes with its weight for the lines through it whose normal is within
    ``orientation_tol_deg`` of its own ridge normal (an oriented Hough transform: speckle
    points, whose orientation is random, spread their votes thinly). Peaks are taken
    sequentially: after each, the votes of the points it explains (within ``band`` px and
    orientation-compatible) are withdrawn, so the sidelobes of a long bright line ("butterfly")
    do not crowd out the peaks of fainter lines.

    Parameters
    ----------
    uv : ndarray, shape (N, 2)
        Points (u, v), px.
    normal : ndarray, shape (N,)
        Ridge normal angle of each point, radians.
    weights : ndarray, shape (N,)
        Vote weights (>= 0).
    shape : (H, W)
        Image shape (fixes the rho range).
    theta_step_deg, rho_step : float
        Accumulator resolution.
    n_peaks : int
        At most this many peaks.
    min_rel : float
        Stop when the best remaining peak is below this fraction of the first one.
    band : float
        Half-width (px) of the band whose points a peak explains.
    compiled : bool, optional
        Withdraw the explained votes by :func:`planecal.segmentation.kernels.hough_withdraw`
        (the same sums) rather than a second accumulator (default: ``kernels.COMPILED``).

    Returns
    -------
    ndarray, shape (K, 3)
        Normalised lines (a, b, c) = (cos t, sin t, -rho), in the order found; K <= n_peaks.
    """
    uv = np.asarray(uv, dtype=np.float64)
    N = uv.shape[0]
    if N == 0:
        return np.zeros((0, 3))
    H, W = shape[:2]
    n_theta = int(round(180.0 / theta_step_deg))
    dth = np.pi / n_theta
    thetas = np.arange(n_theta) * dth
    diag = float(np.hypot(H, W))
    n_rho = int(np.ceil(2 * diag / rho_step)) + 1
    tol = int(np.ceil(orientation_tol_deg / theta_step_deg))
    nrm = np.mod(np.asarray(normal, dtype=np.float64), np.pi)
    centre = np.rint(nrm / dth).astype(int)
    offs = np.arange(-tol, tol + 1)
    ti = np.mod(centre[:, None] + offs[None, :], n_theta)  # (N, 2 tol + 1)
    # cos and sin per accumulator angle, gathered (the same values as per vote, computed 180 times)
    rho = uv[:, 0:1] * np.cos(thetas)[ti] + uv[:, 1:2] * np.sin(thetas)[ti]
    ri = np.clip(np.rint((rho + diag) / rho_step).astype(int), 0, n_rho - 1)
    cells = ti * n_rho + ri
    w = np.broadcast_to(np.asarray(weights, dtype=np.float64)[:, None], ti.shape)
    acc = np.bincount(cells.ravel(), weights=w.ravel(), minlength=n_theta * n_rho)
    use_kernel = kernels.COMPILED if compiled is None else compiled
    if use_kernel:
        w1, tmp = w[:, 0].copy(), np.zeros_like(acc)  # a writable copy: the kernel's one specialisation
        cells = np.ascontiguousarray(cells, dtype=np.int64)
    alive = np.ones(N, dtype=bool)
    tol_rad = np.radians(orientation_tol_deg)
    lines = []
    top = None
    for _ in range(n_peaks):
        k = int(np.argmax(acc))  # first maximum: deterministic
        val = acc[k]
        if top is None:
            top = val
        if val <= 0 or val < min_rel * top:
            break
        t, r = thetas[k // n_rho], (k % n_rho) * rho_step - diag
        line = np.array([np.cos(t), np.sin(t), -r])
        d = uv @ line[:2] + line[2]
        diff = np.abs(np.mod(nrm - t + 0.5 * np.pi, np.pi) - 0.5 * np.pi)
        gone = alive & (np.abs(d) <= band + 0.5 * rho_step) & (diff <= tol_rad)
        if gone.any():
            if use_kernel:
                kernels.hough_withdraw(acc, cells, w1, gone, tmp)
            else:
                acc -= np.bincount(cells[gone].ravel(), weights=w[gone].ravel(), minlength=acc.size)
            alive &= ~gone
        acc[k] = 0.0  # never the same cell twice
        lines.append(line)
    return np.array(lines).reshape(-1, 3)
