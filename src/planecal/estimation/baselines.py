"""Baseline estimators, to compare with the paper's minimal solution inside RANSAC.

- :func:`linear_calibration`: the non-minimal closed form. Every measurement's two end
  points give two equations ``n . (u h1 + v h2 + t) + d = 0`` linear in ``x = (h1, h2, t)``
  (the end-point system of :mod:`planecal.solvers.minimal`, there with 4 measurements); with
  5 or more, ``x`` is their least-squares solution, i.e. the affine map from the image that
  minimises the squared distances (mm) of the mapped end points to their planes. The
  rotation constraint ``h1 . h2 = 0`` is then imposed by taking the nearest valid
  calibration (the polar orthonormal pair of ``h1, h2``, scales ``|h1|, |h2|``, ``t`` as
  solved). No outlier rejection: every measurement given counts.
- :func:`known_scale_solver`: Algorithm 1 with known scales (e.g. the scanner's nominal
  spacing) as a hypothesis generator for :func:`planecal.robust.ransac` (3-frame samples).
- Levenberg-Marquardt from the linear solution is :func:`planecal.refine.refine`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import DegenerateConfigurationError, InsufficientMeasurementsError
from planecal.solvers.common import denormalise, image_normalisation, orthonormal_pair, rotation_from_pair

# |cos| of the angle between the solved h1 and h2 above which the unconstrained fit is
# flagged: a calibration has them orthogonal, so a large angle error means the measurements
# do not agree (outliers) or barely constrain it.
MAX_COSINE = 0.05
# Smallest eigenvalue of the (normalised) normal equations relative to the largest below
# which the 9 unknowns are not determined.
RANK_TOL = 1e-12


@dataclass(frozen=True)
class LinearResult:
    """Outcome of :func:`linear_calibration`.

    Attributes
    ----------
    calibration : Calibration
        The nearest valid calibration to the least-squares solution.
    rms_mm : float
        RMS distance of the end points, mapped by the unconstrained solution, to their planes.
    cosine : float
        Cosine of the angle between the unconstrained ``h1`` and ``h2`` (0 for a calibration).
    n_measurements : int
    warnings : tuple of str
    """

    calibration: Calibration
    rms_mm: float
    cosine: float
    n_measurements: int
    warnings: tuple = ()


def endpoint_normal_equations(planes, segments, centre=(0.0, 0.0), scale: float = 1.0):
    """Normal equations of the end-point system, ``A^T A`` (9, 9) and ``A^T b`` (9,).

    Each end point ``p`` of a segment on plane ``(n, d)`` gives the row ``kron(q, n)`` with
    ``q = ((p - centre) / scale, 1)``, right-hand side ``-d``; the unknowns are
    ``(s h1, s h2, t + H c)`` (``s = scale``, ``c = centre``: the normalisation of
    :func:`planecal.solvers.minimal.endpoint_system`). Built as ``sum kron(q q^T, n n^T)``
    without forming ``A``.

    Parameters
    ----------
    planes : array_like, shape (M, 4)
        Unit-normal planes, marker frame.
    segments : array_like, shape (M, 2, 2)
        End points, px.

    Returns
    -------
    AtA : ndarray, shape (9, 9)
    Atb : ndarray, shape (9,)
    btb : float
        ``b^T b``, for the residual.
    """
    P = np.asarray(planes, dtype=float)
    S = np.asarray(segments, dtype=float)
    q = np.concatenate([(S.reshape(-1, 2) - np.asarray(centre, float)) / float(scale), np.ones((2 * len(S), 1))], axis=1)
    n = np.repeat(P[:, :3], 2, axis=0)
    d = np.repeat(P[:, 3], 2)
    AtA = np.einsum("ka,kb,ki,kj->aibj", q, q, n, n).reshape(9, 9)
    Atb = np.einsum("ka,ki,k->ai", q, n, -d).reshape(9)
    return AtA, Atb, float(d @ d)


def linear_calibration(planes, segments) -> LinearResult:
    """The non-minimal linear calibration from M >= 5 plane-line measurements.

    Parameters
    ----------
    planes : array_like, shape (M, 4)
        Marker-frame plane of each measurement.
    segments : array_like, shape (M, 2, 2)
        Its segment end points, px. Measurements with non-finite values, a zero normal or a
        zero-length segment are left out.

    Returns
    -------
    LinearResult
        With a warning when the unconstrained ``h1, h2`` are far from orthogonal (the
        measurements disagree: outliers, which this estimator does not reject).

    Raises
    ------
    InsufficientMeasurementsError
        Fewer than 5 usable measurements (10 equations for 9 unknowns).
    DegenerateConfigurationError
        The equations do not determine the 9 unknowns (the degenerate motions of the
        paper's section 4.3, or too few distinct measurements).
    """
    P = np.asarray(planes, dtype=float).reshape(-1, 4)
    S = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    if len(P) != len(S):
        raise ValueError(f"linear_calibration: {len(P)} planes but {len(S)} segments")
    norms = np.linalg.norm(P[:, :3], axis=1)
    usable = (np.all(np.isfinite(P), axis=1) & np.all(np.isfinite(S), axis=(1, 2)) & (norms > 1e-12)
              & (np.linalg.norm(S[:, 1] - S[:, 0], axis=1) > 1e-9))
    if usable.sum() < 5:
        raise InsufficientMeasurementsError(
            f"linear calibration: {int(usable.sum())} usable measurements (of {len(P)}); at least 5 are needed "
            "(2 equations each, 9 unknowns)"
        )
    P = P[usable] / norms[usable, None]
    S = S[usable]
    centre, scale = image_normalisation(S)
    AtA, Atb, btb = endpoint_normal_equations(P, S, centre, scale)
    ev = np.linalg.eigvalsh(AtA)
    if not ev[0] > RANK_TOL * ev[-1]:
        raise DegenerateConfigurationError(
            f"linear calibration: the {len(P)} measurements do not determine the 9 linear unknowns "
            f"(eigenvalue ratio {ev[0] / ev[-1]:.1e}); vary the probe's rotation about all three axes and image "
            "different regions of the plane"
        )
    x = np.linalg.solve(AtA, Atb)
    h1, h2, t = denormalise(x, centre, scale)
    cosine = float(h1 @ h2 / (np.linalg.norm(h1) * np.linalg.norm(h2)))
    rms = float(np.sqrt(max(x @ AtA @ x - 2 * x @ Atb + btb, 0.0) / (2 * len(P))))
    r1, r2, ax, ay = orthonormal_pair(h1, h2)
    cal = Calibration(rotation_from_pair(r1, r2), t, (float(ax), float(ay)))
    warnings = ()
    if abs(cosine) > MAX_COSINE:
        warnings = (
            f"the unconstrained linear fit has h1, h2 at {np.degrees(np.arccos(np.clip(cosine, -1, 1))):.1f} deg, not 90: "
            "the measurements disagree (outliers, which this estimator keeps) or barely constrain the calibration; "
            "reject outliers first (RANSAC)",
        )
    return LinearResult(cal, rms, cosine, len(P), warnings)


def known_scale_solver(scale):
    """A batch hypothesis generator for :func:`planecal.robust.ransac` (``sample_size=3``):
    Algorithm 1 with the scales fixed to ``scale`` (ax, ay), up to 8 solutions per sample."""
    from planecal.solvers.known_scale import solve_known_scale_batch

    sc = np.asarray(scale, dtype=float)

    def solve(planes, segments):
        return solve_known_scale_batch(planes, segments, sc)

    return solve
