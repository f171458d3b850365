"""Automatic detection of the phantom plane's echo (paper section 5.1).

Pipeline per frame::

    fan mask (given, or estimated)           mask.py
    -> ridge enhancement + ridge points      enhance.py   (speckle-robust, step edges rejected)
    -> oriented weighted Hough proposals     hough.py
    -> PEARL multi-line fit                  pearl.py     (data + smoothness + label costs)
    -> per-column sub-pixel echo centres     subpixel.py  (centre of gravity, as PLUS does)
    -> robust re-fit, extent, verification, score, de-duplication

Every surviving line becomes a :class:`Candidate`; the paper hands all of them, right or
wrong, to RANSAC, so several are kept when the frame is ambiguous.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from planecal.geometry import normalize_lines, point_line_distance
from planecal.segmentation import kernels
from planecal.segmentation.enhance import normalise, ridge_points, smooth_for_subpixel
from planecal.segmentation.fitting import fit_line_robust
from planecal.segmentation.hough import hough_lines
from planecal.segmentation.mask import as_mask, estimate_fan_mask
from planecal.segmentation.params import SegmentationOptions, working_factor
from planecal.segmentation.pearl import pearl
from planecal.segmentation.subpixel import echo_points

__all__ = ["Candidate", "detect_segments", "detect_segments_debug"]


@dataclass(frozen=True, eq=False)
class Candidate:
    """One plane-line measurement found in a frame.

    Attributes
    ----------
    segment : ndarray, shape (2, 2)
        End points ``[[u0, v0], [u1, v1]]`` (px), the extreme echo points projected onto
        ``line``; ``u0 <= u1`` (for near-vertical lines ``v0 <= v1``).
    line : ndarray, shape (3,)
        Normalised ``(a, b, c)``, ``a u + b v + c = 0``, with ``b >= 0`` (normal pointing
        down, away from the transducer), fitted to ``points``.
    points : ndarray, shape (k, 2)
        Sub-pixel echo centres (u, v) px, one per scan column (row, for steep lines).
    score : float
        Higher = more plane-like: the summed peak contrast (noise units) of the points, i.e.
        long and bright; reduced for candidates lying behind another one (see
        ``SegmentationOptions.occlusion_penalty``).
    inlier_count : int
        ``len(points)``.
    rms_px : float
        RMS distance of ``points`` to ``line``.
    contrast : float
        Median peak contrast of the points (noise units).
    coverage : float
        Fraction of the scan lines along the segment that gave a point.
    """

    segment: np.ndarray
    line: np.ndarray
    points: np.ndarray
    score: float
    inlier_count: int
    rms_px: float
    contrast: float
    coverage: float

    @property
    def length(self) -> float:
        """Segment length, px."""
        return float(np.linalg.norm(self.segment[1] - self.segment[0]))


def detect_segments(image, mask=None, params: SegmentationOptions | None = None, **options) -> list[Candidate]:
    """Detect plane-echo line segments in a B-mode frame.

    Parameters
    ----------
    image : array_like, shape (H, W), uint8
        B-mode frame (any size). Other integer types with values in 0..255 are accepted.
    mask : array_like, shape (H, W), bool or uint8, optional
        Fan mask (nonzero inside). If None it is estimated from the non-black pixels, or is
        the whole image when no fan is visible (e.g. anechoic water).
    params : SegmentationOptions, optional
        All options; lengths refer to a 480 px image and are scaled to this one.
    **options
        Individual fields of :class:`SegmentationOptions` overriding ``params``.

    Returns
    -------
    list of Candidate
        Best first, at most ``max_candidates``; empty if nothing plane-like is visible.

    Raises
    ------
    ValueError
        If ``image`` is not 2-D or has values outside 0..255, or ``mask`` has another shape.
    TypeError
        For an unknown option name.
    """
    return _detect(image, mask, params, options)[0]


def detect_segments_debug(image, mask=None, params: SegmentationOptions | None = None, **options):
    """As :func:`detect_segments`, also returning the intermediate results (a dict with
    ``mask``, ``ridges``, ``proposals``, ``pearl``, ``params``) for diagnostics."""
    return _detect(image, mask, params, options)


def _as_image(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"image must be a 2-D (H, W) B-mode frame, got shape {img.shape}")
    if img.dtype == np.uint8:
        return img
    if img.dtype == bool:
        return img.astype(np.uint8) * 255
    if img.size and (not np.all(np.isfinite(img)) or img.min() < 0 or img.max() > 255):
        raise ValueError("image values must lie in 0..255 (an 8-bit B-mode frame)")
    return np.rint(img).astype(np.uint8)


def _detect(image, mask, params, options):
    img = _as_image(image)
    base = params if params is not None else SegmentationOptions()
    if options:
        base = base.replace(**options)  # refuses unknown names
    H, W = img.shape
    debug: dict = {"params": base}
    fan = as_mask(mask, img.shape) if mask is not None else None
    if min(H, W) < 8 or img.size == 0:
        return [], debug
    import cv2

    # Ridge detection, Hough and PEARL run on a reduced copy of large frames ("work");
    # the sub-pixel stage uses the full-resolution frame.
    q = working_factor(img.shape)
    p = base.scaled(img.shape)
    pw = base.scaled(img.shape, 1.0 / q)
    debug["params"], debug["work_factor"] = p, q
    if q > 1:
        Hw, Ww = H // q, W // q
        img_w = cv2.resize(img[: Hw * q, : Ww * q], (Ww, Hw), interpolation=cv2.INTER_AREA)
    else:
        img_w = img
    if fan is None:
        fan_w = estimate_fan_mask(img_w, threshold=p.mask_threshold, min_fraction=p.mask_min_fraction)
        fan = fan_w if q == 1 else cv2.resize(fan_w.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST) > 0
    elif q > 1:
        fan_w = cv2.resize(fan[: Hw * q, : Ww * q].astype(np.float32), (Ww, Hw), interpolation=cv2.INTER_AREA) > 0.5
    else:
        fan_w = fan
    debug["mask"] = fan
    if not fan.any():
        return [], debug
    lo, hi, _, _ = cv2.minMaxLoc(img, fan.view(np.uint8))  # of the pixels inside the fan
    if lo == hi:
        return [], debug

    norm = normalise(img, fan)
    norm_w = normalise(img_w, fan_w) if q > 1 else norm
    ridges = ridge_points(
        norm_w, pw.ridge_sigmas, along_factor=p.along_factor, flank_factor=p.flank_factor,
        min_contrast=p.min_contrast, max_points=p.max_points,
    )
    debug["ridges"] = ridges
    if ridges.uv.shape[0] < 2:
        return [], debug
    weights = np.clip(ridges.contrast / p.min_contrast, 1.0, 10.0)
    proposals = hough_lines(
        ridges.uv, ridges.normal, weights, img_w.shape,
        theta_step_deg=p.hough_theta_step_deg, rho_step=pw.hough_rho_step,
        orientation_tol_deg=p.hough_orientation_tol_deg, n_peaks=p.hough_peaks,
        min_rel=p.hough_min_rel, band=2.0 * pw.pearl_sigma,
    )
    debug["proposals"] = proposals
    if proposals.shape[0] == 0:
        return [], debug
    res = pearl(
        ridges.uv, weights, proposals,
        sigma=pw.pearl_sigma, outlier_cost=p.pearl_outlier_cost,
        label_cost=p.pearl_outlier_cost * pw.pearl_min_length,
        normals=ridges.normal, orientation_tol=np.radians(p.hough_orientation_tol_deg),
        smoothness=p.pearl_smoothness, max_iter=p.pearl_max_iter,
    )
    debug["pearl"] = res
    # working -> full-resolution coordinates: u = q u_w + (q - 1) / 2 (pixel centres)
    off = 0.5 * (q - 1)
    lines_full = [np.array([l[0], l[1], q * l[2] - off * (l[0] + l[1])]) for l in res.lines]
    uv_full = q * ridges.uv + off

    smooth = smooth_for_subpixel(norm, p.subpixel_smooth)
    cands = []
    for k, line in enumerate(lines_full):
        line = _orient(line)
        sel = res.labels == k
        if np.count_nonzero(sel) < 2:
            continue
        t = _along(line, uv_full[sel])
        lo, hi = _heaviest_run(t, weights[sel], p.max_gap)
        # thick (oblique) echoes need a wider search window across the line
        hw = max(p.subpixel_halfwidth, 4.0 * q * float(np.median(ridges.sigma[sel])))
        c = _refine(line, (lo - p.max_gap, hi + p.max_gap), smooth, norm, p, hw)
        if c is not None:
            cands.append(c)
    cands = _dedupe(sorted(cands, key=lambda c: -c.score), p.duplicate_px)
    cands = _penalise_occluded(cands, p.occlusion_penalty, margin=p.duplicate_px)
    cands.sort(key=lambda c: -c.score)
    if cands:
        best = cands[0].score
        cands = [c for c in cands if c.score >= p.min_rel_score * best]
    return cands[: p.max_candidates], debug


def _along(line, pts):
    """Coordinate of points along the line direction (-b, a)."""
    return pts @ np.array([-line[1], line[0]])


def _heaviest_run(t, w, max_gap):
    """(t_lo, t_hi) of the run of sorted t (gaps <= max_gap) with the largest weight."""
    order = np.argsort(t, kind="stable")
    ts, ws = t[order], w[order]
    breaks = np.flatnonzero(np.diff(ts) > max_gap)
    starts = np.concatenate(([0], breaks + 1))
    ends = np.concatenate((breaks, [ts.size - 1]))
    mass = np.add.reduceat(ws, starts)
    i = int(np.argmax(mass))
    return ts[starts[i]], ts[ends[i]]


def _orient(line):
    """Sign convention: b > 0 (or a > 0 for a vertical line)."""
    line = normalize_lines(line)
    if line[1] < 0 or (line[1] == 0 and line[0] < 0):
        line = -line
    return line


def _refine(line, t_range, smooth, norm, p, halfwidth):
    """Sub-pixel points, robust re-fit, extent and verification of one PEARL line."""
    if kernels.COMPILED:
        return _refine_compiled(line, t_range, smooth, norm, p, halfwidth)
    line = _orient(line)
    pts = contrast = None
    for _ in range(2):
        ep = echo_points(
            smooth, norm.noise, norm.mask, line, t_range,
            halfwidth=halfwidth, min_contrast=p.min_contrast,
        )
        if ep.uv.shape[0] < 3:
            return None
        new = fit_line_robust(ep.uv, ep.contrast, init=line, width=p.refine_inlier_px)
        if new is None:
            return None
        line = _orient(new)
        inl = np.abs(point_line_distance(line, ep.uv)) < p.refine_inlier_px
        if np.count_nonzero(inl) < 3:
            return None
        pts, contrast = ep.uv[inl], ep.contrast[inl]
        t = _along(line, pts)
        lo, hi = _heaviest_run(t, contrast, max(3.0, 0.25 * p.max_gap))
        keep = (t >= lo) & (t <= hi)
        pts, contrast = pts[keep], contrast[keep]
        t_range = (lo, hi)
    if pts.shape[0] < 3:
        return None
    final = fit_line_robust(pts, contrast, init=line, width=p.refine_inlier_px)
    if final is None:
        return None
    line = _orient(final)
    t = _along(line, pts)
    order = np.argsort(t, kind="stable")
    pts, contrast, t = pts[order], contrast[order], t[order]
    foot = -line[2] * line[:2]
    d = np.array([-line[1], line[0]])
    seg = np.array([foot + t[0] * d, foot + t[-1] * d])
    steep = abs(line[0]) > abs(line[1])
    axis = 1 if steep else 0
    if seg[0, axis] > seg[1, axis]:
        seg = seg[::-1]
        pts, contrast = pts[::-1], contrast[::-1]
    return _candidate(line, seg, pts, contrast, p)


def _refine_compiled(line, t_range, smooth, norm, p, halfwidth):
    """:func:`_refine` by :func:`planecal.segmentation.kernels.refine_line` (the same steps)."""
    cap = max(smooth.shape) + 1
    pts, con, out, seg = np.empty((cap, 2)), np.empty(cap), np.empty(3), np.empty((2, 2))
    n = kernels.refine_line(smooth, norm.mask, float(norm.noise), np.asarray(line, float), float(t_range[0]),
                            float(t_range[1]), float(halfwidth), float(p.min_contrast), float(p.refine_inlier_px),
                            float(p.max_gap), pts, con, out, seg)
    return None if n < 0 else _candidate(out, seg, pts[:n].copy(), con[:n], p)


def _candidate(line, seg, pts, contrast, p):
    """The candidate of a refined line, or None when it is too short, too sparse or too steep."""
    axis = 1 if abs(line[0]) > abs(line[1]) else 0
    length = float(np.linalg.norm(seg[1] - seg[0]))
    span = abs(pts[-1, axis] - pts[0, axis]) + 1.0
    coverage = float(min(1.0, pts.shape[0] / span))
    if length < p.min_length or coverage < p.min_coverage:
        return None
    tilt = np.degrees(np.arctan2(abs(line[0]), abs(line[1])))  # angle to the image rows
    if tilt > p.max_tilt_deg:
        return None
    res = point_line_distance(line, pts)
    score = float(contrast.sum())
    return Candidate(
        segment=seg,
        line=line,
        points=np.ascontiguousarray(pts),
        score=score,
        inlier_count=int(pts.shape[0]),
        rms_px=float(np.sqrt(np.mean(res**2))),
        contrast=float(np.median(contrast)),
        coverage=coverage,
    )


def _penalise_occluded(cands, penalty, margin):
    """Scale down the score of candidates lying behind (deeper than) another candidate."""
    if penalty <= 0 or len(cands) < 2:
        return cands
    out = []
    for j, c in enumerate(cands):
        behind = np.zeros(len(c.points), dtype=bool)
        for i, o in enumerate(cands):
            if i == j or abs(o.line[1]) < 1e-6:
                continue
            u0, u1 = sorted(o.segment[:, 0])
            u = c.points[:, 0]
            v_o = -(o.line[0] * u + o.line[2]) / o.line[1]
            behind |= (u >= u0) & (u <= u1) & (v_o < c.points[:, 1] - margin)
        f = float(behind.mean()) if behind.size else 0.0
        out.append(replace(c, score=c.score * (1.0 - penalty * f)) if f > 0 else c)
    return out


def _dedupe(cands, tol_px):
    """Drop candidates whose points lie within ``tol_px`` RMS of a better candidate's line."""
    out: list[Candidate] = []
    for c in cands:
        dup = False
        for o in out:
            d = point_line_distance(o.line, c.points)
            if np.sqrt(np.mean(d**2)) < tol_px:
                dup = True
                break
        if not dup:
            out.append(c)
    return out
