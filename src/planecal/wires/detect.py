"""Wire blobs on validation ultrasound frames: multi-scale scale-normalised Laplacian of
Gaussian, a robust per-depth-band noise normalisation, non-maximum suppression, and a
background-subtracted, Gaussian-windowed centroid for the sub-pixel centre.

Independent of any calibration being evaluated and of ground truth.

Why not ``skimage.feature.blob_log``: measured on the simulator's truth
(``tools/skimage_comparison.py``, 20 validation frames, 340 wire crossings), ``blob_log`` on
the same decompressed image with the same scales and the same sub-pixel refinement matches
338 of 340 crossings after registration (this detector: 340), with the same centre error
(median 0.079 vs 0.083 px, 95th percentile 0.225 vs 0.224 px), at about twice the CPU time
(430-500 vs 243 ms per frame). Its threshold is also in units of the whole fan's speckle,
where this detector normalises per depth band.
"""


from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Blobs", "detect_blobs"]


# --------------------------------------------------------------------------- detection
class Blobs(NamedTuple):
    """Detected blobs, strongest first.

    Attributes
    ----------
    uv : ndarray, shape (k, 2)
        Sub-pixel centres (u, v) = (column, row), px.
    strength : ndarray, shape (k,)
        Peak response in units of the local speckle response's robust spread (a z-score).
    sigma : ndarray, shape (k,)
        Scale (Gaussian sigma, px) at which the blob responds most.
    """

    uv: np.ndarray
    strength: np.ndarray
    sigma: np.ndarray


def _robust_band_spread(resp: np.ndarray, valid: np.ndarray, n_bands: int, floor: float) -> np.ndarray:
    """Per-row robust spread (1.4826 x MAD) of ``resp`` over ``valid``, from row bands, at
    least ``floor`` (so that a flat image, whose response is rounding noise, has no blobs)."""
    H = resp.shape[0]
    edges = np.linspace(0, H, n_bands + 1).astype(int)
    centres, spreads = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        vals = resp[a:b][valid[a:b]]
        if vals.size < 50:
            continue
        med = np.median(vals)
        spreads.append(max(1.4826 * np.median(np.abs(vals - med)), floor))
        centres.append(0.5 * (a + b - 1))
    if not spreads:
        vals = resp[valid] if valid.any() else resp.ravel()
        return np.full(H, max(1.4826 * np.median(np.abs(vals - np.median(vals))), floor))
    return np.interp(np.arange(H), centres, spreads)


def _peak_subpixel(resp: np.ndarray, u: int, v: int) -> tuple[float, float]:
    """Sub-pixel maximum of a response map near integer (u, v): climb to the local maximum,
    then fit a 2D quadratic to its 3x3 neighbourhood (separable parabolas if that fit is not
    a maximum)."""
    H, W = resp.shape
    for _ in range(10):
        a0, a1, b0, b1 = max(v - 1, 0), min(v + 2, H), max(u - 1, 0), min(u + 2, W)
        win = resp[a0:a1, b0:b1]
        dv, du = np.unravel_index(int(np.argmax(win)), win.shape)
        nv, nu = a0 + int(dv), b0 + int(du)
        if (nv, nu) == (v, u):
            break
        v, u = nv, nu
    if not (1 <= u < W - 1 and 1 <= v < H - 1):
        return float(u), float(v)
    n = resp[v - 1 : v + 2, u - 1 : u + 2]
    gu = 0.5 * (n[1, 2] - n[1, 0])
    gv = 0.5 * (n[2, 1] - n[0, 1])
    huu = n[1, 2] - 2 * n[1, 1] + n[1, 0]
    hvv = n[2, 1] - 2 * n[1, 1] + n[0, 1]
    huv = 0.25 * (n[2, 2] - n[2, 0] - n[0, 2] + n[0, 0])
    det = huu * hvv - huv**2
    if huu < 0 and det > 0:
        du = -(hvv * gu - huv * gv) / det
        dv = -(huu * gv - huv * gu) / det
    else:
        du = -gu / huu if huu < 0 else 0.0
        dv = -gv / hvv if hvv < 0 else 0.0
    du, dv = float(np.clip(du, -1.0, 1.0)), float(np.clip(dv, -1.0, 1.0))
    return u + du, v + dv


def detect_blobs(
    image,
    mask=None,
    *,
    sigmas=None,
    threshold: float = 8.0,
    max_blobs: int = 50,
    n_bands: int = 8,
    decompress_db: float | None = 50.0,
) -> Blobs:
    """Bright compact blobs on a B-mode image.

    Parameters
    ----------
    image : ndarray, shape (H, W)
        B-mode frame (any numeric dtype; uint8 usual).
    mask : ndarray, shape (H, W), optional
        Nonzero inside the imaged fan. Blobs are searched inside it, away from its edge.
    sigmas : sequence of float, optional
        Scales (px) of the Laplacian of Gaussian; default 1.5 ... 8 px, geometric, 8 levels.
    threshold : float
        Minimum strength: the scale-normalised LoG response over the robust spread of that
        response on the same depth band (speckle sets the spread; a wire is far above it).
    max_blobs : int
        Keep at most this many, strongest first.
    n_bands : int
        Number of horizontal (depth) bands for the noise normalisation.
    decompress_db : float or None
        Undo the display's log compression first, taking the 0..255 grey range as this many
        dB of echo amplitude (``amplitude = 10**(grey/255 * decompress_db/20)``). In the log
        domain a wire 25 dB above the speckle is only ~2x its grey level and its LoG response
        barely clears the speckle's; in amplitude it is far above (on synthetic speckle the
        weakest wire's z-score goes from ~3.5 to ~11 while the speckle's maximum stays ~5-6).
        None works on the grey levels as they are.

    Returns
    -------
    Blobs
        ``uv`` (k, 2) sub-pixel centres, ``strength`` (k,), ``sigma`` (k,), strongest first.
    """
    from scipy import ndimage as ndi

    img = np.asarray(image, dtype=float)
    if img.ndim != 2:
        raise ValueError(f"detect_blobs: expected a (H, W) image, got shape {img.shape}")
    H, W = img.shape
    valid = np.ones((H, W), bool) if mask is None else np.asarray(mask) != 0
    if valid.shape != (H, W):
        raise ValueError(f"detect_blobs: mask shape {valid.shape} != image shape {(H, W)}")
    if sigmas is None:
        sigmas = np.geomspace(1.5, 8.0, 8)
    sigmas = np.asarray(sorted(float(s) for s in sigmas))
    if decompress_db is not None:
        img = np.exp(img * (float(decompress_db) / 255.0 / 20.0 * np.log(10.0)))
    # Outside the fan, fill with the fan's median so its edge does not look like a blob.
    # The median is subtracted so that the LoG's truncated kernel (sum ~1e-4, not 0) adds no
    # response on flat regions and image borders.
    fill = np.median(img[valid]) if valid.any() else 0.0
    work = np.where(valid, img, fill) - fill
    floor = 1e-6 * (float(np.abs(work).max()) + 1e-12)
    z = np.empty((len(sigmas), H, W))
    responses = []
    for k, s in enumerate(sigmas):
        resp = -(s**2) * ndi.gaussian_laplace(work, s)
        responses.append(resp)
        inner = ndi.binary_erosion(valid, iterations=int(np.ceil(2 * s))) if mask is not None else valid
        spread = _robust_band_spread(resp, inner if inner.any() else valid, n_bands, floor)
        zk = resp / spread[:, None]
        zk[~inner] = -np.inf
        z[k] = zk
    best = z.max(axis=0)
    arg = z.argmax(axis=0)
    size = 2 * int(np.ceil(sigmas[0])) + 1
    peaks = (best == ndi.maximum_filter(best, size=size, mode="constant", cval=-np.inf)) & (best >= threshold)
    vs, us = np.nonzero(peaks)
    order = np.argsort(-best[vs, us], kind="stable")
    vs, us = vs[order], us[order]
    kept: list[tuple[float, float, float, float]] = []
    for v, u in zip(vs, us):
        k = int(arg[v, u])
        s = sigmas[k]
        if any((u - ku) ** 2 + (v - kv) ** 2 < (2.0 * max(s, ks)) ** 2 for ku, kv, _, ks in kept):
            continue  # non-maximum suppression across scales
        cu, cv = _peak_subpixel(responses[k], int(u), int(v))
        kept.append((cu, cv, float(best[v, u]), float(s)))
        if len(kept) >= max_blobs:
            break
    if not kept:
        return Blobs(np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    a = np.array(kept)
    return Blobs(a[:, :2], a[:, 2], a[:, 3])
