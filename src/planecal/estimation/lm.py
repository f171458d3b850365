"""One damped Levenberg-Marquardt iteration, shared by the 8-parameter refinement
(:mod:`planecal.estimation.refine`) and the unknown-plane refinement (:mod:`planecal.unknown_plane.refine`).

Each caller keeps its own parametrisation (how a step is applied, which steps are
infeasible); this module owns only the damping schedule.
"""

from __future__ import annotations

import numpy as np


def lm_iteration(JtJ, g, cost: float, lam: float, trial, *, diag_floor, lam_floor: float, tries: int = 20):
    """Search the damping for a step that does not increase the cost.

    Parameters
    ----------
    JtJ : ndarray, shape (P, P)
        Gauss-Newton normal matrix at the current estimate.
    g : ndarray, shape (P,)
        Gradient ``J^T r``.
    cost : float
        Current sum of squared residuals.
    lam : float
        Current damping; the augmented matrix is ``JtJ + lam diag(max(diag(JtJ), diag_floor))``.
    trial : callable
        ``trial(step) -> (payload, cost) or None``: the new estimate and its cost for a step
        (P,), or None when the step is infeasible (for example a non-positive scale).
    diag_floor : float
        Floor of the damping's diagonal.
    lam_floor : float
        Smallest damping after a successful step.
    tries : int
        Damping increases (x10 each) before giving up.

    Returns
    -------
    payload or None
        The accepted estimate, None when no step decreased the cost.
    cost : float
        Its cost (the input cost when none was accepted).
    lam : float
        The damping for the next iteration.
    rel : float
        Relative decrease of the cost (0 when none was accepted).
    """
    for _ in range(tries):
        Aug = JtJ + lam * np.diag(np.maximum(np.diag(JtJ), diag_floor))
        try:
            step = -np.linalg.solve(Aug, g)
        except np.linalg.LinAlgError:
            lam *= 10
            continue
        out = trial(step)
        if out is None:
            lam *= 10
            continue
        payload, cost_n = out
        if np.isfinite(cost_n) and cost_n <= cost:
            return payload, cost_n, max(lam / 10, lam_floor), (cost - cost_n) / max(cost, 1e-300)
        lam *= 10
    return None, cost, lam, 0.0
