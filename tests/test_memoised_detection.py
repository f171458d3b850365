"""The suite's memoised segmentation and board detection (tests/conftest.py) give what the
detectors give: the modules that use them test the same thing, without segmenting or tracking
the same frames again."""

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


def test_memoised_board_detection_equals_the_detector_and_is_a_copy(memoised_board_detection, tiny_session):
    import cv2

    import planecal.tracking.driver as driver
    import planecal.tracking.intrinsics as intrinsics
    from planecal.dataset import load
    from planecal.tracking.board import find_board as detector

    ds = load(tiny_session)
    img = cv2.imread(str(ds.phantoms["floor"].pose_image), cv2.IMREAD_UNCHANGED)
    board = ds.markers["floor"]
    truth, why = detector(img, board)
    assert truth is not None and why == "", "the session's floor marker image shows its board"
    assert intrinsics.find_board is driver.find_board  # both callers in the library go through it
    first, reason = driver.find_board(img, board)
    n = len(memoised_board_detection)
    again, _ = driver.find_board(img.copy(), board)  # equal pixels, another array: the same entry
    assert len(memoised_board_detection) == n and reason == ""
    assert np.array_equal(first, truth) and np.array_equal(again, truth)
    first[:] = 0  # a caller changing its corners does not change the next caller's
    assert np.array_equal(driver.find_board(img, board)[0], truth)
    # a board that is not in the image: the detector's refusal, as another entry (the fast search
    # alone: the exhaustive one would only take longer to refuse)
    other = type(board)(rows=board.rows + 2, columns=board.columns + 2, square_mm=board.square_mm)
    got, reason = driver.find_board(img, other, exhaustive=False)
    assert got is None and reason == detector(img, other, exhaustive=False)[1] != ""
    assert len(memoised_board_detection) == n + 1
