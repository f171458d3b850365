"""The plane-echo detector's inner loops compiled (numba, optional).

The array code stays the reference (and the path with ``PLANECAL_COMPILED=0``): the sub-pixel
echo points (:func:`planecal.segmentation.subpixel.echo_points`), the robust line fit
(:func:`planecal.segmentation.fitting.fit_line_robust`), PEARL's re-labelling, label deletion and
re-fitting (:func:`planecal.segmentation.pearl.pearl`) and the ridge points' per-pixel tests
(:func:`planecal.segmentation.enhance.ridge_points`). Each is written as loops over the pixels or
points (:mod:`~planecal.segmentation.kernel_lines`, :mod:`~planecal.segmentation.kernel_pearl`,
:mod:`~planecal.segmentation.kernel_pixels`; re-exported here, the name the callers use), the
same steps with the same tests and tolerances; the array code spends most
of a frame's 40 ms in the per-call overhead of some 3,000 numpy calls on arrays of a few hundred
elements. The results equal the array code's to rounding (sums in another order); the test suite
checks them against it.

Compiled with ``cache=True`` under the machine-wide lock of the other kernels
(:func:`planecal.solvers.batch_kernel.load_or_defer`), as three kernel sets (:data:`PARTS`).
"""

from __future__ import annotations

import os

import numpy as np

from planecal.segmentation.kernel_lines import (  # noqa: F401  (re-exported: kernels.X is what the callers use)
    echo_points,
    refine_line,
    robust_line,
    tls_line,
)
from planecal.segmentation.kernel_pearl import neighbour_graph, pearl_fit  # noqa: F401
from planecal.segmentation.kernel_pixels import (  # noqa: F401
    fill_outside,
    hough_withdraw,
    mad_std,
    masked_mad_std,
    ridge_flank,
    ridge_measure,
    ridge_nms,
)

try:
    import numba  # noqa: F401
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

#: Whether the compiled loops can be used.
AVAILABLE = numba is not None
#: Whether the detector uses them by default (numba installed and ``PLANECAL_COMPILED`` not "0").
COMPILED = AVAILABLE and os.environ.get("PLANECAL_COMPILED", "1") != "0"


def load() -> None:
    """Load the compiled loops now (from numba's cache; compiling them the first time on a machine)."""
    for _, part in PARTS:
        part()


def _load_lines() -> None:
    P = np.array([[0.0, 0.0], [1.0, 0.1], [2.0, -0.1], [3.0, 0.0]])
    w = np.ones(4)
    out = np.empty(3)
    tls_line(P, w, out)
    robust_line(P, w, out.copy(), 2.5, 6, out)
    img = np.zeros((8, 8), np.float32)
    msk = np.ones((8, 8), np.bool_)
    echo_points(img, msk, False, 0.0, 1.0, -4.0, 0, 7, 2, 1.0, 2.5, np.empty((8, 2)), np.empty(8))
    refine_line(img, msk, 1.0, np.array([0.0, 1.0, -4.0]), -8.0, 8.0, 2.0, 2.5, 2.5, 40.0, np.empty((9, 2)), np.empty(9),
                np.empty(3), np.empty((2, 2)))


def _load_pearl() -> None:
    P = np.array([[0.0, 0.0], [1.0, 0.1], [2.0, -0.1], [3.0, 0.0]])
    w = np.ones(4)
    pairs = neighbour_graph(np.rint(P).astype(np.int64), 2)
    K = 1
    pearl_fit(P, w, np.array([[0.0, 1.0, 0.0]]), 1.5, 9.0, 30.0, np.full(4, 0.5 * np.pi), True, 0.2, 0.5, pairs,
              np.zeros(4, np.int64), 3, np.empty((K, 3)), np.empty(4, np.int64), np.empty(3 * 3 + 1))


def _load_pixels() -> None:
    img = np.zeros((8, 8), np.float32)
    msk = np.ones((8, 8), np.bool_)
    cand = np.empty(64, np.int64)
    ridge_measure(img, img, img, msk, np.float32(1.0), np.float32(0.5), np.empty((8, 8), np.float32), cand)
    z = np.zeros(1, np.int64)
    ridge_nms(np.empty((8, 8), np.float32), z, z, z, z)
    hough_withdraw(np.zeros(4), np.zeros((1, 2), np.int64), np.ones(1), np.ones(1, np.bool_), np.zeros(4))
    mad_std(np.arange(5, dtype=np.float32))
    masked_mad_std(img, img, np.arange(4))
    fill_outside(np.zeros((8, 8), np.uint8), msk, np.float32(1.0), np.empty((8, 8), np.float32))
    z1 = np.zeros(1, np.float32)
    ridge_flank(img, z, z, z1, z1, 1.0, np.float32(1.0), np.float32(2.5), np.empty(1, np.float32))


#: The loops' kernel sets, each compiled under its own machine-wide lock, the longest to compile
#: first: on a fresh install two processes that import them at once compile different sets.
PARTS = (("segmentation_lines", _load_lines), ("segmentation_pearl", _load_pearl), ("segmentation_pixels", _load_pixels))


if COMPILED:  # loaded at import, as the other kernels: no frame pays the load
    from planecal.solvers.batch_kernel import load_deferred, load_or_defer

    for _name, _part in PARTS:
        load_or_defer(_name, _part)
    load_deferred()
