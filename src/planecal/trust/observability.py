"""Observability: which directions of the calibration the measurements determine.

The information matrix ``J^T J / sigma^2`` of the refinement (noise-only) is analysed in the
metric of mapped points (:mod:`planecal.trust.metric`): the generalised eigenvectors of
``(J^T J / sigma^2, M)`` are the independent directions of the calibration, each with the RMS
mapped-point standard deviation (mm) it leaves, and each is put in words. A direction whose
*noise-only* standard deviation exceeds the tolerance (default 1 mm) is **not determined**:
even the optimistic noise model cannot fix it to the tolerance; :func:`raise_if_degenerate`
refuses the calibration. A direction whose misfit-aware (jackknife) standard deviation exceeds
the tolerance is **poorly determined**: a warning with the standard deviation and the motion
that fixes it.
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import DegenerateConfigurationError, InsufficientMeasurementsError, PoorlyDeterminedError
from planecal.estimation.line_moments import LineMoments, line_terms, total_blocks
from planecal.trust.conditions import advice, classify
from planecal.trust.directions import describe_direction, directions
from planecal.trust.metric import mapping_metric
from planecal.trust.options import TOLERANCE_MM


def information(cal: Calibration, planes, points, *, moments: LineMoments | None = None):
    """``J^T J`` (8, 8) over (delta, t, ax, ay), the number of points and the cost at ``cal``.

    From the lines' point moments (:mod:`planecal.estimation.line_moments`; ``moments`` when the
    caller has them): the refinement's ``J^T J`` and sum of squares without a pass over the points.

    Raises
    ------
    InsufficientMeasurementsError
        No usable measurement (as :func:`planecal.estimation.refine.stack_lines`).
    """
    lm = moments if moments is not None else LineMoments.from_points(planes, points)
    if len(lm) == 0:
        raise InsufficientMeasurementsError("refine: no measurements")
    cost, _, H = total_blocks(lm, line_terms(cal, lm))
    return H, lm.n_points, cost


def observability(cal: Calibration, info: np.ndarray, grid, checks: dict, planes, *,
                  tolerance_mm: float = TOLERANCE_MM, jackknife_cov_local=None) -> dict:
    """Directions of the calibration, their predicted mapped-point std, words and status.

    Parameters
    ----------
    info : (8, 8)
        Noise-only information matrix ``J^T J / sigma^2`` over (delta, t, ax, ay).
    jackknife_cov_local : (8, 8), optional
        Misfit-aware covariance over (delta, t, ax, ay): its own worst directions
        (``misfit_directions``) decide "poorly determined".

    Returns
    -------
    dict
        ``condition`` (ratio of the largest to the smallest direction std), ``tolerance_mm``,
        ``directions`` (of the noise-only information, worst first: ``std_mm``, ``status``
        "not determined" / "determined"; the worst and every undetermined one also ``text``,
        ``parts``, ``cause``, ``match``, ``problem``, ``advice``), ``misfit_directions`` (the
        same for the jackknife covariance, status "poorly determined" / "determined"; None
        without it), ``parameters`` (per-parameter noise-only std and the mapped-point mm a
        1-sigma change of it alone moves).
    """
    M = mapping_metric(cal, grid)
    std, V = directions(info, M)
    bad = ~(std <= tolerance_mm)
    out = []
    for k in range(8):
        p = V[:, k]
        entry = {"std_mm": float(std[k]) if np.isfinite(std[k]) else None,
                 "status": "not determined" if bad[k] else "determined"}
        if bad[k] or k == 0:
            entry.update(_explain(cal, V[:, bad] if bad[k] else p, p, grid, checks, planes, M, tolerance_mm))
        out.append(entry)
    misfit = None
    if jackknife_cov_local is not None:
        misfit = misfit_directions(cal, jackknife_cov_local, grid, checks, planes, tolerance_mm=tolerance_mm, metric=M)
    finite = std[np.isfinite(std)]
    cond = float(finite.max() / finite.min()) if len(finite) == 8 and finite.min() > 0 else None
    try:
        cov = np.linalg.inv(info)
        pstd = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        pstd = np.full(8, np.inf)
    Gcol = np.sqrt(np.diag(M))  # mm of mapped-point RMS per unit of each parameter
    names = ("d_rx", "d_ry", "d_rz", "tx", "ty", "tz", "ax", "ay")
    params = {nm: {"std": float(s) if np.isfinite(s) else None,
                   "mapped_mm": float(s * g) if np.isfinite(s) else None} for nm, s, g in zip(names, pstd, Gcol)}
    return {"condition": cond, "tolerance_mm": float(tolerance_mm), "directions": out,
            "misfit_directions": misfit, "parameters": params}


def misfit_directions(cal: Calibration, cov_local, grid, checks: dict, planes, *, tolerance_mm: float = TOLERANCE_MM,
                      metric=None) -> list:
    """The misfit-aware covariance's own worst directions (``misfit_directions`` of
    :func:`observability`): ``eig(L^T C L)``, ``M = L L^T`` the mapped-point metric (``metric``
    when the caller has it), ``p = L^-T w``; status "poorly determined" above the tolerance."""
    M = metric if metric is not None else mapping_metric(cal, grid)
    L = np.linalg.cholesky(M)
    lam, W = np.linalg.eigh(L.T @ np.asarray(cov_local, float) @ L)
    out = []
    for k in np.argsort(lam)[::-1]:
        s = float(np.sqrt(max(lam[k], 0.0)))
        entry = {"std_mm": round(s, 5), "status": "poorly determined" if s > tolerance_mm else "determined"}
        if entry["status"] != "determined" or not out:
            p = np.linalg.solve(L.T, W[:, k])
            entry.update(_explain(cal, p, p, grid, checks, planes, M, tolerance_mm))
        out.append(entry)
    return out


def _explain(cal, subspace, p, grid, checks, planes, M, tolerance_mm=TOLERANCE_MM) -> dict:
    e = describe_direction(cal, p, grid)
    cause, cos = classify(cal, subspace, checks, planes, M, tolerance_mm)
    problem, remedy = advice(cause)
    e.update(cause=cause, match=cos, problem=problem, advice=remedy)
    return e


def raise_if_degenerate(obs: dict, where: str) -> None:
    """Refuse a calibration with a direction that is not determined.

    Raises
    ------
    DegenerateConfigurationError
        :class:`~planecal.errors.PoorlyDeterminedError` when every such direction has a
        bounded std (above the tolerance), the base class when one is unbounded. Naming
        ``where`` (sequence and frames), the motion problem, the undetermined
        direction in words with its predicted std, and the motion that fixes it.
    """
    bad = [d for d in obs["directions"] if d["status"] == "not determined"]
    if not bad:
        return
    d = bad[0]
    std = "unbounded" if d["std_mm"] is None else f"{d['std_mm']:.3g} mm"
    # a bounded std above the tolerance is a refusal by the tolerance, not an exact degeneracy
    exact = any(b["std_mm"] is None for b in bad)
    raise (DegenerateConfigurationError if exact else PoorlyDeterminedError)(
        f"{where}: the measurements do not determine the calibration: {d['problem']}. "
        f"{len(bad)} of 8 directions are not determined to {obs['tolerance_mm']:g} mm even by the noise-only "
        f"model; the worst, {d['text'] or 'a combination of parameters'}, has a mapped-point std of {std}. "
        f"Remedy: {d['advice']}"
    )
