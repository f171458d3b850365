"""Sub-pixel echo centre line: one intensity-peak centre of gravity per scan column.

Like PLUS's ``vtkLineSegmentationAlgo``, each scan line crossing a candidate line gives one
point: the centre of gravity of the echo's intensity peak (the part of the profile above
half the peak's height over the local baseline). Scan lines are image columns for lines closer
to horizontal and image rows for steeper ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.segmentation import kernels


@dataclass(frozen=True)
class EchoPoints:
    """Sub-pixel echo points along a line.

    Attributes
    ----------
    uv : ndarray, shape (k, 2)
        Echo centre per scan line, (u, v) px.
    contrast : ndarray, shape (k,)
        Peak height over the local baseline, in noise units.
    """

    uv: np.ndarray
    contrast: np.ndarray


def echo_points(
    smooth: np.ndarray,
    noise: float,
    mask: np.ndarray,
    line: np.ndarray,
    t_range: tuple[float, float],
    *,
    halfwidth: float,
    min_contrast: float,
    compiled: bool | None = None,
) -> EchoPoints:
    """Centre-of-gravity echo points across ``line`` between two positions along it.

    Parameters
    ----------
    smooth : ndarray, shape (H, W), float
        Lightly smoothed frame.
    noise : float
        Noise level of the frame (robust standard deviation about its slowly varying
        background), grey levels.
    mask : ndarray, shape (H, W), bool
        Fan; scan-line samples outside it are ignored.
    line : ndarray, shape (3,)
        Normalised (a, b, c).
    t_range : (t0, t1)
        Extent along the line, as the coordinate ``t = -b u + a v`` of the line direction
        ``(-b, a)``.
    halfwidth : float
        Search window half-height across the line (along the scan line), px.
    min_contrast : float
        Peaks lower than this (noise units) above the local baseline give no point. The
        baseline is the brighter of the window's two ends, averaged along the line over one
        window width (both flanks of an echo are darker than its peak).
    compiled : bool, optional
        The compiled loop (:mod:`planecal.segmentation.kernels`, equal to rounding) or this
        array code, the reference (default: ``kernels.COMPILED``).

    Returns
    -------
    EchoPoints
    """
    a, b, c = (float(x) for x in line)
    H, W = smooth.shape
    steep = abs(a) > abs(b)
    if steep:  # scan along rows: swap the roles of u and v
        smooth, mask = smooth.T, mask.T
        a, b = b, a
        H, W = W, H
    # now |b| >= |a|: one scan column per integer u; v_line(u) = -(a u + c) / b
    t0, t1 = sorted(t_range)
    # u range covered by the t range: points on the line at t0, t1
    p0 = _point_at(a, b, c, t0, steep)
    p1 = _point_at(a, b, c, t1, steep)
    ulo = int(np.ceil(min(p0[0], p1[0]) - 0.5))
    uhi = int(np.floor(max(p0[0], p1[0]) + 0.5))
    ulo, uhi = max(ulo, 0), min(uhi, W - 1)
    if uhi < ulo:
        return EchoPoints(np.zeros((0, 2)), np.zeros(0))
    hw = int(np.ceil(halfwidth))
    if kernels.COMPILED if compiled is None else compiled:
        n = uhi - ulo + 1
        uv, con = np.empty((n, 2)), np.empty(n)
        # the kernel reads the transposed frame itself (steep lines): the caller's arrays as they are
        k = kernels.echo_points(smooth.T if steep else smooth, mask.T if steep else mask, steep, a, b, c, ulo, uhi, hw,
                                float(noise), float(min_contrast), uv, con)
        return EchoPoints(uv[:k], con[:k])
    u = np.arange(ulo, uhi + 1)
    vl = -(a * u + c) / b
    offs = np.arange(-hw, hw + 1)
    vv = np.rint(vl)[:, None].astype(int) + offs[None, :]  # (n, m)
    inside = (vv >= 0) & (vv < H)
    vc = np.clip(vv, 0, H - 1)
    uu = np.broadcast_to(u[:, None], vv.shape)
    prof = smooth[vc, uu].astype(np.float64)
    valid = inside & mask[vc, uu]
    # local baseline: the brighter of the two window ends (both flanks must be darker than
    # the echo), averaged along the line over about one window width to tame speckle
    nf = max(1, (2 * hw + 1) // 8)
    lo_f = _nanmean_cols(prof[:, :nf], valid[:, :nf])
    hi_f = _nanmean_cols(prof[:, -nf:], valid[:, -nf:])
    span = 2 * hw + 1
    lo_f, hi_f = _running_nanmean(lo_f, span), _running_nanmean(hi_f, span)
    base = np.fmax(lo_f, hi_f)
    prof = np.where(valid, prof - base[:, None], -np.inf)
    k = np.argmax(prof, axis=1)
    rows = np.arange(len(u))
    peak = prof[rows, k]
    m = prof.shape[1]
    # a peak on the window border is the flank of something else, not this echo
    good = np.isfinite(peak) & (k > 0) & (k < m - 1) & (peak / noise >= min_contrast)
    if not good.any():
        return EchoPoints(np.zeros((0, 2)), np.zeros(0))
    # contiguous run above half the peak height, around the peak
    level = np.where(good, 0.5 * peak, 0.0)
    prof = np.where(np.isfinite(prof), prof, -1e30)
    above = prof > level[:, None]
    idx = np.arange(m)[None, :]
    left_break = np.where(~above & (idx < k[:, None]), idx, -1).max(axis=1)
    right_break = np.where(~above & (idx > k[:, None]), idx, m).min(axis=1)
    run = (idx > left_break[:, None]) & (idx < right_break[:, None])
    wgt = np.where(run, prof - level[:, None], 0.0)
    sw = wgt.sum(axis=1)
    good &= sw > 0
    vpk = (wgt * vv).sum(axis=1) / np.where(sw > 0, sw, 1.0)
    uv = np.stack([u[good].astype(np.float64), vpk[good]], axis=1)
    if steep:
        uv = uv[:, ::-1]
    return EchoPoints(np.ascontiguousarray(uv), peak[good] / noise)


def _nanmean_cols(x, ok):
    """Row-wise mean of ``x`` over the entries where ``ok``; NaN where none is."""
    n = ok.sum(axis=1)
    tot = np.where(ok, x, 0.0).sum(axis=1)
    return np.where(n > 0, tot / np.maximum(n, 1), np.nan)


def _running_nanmean(x, width):
    """Centred moving average of a 1-D array over ``width`` samples, ignoring NaN."""
    ok = np.isfinite(x)
    c = np.r_[0.0, np.cumsum(np.where(ok, x, 0.0))]
    n = np.r_[0, np.cumsum(ok)]
    h = width // 2
    i = np.arange(x.size)
    lo, hi = np.clip(i - h, 0, x.size), np.clip(i + h + 1, 0, x.size)
    cnt = n[hi] - n[lo]
    return np.where(cnt > 0, (c[hi] - c[lo]) / np.maximum(cnt, 1), np.nan)


def _point_at(a, b, c, t, steep):
    # point of the (possibly transposed) line at coordinate t along the original direction
    if steep:
        # original line (b, a, c) in (u, v); direction (-a, b); foot of perpendicular from origin
        n = np.array([b, a])
        p = -c * n + t * np.array([-a, b])
        return p[::-1]
    n = np.array([a, b])
    return -c * n + t * np.array([-b, a])
