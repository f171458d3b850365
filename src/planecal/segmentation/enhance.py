"""Speckle-robust enhancement of bright, thin, elongated echoes and their ridge points.

The plane echo is a bright band a few pixels thick, much brighter than speckle, with both
of its flanks darker (above: tissue or water; below: the acoustic shadow). The detector
therefore looks for *ridges* (not step edges): pixels where the most negative eigenvalue of
the Hessian of the smoothed image dominates, that are maxima across the ridge, and whose
two flanks are both darker by a significant margin.

Why this is written here rather than taken from scikit-image: the Hessian of an anisotropic
Gaussian is a few OpenCV calls (:func:`smoothed_hessian`) that give the same candidates as
``skimage.feature.hessian_matrix`` 4-5x faster; the thinning across the ridge and the flank
test have no library equivalent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.segmentation import kernels


@dataclass(frozen=True)
class Normalised:
    """A frame prepared for detection.

    Attributes
    ----------
    image : ndarray, shape (H, W), float32
        The frame, with pixels outside the fan replaced by the fan's median grey level (so
        the fan border is not a step edge).
    background : ndarray, shape (H, W), float32
        Slowly varying background level (large-window median): speckle brightness after
        attenuation and TGC.
    noise : float
        Robust standard deviation of ``image - background`` inside the fan, grey levels
        (at least 1).
    mask : ndarray, shape (H, W), bool
        The fan.
    """

    image: np.ndarray
    background: np.ndarray
    noise: float
    mask: np.ndarray


def robust_std(x: np.ndarray, floor: float = 1e-6) -> float:
    """1.4826 * median absolute deviation of ``x`` (flattened), at least ``floor``."""
    x = np.asarray(x).ravel()
    if x.size > 20000:  # a deterministic subsample is plenty for a median
        x = x[:: x.size // 10000]
    if x.size == 0:
        return float(floor)
    if kernels.COMPILED and x.dtype in (np.float32, np.float64) and np.isfinite(x).all():
        return float(max(kernels.mad_std(np.ascontiguousarray(x)), floor))  # the same medians, by quickselect
    x = x.astype(np.float64)
    med = np.median(x)
    return float(max(1.4826 * np.median(np.abs(x - med)), floor))


def mask_sample(mask: np.ndarray) -> np.ndarray:
    """The flat indices of the mask's pixels that :func:`robust_std` reads of ``x[mask]`` (every
    k-th beyond 20,000, ``k = count // 10000``)."""
    inside = np.flatnonzero(mask)
    return np.ascontiguousarray(inside[:: inside.size // 10000]) if inside.size > 20000 else inside  # C order: the kernels' one specialisation


def masked_difference(a: np.ndarray, b: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """``(a - b)[mask]`` as :func:`robust_std` reads it, from :func:`mask_sample`'s indices: the
    same values without the whole difference image."""
    return a.ravel()[inside] - b.ravel()[inside]


def normalise(image: np.ndarray, mask: np.ndarray) -> Normalised:
    """Fill the outside of the fan, estimate the background level and the noise.

    Parameters
    ----------
    image : ndarray, shape (H, W), uint8
    mask : ndarray, shape (H, W), bool
        The fan (True inside).
    """
    import cv2

    H, W = np.shape(image)
    fast = kernels.COMPILED and np.asarray(image).dtype == np.uint8 and np.asarray(mask).dtype == bool
    if fast:
        # the mask's every k-th pixel as robust_std samples it (the fill's median takes the same ones)
        idx = mask_sample(mask)
        fill = float(np.median(image.ravel()[idx].astype(np.float32))) if idx.size else 0.0
        f = np.empty((H, W), np.float32)
        kernels.fill_outside(np.require(image, requirements="CW"), np.require(mask, requirements="CW"), np.float32(fill), f)
    else:
        f = np.asarray(image, dtype=np.float32)
        idx = mask_sample(mask)  # (the fill's median takes every max(1, count // 10000)-th: the same ones)
        fill = float(np.median(f.ravel()[idx])) if idx.size else 0.0
        f = np.where(mask, f, np.float32(fill)).astype(np.float32, copy=False)
    # Background: median over blocks of about 1/12 of the shorter side, computed on a
    # reduced image (fast), then interpolated back.
    q = max(1, int(min(H, W) // 60))
    small = cv2.resize(f, (max(1, W // q), max(1, H // q)), interpolation=cv2.INTER_AREA)
    k = 5 if min(small.shape) >= 5 else (3 if min(small.shape) >= 3 else 1)
    if k > 1:
        small = cv2.medianBlur(np.clip(small, 0, 255).astype(np.uint8), k).astype(np.float32)
    bg = cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR).astype(np.float32)
    if fast:
        noise = float(max(kernels.masked_mad_std(f, bg, idx), 1.0)) if idx.size else 1.0
    else:
        noise = robust_std(masked_difference(f, bg, idx), floor=1.0)
    return Normalised(image=f, background=bg, noise=noise, mask=mask)


@dataclass(frozen=True)
class RidgePoints:
    """Ridge points of bright elongated structures.

    Attributes
    ----------
    uv : ndarray, shape (N, 2), float
        Pixel positions (u, v) = (column, row).
    normal : ndarray, shape (N,), float
        Angle of the ridge normal (across the ridge), radians in [0, pi).
    contrast : ndarray, shape (N,), float
        Ridge brightness over its brighter flank, in units of the noise of the smoothed
        image at the point's scale.
    sigma : ndarray, shape (N,), float
        The ridge filter scale (px) at which the point was found with the highest contrast.
    """

    uv: np.ndarray
    normal: np.ndarray
    contrast: np.ndarray
    sigma: np.ndarray


def ridge_points(
    norm: Normalised,
    sigmas,
    *,
    along_factor: float = 2.0,
    flank_factor: float = 2.5,
    min_contrast: float = 2.5,
    max_points: int = 4000,
    compiled: bool | None = None,
) -> RidgePoints:
    """Multi-scale Hessian ridge points, thinned across the ridge and flank-tested.

    At every scale, pixels where the ridge measure ``-l1 - |l2|`` (``l1 <= l2`` the Hessian
    eigenvalues of the smoothed image) is a maximum across the ridge are tested against
    their two flanks; the points of all scales are pooled, one per pixel (its
    highest-contrast scale).

    Parameters
    ----------
    norm : Normalised
        From :func:`normalise`.
    sigmas : sequence of float
        Ridge scales (px): the Gaussian sigma across rows; along rows it is
        ``along_factor`` times larger (the echo is mostly lateral).
    flank_factor : float
        Flanks are sampled ``flank_factor * sigma`` away along the ridge normal.
    min_contrast : float
        Minimum ridge-over-brighter-flank contrast, in noise units of the smoothed image.
    max_points : int
        Keep at most this many points, the highest-contrast ones.
    compiled : bool, optional
        The per-pixel ridge measure and the non-maximum suppression compiled
        (:mod:`planecal.segmentation.kernels`, the same float32 arithmetic) or this array code
        (default: ``kernels.COMPILED``).

    Returns
    -------
    RidgePoints
    """

    f = norm.image
    H, W = f.shape
    offs = np.array([(1, 0), (1, 1), (0, 1), (-1, 1)])  # (du, dv) for normal 0, 45, 90, 135 deg
    found = []
    use_kernel = kernels.COMPILED if compiled is None else compiled
    mask8 = norm.mask if norm.mask.dtype == bool else norm.mask.astype(bool)
    inside = mask_sample(mask8)
    for s in sigmas:
        g, hxx, hyy, hxy = smoothed_hessian(f, float(s), float(s * along_factor))
        if use_kernel:
            noise = float(max(kernels.masked_mad_std(g, norm.background, inside), 1.0)) if inside.size else 1.0
        else:
            noise = robust_std(masked_difference(g, norm.background, inside), floor=1.0)
        # -l1 - |l2| with l1 = half_tr - disc (most negative eigenvalue: curvature across a
        # bright ridge) and l2 = half_tr + disc: large for ridges, ~0 for blobs and edges.
        # A ridge of contrast C (noise units) has a curvature of about C * noise / sigma^2:
        # the loose pre-threshold below only spares the per-pixel work on flat regions
        if use_kernel:
            r = np.empty_like(hxx)
            flat = np.empty(H * W, np.int64)
            n = kernels.ridge_measure(hxx, hyy, hxy, mask8, np.float32(s * s / noise), np.float32(0.2 * min_contrast),
                                      r, flat)
            cv_, cu_ = np.divmod(flat[:n], W)
        else:
            half_tr = 0.5 * (hxx + hyy)
            disc = np.sqrt(0.25 * (hxx - hyy) ** 2 + hxy**2)
            r = np.maximum(disc - half_tr - np.abs(half_tr + disc), 0.0)
            cand = norm.mask & (r * np.float32(s * s / noise) > 0.2 * min_contrast)
            cv_, cu_ = np.nonzero(cand)
        if cv_.size == 0:
            continue
        a, b, c = hxx[cv_, cu_], hyy[cv_, cu_], hxy[cv_, cu_]
        theta = np.mod(0.5 * np.arctan2(2.0 * c, a - b) + 0.5 * np.pi, np.pi)  # eigvec of l1
        # non-maximum suppression across the ridge (normal quantised to 4 directions)
        qd = np.round(theta / (np.pi / 4)).astype(np.int64) % 4
        du, dv = offs[qd, 0], offs[qd, 1]
        if use_kernel:
            keep = kernels.ridge_nms(r, cv_, cu_, du, dv)
        else:
            pad = np.pad(r, 1, mode="constant")
            c0 = r[cv_, cu_]
            keep = (c0 >= pad[cv_ + 1 + dv, cu_ + 1 + du]) & (c0 > pad[cv_ + 1 - dv, cu_ + 1 - du])
        vv, uu, th = cv_[keep], cu_[keep], theta[keep]
        # flank test: both sides, flank_factor * sigma away along the normal, are darker
        d = flank_factor * s
        nu, nv = np.cos(th), np.sin(th)
        if use_kernel:
            contrast = np.empty(len(th), np.float32)
            ok = kernels.ridge_flank(g, vv, uu, nu, nv, d, np.float32(noise), np.float32(min_contrast), contrast)
            found.append((uu[ok], vv[ok], th[ok], contrast[ok], np.full(int(ok.sum()), float(s))))
            continue
        up = np.clip(np.rint(uu + d * nu), 0, W - 1).astype(np.int64)
        vp = np.clip(np.rint(vv + d * nv), 0, H - 1).astype(np.int64)
        um = np.clip(np.rint(uu - d * nu), 0, W - 1).astype(np.int64)
        vm = np.clip(np.rint(vv - d * nv), 0, H - 1).astype(np.int64)
        contrast = (g[vv, uu] - np.maximum(g[vp, up], g[vm, um])) / noise
        ok = contrast >= min_contrast
        found.append((uu[ok], vv[ok], th[ok], contrast[ok], np.full(int(ok.sum()), float(s))))
    if not found:
        return _empty_ridges()
    uu, vv, th, contrast, sig = (np.concatenate(x) for x in zip(*found))
    if uu.size == 0:
        return _empty_ridges()
    # one point per pixel: its highest-contrast scale
    order = np.lexsort((-contrast, vv * W + uu))
    pix = (vv * W + uu)[order]
    first = np.r_[True, pix[1:] != pix[:-1]]
    idx = order[first]
    if idx.size > max_points:
        idx = idx[np.argsort(-contrast[idx], kind="stable")[:max_points]]
    idx = idx[np.lexsort((uu[idx], vv[idx]))]  # raster order: deterministic
    uv = np.stack([uu[idx], vv[idx]], axis=1).astype(np.float64)
    return RidgePoints(uv=uv, normal=th[idx].astype(np.float64), contrast=contrast[idx].astype(np.float64), sigma=sig[idx])


def smoothed_hessian(f: np.ndarray, sigma_v: float, sigma_u: float):
    """The frame smoothed by an anisotropic Gaussian (``sigma_u`` px along rows, ``sigma_v``
    across) and its Hessian: (g, h_uu, h_vv, h_uv), each (H, W) float32.

    Second differences (3x3 Sobel, scale 1/4) of the OpenCV-smoothed image. Measured against
    ``skimage.feature.hessian_matrix`` (Gaussian derivatives, the same anisotropic sigma) with
    the rest of the detector unchanged (``tools/skimage_comparison.py``): the same plane-echo
    candidates on 44 simulated frames (44/44 within 2 px RMS of the true line, median RMS
    0.564 px, both) and on the 100 real PLUS frames of ``data/plus-single-wall`` (100/100,
    both), at 33 vs 120 ms per simulated frame and 19 vs 93 ms per real frame. The smoothed
    image itself is needed for the flank test, so OpenCV computes both.
    """
    import cv2

    g = cv2.GaussianBlur(f, (0, 0), sigmaX=sigma_u, sigmaY=sigma_v, borderType=cv2.BORDER_REFLECT)
    hxx = cv2.Sobel(g, cv2.CV_32F, 2, 0, ksize=3, scale=0.25, borderType=cv2.BORDER_REFLECT)
    hyy = cv2.Sobel(g, cv2.CV_32F, 0, 2, ksize=3, scale=0.25, borderType=cv2.BORDER_REFLECT)
    hxy = cv2.Sobel(g, cv2.CV_32F, 1, 1, ksize=3, scale=0.25, borderType=cv2.BORDER_REFLECT)
    return g, hxx, hyy, hxy


def _empty_ridges() -> RidgePoints:
    return RidgePoints(uv=np.zeros((0, 2)), normal=np.zeros(0), contrast=np.zeros(0), sigma=np.zeros(0))


def smooth_for_subpixel(norm: Normalised, sigma: float) -> np.ndarray:
    """The frame lightly smoothed (isotropic ``sigma`` px) for sub-pixel peak location."""
    import cv2

    if sigma <= 0.3:
        return norm.image
    return cv2.GaussianBlur(norm.image, (0, 0), sigmaX=float(sigma), sigmaY=float(sigma),
                            borderType=cv2.BORDER_REFLECT)
