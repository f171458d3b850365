"""Automatic segmentation of the phantom plane's echo in B-mode frames (paper section 5.1).

    from planecal.segmentation import detect_segments
    cands = detect_segments(image, mask=None)   # (H, W) uint8 -> list[Candidate], best first

See :mod:`planecal.segmentation.detect` for the pipeline and
:class:`planecal.segmentation.params.SegmentationOptions` for the options.
"""

from planecal.segmentation.detect import Candidate, detect_segments, detect_segments_debug
from planecal.segmentation.mask import estimate_fan_mask
from planecal.segmentation.params import SegmentationOptions
from planecal.segmentation.pearl import PearlResult, pearl

__all__ = [
    "Candidate",
    "PearlResult",
    "SegmentationOptions",
    "detect_segments",
    "detect_segments_debug",
    "estimate_fan_mask",
    "pearl",
]
