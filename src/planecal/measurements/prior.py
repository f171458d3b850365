"""The physics prior on line candidates: the phantom's surface is the first strong echo.

Along each scan line a plane phantom shows its surface first; what lies behind it on the
same scan lines and nearly parallel to it is an echo of that surface: the back face of a
plate (its thickness times ``c_scanner / c_plate`` below the front face, 8 mm of PMMA at
2730 m/s shows at 4.5 mm) or a reverberation between the probe face and the surface (at 2x
and 3x the face-to-surface range). Such echoes form a second, fully consistent 8-DOF model,
often with a *lower* MSAC cost than the surface (a back face is a clean specular line), so
RANSAC alone cannot tell them apart.

A candidate ``b`` is **shadowed** by a candidate ``a`` of the same frame when

- ``a`` and ``b`` are near-parallel (image angle at most ``max_angle_deg``),
- ``a`` covers at least ``min_overlap`` of ``b``'s scan lines,
- on those scan lines ``b`` lies behind ``a`` by a gap in the window
  ``[min_gap_mm, max_gap_mm + (reverberation_order - 1) * depth_a]`` (median over the shared
  scan lines; ``depth_a`` is ``a``'s range below the probe face), and
- ``a`` is a strong echo: its score is at least ``min_strength_ratio`` times ``b``'s.

Scan lines come from :func:`planecal.scan_geometry.estimate_scan_geometry` on the fan mask:
rays from the virtual apex (curvilinear probe) or image columns (linear probe). Shadowed
candidates are **demoted**, not deleted: minimal samples never draw them, but they are
still scored, so a true surface wrongly shadowed in a few frames (by a spurious line above
it) still supports the calibration there. The competing-model check
(:mod:`planecal.estimation.competing`) looks at what the demotion left consistent.
"""

from __future__ import annotations

import numpy as np

from planecal.options import Options, section
from planecal.scan_geometry import ScanGeometry

_SAMPLES = 17  # points per candidate at which ranges along the scan lines are compared


@section("candidate_prior")
class PriorOptions(Options):
    """Parameters of the prior (config section ``candidate_prior``; defaults from the schema).

    Attributes
    ----------
    enabled : bool
    max_angle_deg : float
        Largest image angle between a candidate and the echo it shadows. Measured on the
        default simulated session: back faces within 0.3 deg of the surface, the (curved)
        reverberations within 5.1 deg; 8 deg leaves a margin and stays far below the
        18-32 deg between the facets of the multi-plane phantom.
    min_overlap : float
        Fraction of the shadowed candidate's scan lines the shadowing one must cover.
    min_gap_mm : float
        Smallest gap (displayed mm along the scan line): below it two candidates are one
        echo (split or doubled detections, within the RANSAC threshold of 4 px = 1.2 mm).
    max_gap_mm : float
        Largest gap for a back face: 8 mm covers plates up to 14 mm of PMMA (4.5 mm shown
        for the 8 mm plate of the simulator and of typical floor phantoms).
    reverberation_order : int
        Reverberations up to this multiple of the face-to-surface range are covered (the
        simulator and real tanks show the 2x and 3x ones); 1 covers back faces only.
    min_strength_ratio : float
        The shadowing candidate's score at least this fraction of the shadowed one's: a
        faint speckle line above a strong surface does not hide it. Back faces are often the
        brighter, cleaner line, so the ratio is well below 1.
    """

    enabled: bool
    max_angle_deg: float
    min_overlap: float
    min_gap_mm: float
    max_gap_mm: float
    reverberation_order: int
    min_strength_ratio: float


def shadowing(segments, scores, geometry: ScanGeometry, params: PriorOptions | None = None):
    """Which candidates of one frame lie behind a near-parallel, stronger-enough candidate.

    Parameters
    ----------
    segments : array_like, shape (C, 2, 2)
        Candidate end points, px.
    scores : array_like, shape (C,)
        Candidate strengths (the segmentation's scores).
    geometry : ScanGeometry
    params : PriorOptions, optional

    Returns
    -------
    shadow_of : ndarray of int, shape (C,)
        Index of the candidate that shadows each one (the shallowest if several), -1 if none.
    gap_mm : ndarray, shape (C,)
        Median gap behind that candidate along the shared scan lines, mm (NaN if none).
    """
    p = params or PriorOptions()
    S = np.asarray(segments, float).reshape(-1, 2, 2)
    w = np.asarray(scores, float).reshape(-1)
    C = len(S)
    shadow_of = np.full(C, -1)
    gap = np.full(C, np.nan)
    if C < 2 or not p.enabled:
        return shadow_of, gap
    t = np.linspace(0.0, 1.0, _SAMPLES)[:, None]
    lat, rng_ = [], []
    for seg in S:
        la, ra = geometry.scan_coordinates(seg[0] + t * (seg[1] - seg[0]))
        lat.append(la)
        rng_.append(ra)
    d = S[:, 1] - S[:, 0]
    ang = np.arctan2(d[:, 1], d[:, 0])
    face = geometry.face_range
    best_depth = np.full(C, np.inf)
    for b in range(C):
        for a in range(C):
            if a == b:
                continue
            dang = abs((ang[a] - ang[b] + np.pi / 2) % np.pi - np.pi / 2)
            if np.degrees(dang) > p.max_angle_deg or w[a] < p.min_strength_ratio * w[b]:
                continue
            lo, hi = np.min(lat[a]), np.max(lat[a])
            covered = (lat[b] >= lo) & (lat[b] <= hi)
            if covered.mean() < p.min_overlap:
                continue
            ra = geometry.range_on_line(S[a], lat[b][covered])
            ok = np.isfinite(ra)
            if not ok.any():
                continue
            g = float(np.median(rng_[b][covered][ok] - ra[ok]))
            depth_a = float(np.median(ra[ok])) - face
            upper = p.max_gap_mm + max(p.reverberation_order - 1, 0) * max(depth_a, 0.0)
            if p.min_gap_mm <= g <= upper and depth_a < best_depth[b]:
                shadow_of[b], gap[b], best_depth[b] = a, g, depth_a
    return shadow_of, gap


def sequence_geometry(ds, sequence: str) -> ScanGeometry:
    """The scan geometry of a dataset's images: from its fan mask, or else from the fan the frames
    of ``sequence`` outline (:func:`planecal.scan_geometry.fan_from_images`: a linear probe with its
    face at the top edge when they outline none, an image filled edge to edge or a clipped one)."""
    from planecal.dataset.frames import ultrasound_frames, ultrasound_mask
    from planecal.scan_geometry import estimate_scan_geometry, fan_from_images

    spacing = ds.ultrasound.nominal_spacing_mm
    mask = ultrasound_mask(ds)
    if mask is not None and np.any(mask):
        return estimate_scan_geometry(mask, spacing)
    return fan_from_images((img for _, img in ultrasound_frames(ds, sequence)), spacing)
