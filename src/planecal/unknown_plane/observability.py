"""Which of the 11 unknown-plane parameters the data determine, from the LM information matrix.

The information matrix ``J^T J`` (local increments, px^-2) is scaled to unit diagonal (so
that parameters of different units compare) and decomposed; an eigenvalue near zero relative
to the largest is a combination of parameters the data cannot tell apart, named here by its
largest components (see ``docs/unknown_plane.md`` for the motions that cause each).
"""

from __future__ import annotations

import numpy as np

from planecal.errors import DegenerateConfigurationError
from planecal.options import schema_default
from planecal.unknown_plane.model import PARAM_NAMES

# Refuse below MIN_EIGEN_RATIO (smallest / largest eigenvalue of the unit-diagonal
# information matrix), warn below WEAK_EIGEN_RATIO. Measured on simulated sessions
# (bench.problems.unknown_plane_session, 40 frames, 0.3 px; docs/unknown_plane.md): exact
# degenerate motions give 0, freehand tilts of +-1 deg 2e-10, +-5 deg 2e-7, +-10 deg 3e-6,
# +-25 deg 1.5e-4; the PLUS single-wall recording (RMS tilts 7, 2.3, 1.2 deg) 9e-8.
MIN_EIGEN_RATIO = 1e-9
WEAK_EIGEN_RATIO = 1e-6

DESCRIPTION = {
    "rx": "calibration rotation about the marker x axis",
    "ry": "calibration rotation about the marker y axis",
    "rz": "calibration rotation about the marker z axis",
    "tx": "calibration translation x", "ty": "calibration translation y", "tz": "calibration translation z",
    "ax": "lateral pixel scale", "ay": "axial pixel scale",
    "plane_tilt_1": "plane normal tilt 1", "plane_tilt_2": "plane normal tilt 2", "plane_d": "plane offset d",
}

ADVICE = ("record frames that also tilt the probe about two different axes parallel to the plane "
          "(rock it sideways and front-to-back by 15-30 degrees), at several heights above the plane, "
          "not only slides along it or turns about its normal")


def observability(information, names=PARAM_NAMES) -> dict:
    """Eigen-analysis of the scaled information matrix.

    Parameters
    ----------
    information : (P, P)
        ``J^T J`` at the solution.

    Returns
    -------
    dict
        ``min_eigen_ratio`` (smallest / largest eigenvalue), ``eigen_ratios`` (all, ascending),
        ``weakest_direction`` (``{name: coefficient}`` of the unit-diagonal eigenvector, the
        components above 0.2), ``determined`` (ratio >= :data:`MIN_EIGEN_RATIO`), ``weak``
        (ratio < :data:`WEAK_EIGEN_RATIO`: determined, but that combination is the least
        certain by far; the jackknife says by how much), the two thresholds.
    """
    H = np.asarray(information, float)
    dsq = np.sqrt(np.maximum(np.diag(H), 1e-300))
    C = H / np.outer(dsq, dsq)
    ev, V = np.linalg.eigh(C)
    ratio = float(max(ev[0], 0.0) / ev[-1]) if ev[-1] > 0 else 0.0
    v = V[:, 0] * np.sign(V[np.argmax(np.abs(V[:, 0])), 0])
    weak = {names[k]: round(float(v[k]), 3) for k in np.argsort(-np.abs(v)) if abs(v[k]) > 0.2}
    return {
        "min_eigen_ratio": ratio,
        "eigen_ratios": [float(max(e, 0.0) / ev[-1]) for e in ev],
        "weakest_direction": weak,
        "determined": bool(ratio >= MIN_EIGEN_RATIO),
        "weak": bool(ratio < WEAK_EIGEN_RATIO),
        "threshold": MIN_EIGEN_RATIO,
        "weak_threshold": WEAK_EIGEN_RATIO,
    }


def describe(weak: dict) -> str:
    """``"0.71 tz (calibration translation z) + 0.70 plane_d (plane offset d)"``."""
    return " + ".join(f"{c:+.2f} {k} ({DESCRIPTION.get(k, k)})" for k, c in weak.items())


def require_determined(obs: dict, where: str = "unknown-plane calibration") -> None:
    """Raise :class:`DegenerateConfigurationError` naming the undetermined direction."""
    if not obs["determined"]:
        raise DegenerateConfigurationError(
            f"{where}: the frames do not determine the plane and the calibration jointly: the "
            f"combination {describe(obs['weakest_direction'])} is undetermined (information eigenvalue ratio "
            f"{obs['min_eigen_ratio']:.1e} < {obs['threshold']:.0e}); {ADVICE}")


def weak_warning(obs: dict) -> str | None:
    """A warning for a determined but weakly determined combination, or None."""
    if not obs["weak"] or not obs["determined"]:
        return None
    return (f"weakly determined: {describe(obs['weakest_direction'])} (information eigenvalue ratio "
            f"{obs['min_eigen_ratio']:.1e} < {obs['weak_threshold']:.0e}); see the jackknife standard "
            f"deviations; to strengthen it {ADVICE}")


# Refuse when the frame jackknife puts the reconstructed points' standard deviation above this
# (mm, RMS over a 5 x 5 grid over the image). The eigenvalue ratio is scale-free but is
# evaluated at the estimate: on an exactly degenerate motion (one-axis tilts plus turns about
# the normal) the estimate slides along the undetermined family and the ratio there was 1.8e-9,
# above MIN_EIGEN_RATIO, while the jackknife gave 239 mm (docs/unknown_plane.md). Measured:
# simulated freehand 0.06-0.15 mm, the PLUS single-wall recording 2.2 mm.
MAX_POINT_STD_MM = schema_default("unknown_plane", "max_point_std_mm")


def require_repeatable(point_std_mm: float, obs: dict, max_point_std_mm: float = MAX_POINT_STD_MM,
                       where: str = "unknown-plane calibration") -> None:
    """Raise :class:`DegenerateConfigurationError` when the jackknife point spread is too large."""
    if point_std_mm > max_point_std_mm:
        raise DegenerateConfigurationError(
            f"{where}: the frames do not determine the calibration: leaving out single frames moves the "
            f"reconstructed points by {point_std_mm:.1f} mm (jackknife standard deviation, floored by what the motion allows; "
            f"RMS over the image; "
            f"limit {max_point_std_mm:g} mm); the least determined combination is "
            f"{describe(obs['weakest_direction'])}; {ADVICE}")
