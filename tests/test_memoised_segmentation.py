"""The suite's memoised segmentation (tests/conftest.py) gives what the detector gives: the
modules that use it test the same thing, without segmenting the same frames again."""

import numpy as np
import pytest

import planecal.segmentation as seg
from planecal.segmentation.detect import detect_segments as detector


def _frame(offset):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 40, (120, 160)).astype(np.uint8)
    u = np.arange(20, 140)
    v = np.round(60 + offset + 0.1 * (u - 80)).astype(int)
    for dv in (-1, 0, 1):
        img[v + dv, u] = 220 - 60 * abs(dv)
    return img


@pytest.mark.parametrize("offset", [0, 12])
def test_memoised_result_equals_the_detector_and_is_a_copy(memoised_segmentation, offset):
    img = _frame(offset)
    truth = detector(img)
    assert truth, "the synthetic frame has a line to detect"
    first = seg.detect_segments(img)
    n = len(memoised_segmentation)
    again = seg.detect_segments(img.copy())  # equal pixels, another array: the same entry
    assert len(memoised_segmentation) == n
    for got in (first, again):
        assert len(got) == len(truth)
        for a, b in zip(got, truth):
            assert np.array_equal(a.line, b.line) and np.array_equal(a.points, b.points)
            assert (a.score, a.rms_px, a.contrast) == (b.score, b.rms_px, b.contrast)
    first[0].points[:] = 0  # a caller changing its result does not change the next caller's
    assert np.array_equal(seg.detect_segments(img)[0].points, truth[0].points)
    # other options are another entry, with the detector's answer for them
    few = seg.detect_segments(img, max_candidates=1)
    assert len(memoised_segmentation) == n + 1 and len(few) == len(detector(img, max_candidates=1))
