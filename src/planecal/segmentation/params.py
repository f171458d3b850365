"""Parameters of the plane-echo detector.

Lengths are given for a reference image whose shorter side is 480 px and are multiplied by
``scale = min(H, W) / 480`` (clamped to [0.25, 4]) at run time, so that the defaults suit
any image size; see :meth:`SegmentationOptions.scaled`.
"""

from __future__ import annotations

from dataclasses import replace

from planecal.options import Options, section

REFERENCE_SIZE_PX = 480.0


@section("segmentation")
class SegmentationOptions(Options):
    """Options of :func:`planecal.segmentation.detect_segments` (config section ``segmentation``;
    defaults from the configuration schema).

    Attributes marked (px) are in pixels of the 480 px reference size and scale with the image.

    Attributes
    ----------
    ridge_sigmas : tuple of float
        (px) Scales of the Hessian ridge filter; the echo half-thickness range it is tuned
        to. The response is the maximum over scales.
    along_factor : float
        Extra Gaussian smoothing along the image rows before the ridge filter, as a multiple of
        each ridge sigma: averages speckle along the (mostly lateral) echo.
    flank_factor : float
        The flanks tested on either side of a ridge point lie ``flank_factor * sigma`` away
        along the ridge normal; both must be darker than the ridge (rejects step edges).
    min_contrast : float
        A ridge point's contrast over its brighter flank, in units of the image's robust
        noise level, must be at least this.
    max_points : int
        At most this many ridge points (the strongest) enter the Hough transform and PEARL.
    hough_theta_step_deg, hough_rho_step : float
        Accumulator resolution (degrees, px).
    hough_orientation_tol_deg : float
        A ridge point only votes for lines within this angle of its own ridge direction.
    hough_peaks : int
        Number of Hough peaks proposed to PEARL.
    hough_min_rel : float
        A Hough peak must reach this fraction of the highest one.
    pearl_sigma : float
        (px) Inlier noise scale of the PEARL data cost ``(d / pearl_sigma)^2``.
    pearl_outlier_cost : float
        Data cost of the outlier label, in the same unit (a point farther than
        ``sqrt(pearl_outlier_cost) * pearl_sigma`` from every line becomes an outlier).
    pearl_min_length : float
        (px) The label cost equals the data-cost gain of this many perfectly fitting points
        of reference weight: a line supported by fewer is dropped.
    pearl_smoothness : float
        Potts weight on pairs of neighbouring ridge points (Chebyshev distance <= 2 px) with
        different labels; 0 disables the smoothness term.
    pearl_max_iter : int
        Maximum alternations of re-labelling and re-fitting.
    max_gap : float
        (px) Largest gap along a line between supporting points of the same segment.
    subpixel_halfwidth : float
        (px) Smallest half-height of the window, across the line, searched for the echo peak
        in each scan column (row, for steep lines); it grows to 4x the ridge scale of the
        line's points for thick echoes.
    subpixel_smooth : float
        (px) Gaussian sigma of the light smoothing of the image used for the sub-pixel peaks.
    refine_inlier_px : float
        (px) Tukey width of the robust re-fit of the sub-pixel points.
    min_length : float
        (px) A candidate segment must be at least this long.
    min_coverage : float
        Fraction of the scan columns along a candidate that must show a significant peak.
    max_tilt_deg : float
        Candidates more steeply inclined to the image rows are dropped: scan lines run down
        the (MF-oriented) image, within the fan's half-angle of vertical, and a plane's
        specular echo is never along a scan line (what is, is a ring-down streak or a tank
        wall met edge-on).
    occlusion_penalty : float
        The score of a candidate is multiplied by ``1 - occlusion_penalty * f``, ``f`` the
        fraction of its points lying deeper than another candidate in the same scan columns:
        second surfaces and reverberations are always behind the first echo.
    max_candidates : int
        At most this many candidates are returned.
    min_rel_score : float
        Candidates scoring below this fraction of the best one are dropped.
    duplicate_px : float
        (px) Candidates whose lines are within this RMS distance of a better one over the
        overlap of their extents are merged into it.
    mask_threshold : int
        Grey level above which a pixel counts as imaged, for estimating the fan when no mask
        is given.
    mask_min_fraction : float
        If the estimated fan covers less than this fraction of the image, no fan is visible
        (e.g. an anechoic water tank) and the whole image is used.
    """

    ridge_sigmas: tuple
    along_factor: float
    flank_factor: float
    min_contrast: float
    max_points: int
    hough_theta_step_deg: float
    hough_rho_step: float
    hough_orientation_tol_deg: float
    hough_peaks: int
    hough_min_rel: float
    pearl_sigma: float
    pearl_outlier_cost: float
    pearl_min_length: float
    pearl_smoothness: float
    pearl_max_iter: int
    max_gap: float
    subpixel_halfwidth: float
    subpixel_smooth: float
    refine_inlier_px: float
    min_length: float
    min_coverage: float
    max_tilt_deg: float
    occlusion_penalty: float
    max_candidates: int
    min_rel_score: float
    duplicate_px: float
    mask_threshold: int
    mask_min_fraction: float

    _SCALED = (
        "ridge_sigmas", "pearl_sigma", "pearl_min_length", "max_gap", "subpixel_halfwidth",
        "subpixel_smooth", "refine_inlier_px", "min_length", "duplicate_px", "hough_rho_step",
    )

    def scaled(self, shape, factor: float = 1.0) -> SegmentationOptions:
        """A copy with every (px) length multiplied by the scale of an image of ``shape``
        (times ``factor``, e.g. ``1 / q`` for an image reduced q times)."""
        s = image_scale(shape) * factor
        kw = {}
        for name in self._SCALED:
            v = getattr(self, name)
            if name == "hough_rho_step":
                kw[name] = max(1.0, v * s)
            elif isinstance(v, tuple):
                kw[name] = tuple(max(0.6, x * s) for x in v)
            else:
                kw[name] = v * s
        return replace(self, **kw)


def working_factor(shape, target: float = 240.0) -> int:
    """Integer reduction q applied before ridge detection, Hough and PEARL so that the
    working image's shorter side is about ``target`` px or more (sub-pixel localisation
    always uses the full-resolution frame)."""
    return max(1, int(min(shape[:2]) // target))


def image_scale(shape) -> float:
    """``min(H, W) / 480`` clamped to [0.25, 4]."""
    return float(min(max(min(shape[:2]) / REFERENCE_SIZE_PX, 0.25), 4.0))
