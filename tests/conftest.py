"""Shared fixtures: a tiny simulated session (made once per test run, shared by the xdist
workers), the segmentation and the board detection memoised for modules that segment or track
the same frames several times, and ``calibration_options`` for tests that build options from
flat keywords."""

from __future__ import annotations

import copy
import fcntl
import hashlib
import logging
import os
from contextlib import contextmanager

import numpy as np
import pytest

# On a fresh clone the workers compile numba's kernels while they collect, each kernel set once
# under a machine-wide lock (planecal.solvers.batch_kernel.load_or_defer). Both would start with
# the minimal solver's and the one that waits for it would wait again for the segmentation's: the
# second worker starts with the water-tank path's instead, so that the two compile different sets.
if os.environ.get("PYTEST_XDIST_WORKER") == "gw1":
    import planecal.unknown_plane.normal_search  # noqa: F401

@pytest.fixture(autouse=True)
def _planecal_logger_restored():
    """The planecal logger as it was before each test: a test that runs the command line in-process
    (``planecal.cli.main``) sets up its handlers on the stderr of the moment, which pytest closes
    after the test, and stops propagation (pytest's caplog then sees nothing in later tests)."""
    logger = logging.getLogger("planecal")
    saved = list(logger.handlers), logger.level, logger.propagate
    yield
    logger.handlers[:] = saved[0]
    logger.setLevel(saved[1])
    logger.propagate = saved[2]


TINY_CONFIG = {
    "session": {"n_intrinsics_images": 6, "n_single_plane": 6, "n_multi_plane": 4, "n_validation": 3, "workers": 2},
}
TINY_SEED = 7


@contextmanager
def _exclusive(lock_file):
    """Hold an exclusive lock on ``lock_file`` (created) for the ``with`` block."""
    with open(lock_file, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def shared_temp_dir(tmp_path_factory):
    """A folder common to every xdist worker of this test run (the base temporary folder
    without ``-n``)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(scope="session")
def tiny_session(tmp_path_factory):
    """Path of a tiny simulated dataset folder (dataset.yaml + ground_truth.yaml + images).

    6 intrinsics images, 6 single-plane, 4 multi-plane and 3 validation frames, seed 7. Made
    by the first worker that asks for it (the others wait on a lock, then reuse it). Treat it
    as read-only: other tests share it.
    """
    from planecal.simulate import simulate_session

    root = shared_temp_dir(tmp_path_factory)
    out = root / "shared" / "sim_tiny"
    with _exclusive(root / "sim_tiny.lock"):
        if not (out / "dataset.yaml").is_file():  # simulate_session writes the folder whole or not at all
            simulate_session(out, seed=TINY_SEED, config=TINY_CONFIG)
    return out


def _array_key(a):
    if a is None:
        return None
    a = np.ascontiguousarray(a)
    return a.shape, a.dtype.str, hashlib.blake2b(a.tobytes(), digest_size=16).hexdigest()


# Kept for the whole run of one xdist worker, so that a module reuses what an earlier one found
# on the same pixels (the tiny session, the vendored recordings). Keyed on pixels and options.
_SEGMENTATION_CACHE: dict = {}
_BOARD_CACHE: dict = {}


@pytest.fixture(scope="module")
def memoised_segmentation():
    """``planecal.segmentation.detect_segments`` memoised on (image, mask, options) while the
    tests of a module run, for modules that calibrate the same frames several times (a
    recording with other lags, another route to the same images).

    The detector is a pure function of these, so the first call of each frame runs it and the
    others get a copy of its result: what is tested does not change, only the repetition goes.
    Every caller in the library looks the function up in ``planecal.segmentation`` when called.
    Not for the segmentation's own tests. Yields the cache (``{key: candidates}``), which the
    modules of one worker share.
    """
    import planecal.segmentation as seg

    real, cache = seg.detect_segments, _SEGMENTATION_CACHE

    def detect_segments(image, mask=None, params=None, **options):
        key = (_array_key(image), _array_key(mask), repr(params), repr(sorted(options.items())))
        if key not in cache:
            cache[key] = real(image, mask, params, **options)
        return copy.deepcopy(cache[key])

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(seg, "detect_segments", detect_segments)
        yield cache


@pytest.fixture(scope="module")
def memoised_board_detection():
    """``planecal.tracking.board.find_board`` memoised on (image, board size, options) for the
    modules that track the same camera images several times (copies of one session with one
    thing changed, the command and the library's route to the same folder).

    Like :func:`memoised_segmentation`: the detector is a pure function of its arguments, the
    first call runs it and the others get a copy. Patched where the tracking looks it up (the
    camera driver and the intrinsics). Not for the tracking's own tests. Yields the cache.
    """
    import planecal.tracking.driver as driver
    import planecal.tracking.intrinsics as intrinsics
    from planecal.tracking.board import find_board as real

    cache = _BOARD_CACHE

    def find_board(image, board, *, exhaustive=True, refine=True):
        key = (_array_key(np.asarray(image)), (board.rows, board.columns), exhaustive, refine)  # square_mm is not used
        if key not in cache:
            cache[key] = real(image, board, exhaustive=exhaustive, refine=refine)
        corners, reason = cache[key]
        return (None if corners is None else corners.copy()), reason

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(driver, "find_board", find_board)
        mp.setattr(intrinsics, "find_board", find_board)
        yield cache


_SECTION_OF = {
    "threshold_px": ("ransac", "threshold_px"), "seed": ("ransac", "seed"), "confidence": ("ransac", "confidence"),
    "min_iterations": ("ransac", "min_iterations"), "max_iterations": ("ransac", "max_iterations"),
    "refine_points": ("refine", "points"), "tolerance_mm": ("diagnostics", "tolerance_mm"),
    "tracking_noise_mm": ("diagnostics", "tracking_noise_mm"), "uncertainty": ("diagnostics", "uncertainty"),
}


def calibration_options(competing=None, **flat):
    """``CalibrationOptions`` from flat test keywords (``threshold_px=3.0, refine_points="endpoints"``,
    ``competing=CompetingOptions(...)``): the schema's defaults for the rest."""
    from planecal.estimation.options import CalibrationOptions

    sections: dict = {}
    for key, value in flat.items():
        sec, name = _SECTION_OF[key]
        sections.setdefault(sec, {})[name] = value
    out = CalibrationOptions().replace(**sections)
    return out if competing is None else out.replace(competing=competing)
