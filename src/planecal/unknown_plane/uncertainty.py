"""Misfit-aware uncertainty of the unknown-plane calibration: the jackknife over frames.

The formal covariance ``sigma^2 (J^T J)^-1`` treats every echo point as an independent
measurement; neighbouring echo points of one line are not (they share the speckle, the
beam thickness and the tracking error of their frame), so it is too small. The delete-one-
frame jackknife takes the frame as the unit: with the replicates ``theta_(k)`` (all frames but
``k``),

    cov_jack = (F - 1) / F  sum_k (theta_(k) - mean)(theta_(k) - mean)^T.

Each replicate is one Gauss-Newton step from the all-frame solution,
``theta_(k) - theta = (H - H_k)^-1 J_k^T r_k`` (``H = J^T J``; ``J_k, r_k`` frame k's rows),
which is the refit to first order: the all-frame solution is already the optimum of the other
frames up to frame k's pull (:func:`jackknife_refits` does the full refits it is checked
against).

What the calibration states (:func:`stated_uncertainty`) is that jackknife raised to what the
motion allows at the frames' per-frame error (:func:`motion_floor`): with few frames the
jackknife can fall far below it along the weak direction. It does not contain errors common to
all frames, nor a wrong choice of candidates; :func:`uncertainty_trust` says when the latter is
in doubt. Coverage against simulated truth: docs/unknown_plane.md ("Uncertainty coverage").
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration
from planecal.errors import PlanecalError
from planecal.estimation.line_moments import line_blocks
from planecal.geometry import left_jacobian_inverse, matrix_to_rotvec, rotvec_to_matrix
from planecal.trust.conditions import LEVER_MM
from planecal.trust.motion import offset_covariance
from planecal.trust.options import TOLERANCE_MM, TRACKING_NOISE_MM
from planecal.unknown_plane.model import PARAM_NAMES, tangent_basis
from planecal.unknown_plane.observability import ADVICE, describe
from planecal.unknown_plane.refine import N_PARAMS, line_moments, plane_terms, refine_unknown_plane


def jackknife_steps(result, poses_per_point, uv, frame_of_point) -> np.ndarray:
    """Replicate offsets (F, 11) in local increments (rotation increment, t, scales, tilts, d),
    one row per frame of ``frame_of_point`` in increasing order.

    Each frame's block ``J_k^T J_k``, ``J_k^T r_k`` comes from its points' moments
    (:func:`planecal.unknown_plane.refine.plane_terms`; :func:`residuals_jacobian` per point
    gives the same to rounding)."""
    cal, pl = result.calibration, result.plane
    frame_of_point = np.asarray(frame_of_point)
    uv = np.asarray(uv, float).reshape(-1, 2)
    order = np.argsort(frame_of_point, kind="stable")
    frames, first, counts = np.unique(frame_of_point[order], return_index=True, return_counts=True)
    points = np.split(uv[order], np.cumsum(counts)[:-1])
    poses = np.asarray(poses_per_point, float)[order][first]
    lm, Ri, pi = line_moments(poses, points)
    # residuals_jacobian's tilt basis is tangent_basis(n); use the n whose basis it reported
    state = (cal.rotation, cal.translation, cal.scale, pl[:3], float(pl[3]))
    _, g_l, H_l = line_blocks(lm, plane_terms(state, lm, Ri, pi))
    H = H_l.sum(axis=0)
    out = np.full((len(frames), N_PARAMS), np.nan)
    try:
        out[lm.index] = np.linalg.solve(H[None] - H_l, g_l[..., None])[..., 0]
    except np.linalg.LinAlgError:  # a frame the others cannot do without: its row stays NaN
        for j, k in enumerate(lm.index):
            try:
                out[k] = np.linalg.solve(H - H_l[j], g_l[j])
            except np.linalg.LinAlgError:
                pass
    return out


def local_offset(result, other) -> np.ndarray:
    """``other - result`` (11,) in :func:`jackknife_steps`' local increments: rotation increment
    (``R_other = exp([delta]x) R``), t, scales, the normal's move in the tilt basis of ``result``'s normal (as
    :func:`jackknife_steps`), d."""
    c, o = result.calibration, other.calibration
    n, n2 = result.plane[:3], other.plane[:3]
    d2 = other.plane[3]
    if n2 @ n < 0:
        n2, d2 = -n2, -d2
    return np.concatenate([matrix_to_rotvec(o.rotation @ c.rotation.T), o.translation - c.translation,
                           o.scale - c.scale, tangent_basis(n).T @ (n2 - n), [d2 - result.plane[3]]])


def jackknife_refits(result, poses, points, *, max_iterations: int = 20) -> np.ndarray:
    """Replicate offsets (F, 11) as :func:`jackknife_steps`, each by a full LM refit without
    one measurement (frame), from the all-frame solution; NaN rows where a refit fails.

    The one-step replicates are the refit to first order; far from linear (weakly determined
    data) they are not, and this is the reference they are checked against
    (``tools/unknown_plane_coverage.py``).
    """
    out = np.full((len(poses), N_PARAMS), np.nan)
    for k in range(len(poses)):
        keep = [i for i in range(len(poses)) if i != k]
        try:
            sub = refine_unknown_plane(result.calibration, result.plane, [poses[i] for i in keep],
                                       [points[i] for i in keep], max_iterations=max_iterations)
        except (PlanecalError, np.linalg.LinAlgError):
            continue
        out[k] = local_offset(result, sub)
    return out


def jackknife_covariance(steps: np.ndarray, rotation) -> np.ndarray:
    """Jackknife covariance (11, 11) over ``(rotvec, t, ax, ay, tilts, d)`` from the offsets."""
    steps = steps[np.all(np.isfinite(steps), axis=1)]
    F = len(steps)
    dev = steps - steps.mean(axis=0)
    cov = (F - 1) / F * dev.T @ dev
    T = np.eye(N_PARAMS)
    T[:3, :3] = left_jacobian_inverse(matrix_to_rotvec(rotation))
    return T @ cov @ T.T


def image_grid(image_size, n: int = 5) -> np.ndarray:
    """``n x n`` pixel positions (n*n, 2) spanning an image of ``image_size`` (w, h)."""
    w, h = image_size
    u, v = np.meshgrid(np.linspace(0, w - 1, n), np.linspace(0, h - 1, n))
    return np.column_stack([u.ravel(), v.ravel()])


def perturbed(cal: Calibration, step) -> Calibration:
    """The calibration moved by a local increment (the first 8 of an 11-vector)."""
    return Calibration(rotvec_to_matrix(step[:3]) @ cal.rotation, cal.translation + step[3:6], cal.scale + step[6:8])


def point_spread(calibrations, grid) -> dict:
    """Spread of the marker-frame points of ``grid`` (k, 2) over several calibrations.

    Returns
    -------
    dict
        ``rms_mm`` (RMS over the grid of each point's 3-D standard deviation), ``max_mm``
        (the largest one), ``per_point_mm`` (k,).
    """
    X = np.stack([grid @ c.h.T + c.translation for c in calibrations])  # (C, k, 3)
    sd = np.sqrt(np.sum(np.var(X, axis=0, ddof=1), axis=1))
    return {"rms_mm": float(np.sqrt(np.mean(sd**2))), "max_mm": float(sd.max()), "per_point_mm": sd.tolist()}


def jackknife_point_spread(cal: Calibration, steps, grid) -> dict:
    """Jackknife standard deviation of the grid's marker-frame points (as :func:`point_spread`,
    inflated by the jackknife factor ``(F - 1)``)."""
    steps = steps[np.all(np.isfinite(steps), axis=1)]
    F = len(steps)
    # the replicates' maps, not Calibrations: on weakly determined data a one-step replicate can
    # carry a scale through zero, which no Calibration holds but which is a spread to report
    R = rotvec_to_matrix(steps[:, :3]) @ cal.rotation  # (F, 3, 3)
    H = R[:, :, :2] * (cal.scale + steps[:, 6:8])[:, None, :]  # (F, 3, 2)
    X = np.einsum("kj,fij->fki", grid, H) + (cal.translation + steps[:, 3:6])[:, None, :]
    var = (F - 1) / F * np.sum((X - X.mean(axis=0)) ** 2, axis=0)  # (k, 3)
    sd = np.sqrt(var.sum(axis=1))
    return {"rms_mm": float(np.sqrt(np.mean(sd**2))), "max_mm": float(sd.max()), "per_point_mm": sd.tolist()}


def worst_direction_std_mm(cal: Calibration, cov_rotvec, grid) -> float:
    """RMS mapped-point std (mm, over ``grid``) of the least determined direction of a
    calibration covariance (8, 8) over ``(rotvec, t, ax, ay)``, as the known plane's
    ``misfit_directions`` (:mod:`planecal.trust.observability`) measure it."""
    from planecal.trust.metric import mapping_metric, to_local

    L = np.linalg.cholesky(mapping_metric(cal, grid))
    C = to_local(cal, np.asarray(cov_rotvec, float))
    return float(np.sqrt(max(np.linalg.eigvalsh(L.T @ C @ L)[-1], 0.0)))


def uncertainty_trust(ransac_confident: bool, n_inlier_frames: int, n_frames: int,
                      min_inlier_fraction: float = 0.5) -> dict:
    """Whether the jackknife's statement can be trusted, and why not.

    The jackknife takes the inlier set as given: it measures how the frames scatter about the
    model, not whether the model chose the right candidate in each frame. When a wrong
    candidate (a plate's back face, a reverberation) is an inlier in several frames, those
    frames share an error the jackknife cannot see: measured on a PLUS sweep written from a
    simulated session, before the shared RANSAC loop, stated 9.5 mm where the truth was 22 mm
    (docs/unknown_plane.md). The
    sign that the choice is in doubt is RANSAC stopping at its iteration bound before its
    confidence (a better-supported model may exist), or fewer than ``min_inlier_fraction`` of
    the frames with a line fitting the model.

    Returns
    -------
    dict
        ``trustworthy`` (bool), ``reasons`` (list of str), ``n_inlier_frames``, ``n_frames``.
    """
    reasons = []
    if not ransac_confident:
        reasons.append("RANSAC did not reach its confidence, so the choice of candidates it was measured on may be wrong")
    if n_inlier_frames < min_inlier_fraction * n_frames:
        reasons.append(f"only {n_inlier_frames} of {n_frames} frames with a line fit the model")
    return {"trustworthy": not reasons, "reasons": reasons, "n_inlier_frames": int(n_inlier_frames),
            "n_frames": int(n_frames)}


#: What the stated uncertainty does not contain (written with it in the document).
EXCLUDED = ("errors common to all frames (the image's departure from the 8-parameter model, e.g. a curvilinear "
            "probe's speed-of-sound remap; a tracker's scale error) and a wrong choice of candidates "
            "(see trustworthy)")


def uncertainty_warnings(uncertainty: dict | None, trust: dict | None, obs: dict,
                         tolerance_mm: float = TOLERANCE_MM) -> tuple:
    """The warnings the jackknife gives: a direction poorly determined (its misfit-aware std
    above ``tolerance_mm``, as for the known plane) and a statement not to be trusted."""
    if uncertainty is None:
        return ()
    out = []
    worst = uncertainty.get("worst_direction_std_mm")
    if worst is not None and worst > tolerance_mm:
        out.append(f"poorly determined: the least determined direction of the calibration has a misfit-aware "
                   f"(jackknife) mapped-point std of {worst:.2f} mm > {tolerance_mm:g} mm (the information matrix's "
                   f"weakest combination: {describe(obs['weakest_direction'])}); to determine it {ADVICE}")
    if trust is not None and not trust["trustworthy"]:
        out.append("the stated uncertainty is not trustworthy: " + "; ".join(trust["reasons"])
                   + " (it counts only the frames' scatter about the chosen model and may be far too small)")
    return tuple(out)


def motion_floor(result, poses, *, sigma_mm: float = TRACKING_NOISE_MM) -> np.ndarray:
    """The covariance (11, 11, over ``(rotvec, t, ax, ay, tilts, d)``) that the motion leaves
    at the estimated plane normal with a tracking error ``sigma_mm`` per frame, from the line
    offsets alone (:func:`planecal.trust.motion.offset_covariance`): a lower bound of the true
    covariance, which the jackknife over few frames can fall below.

    The offsets determine ``(tau, e L, d')``: a translation ``tau`` and a scaling ``e`` of the
    image about the marker origin (``t -> t + tau + e t``, scales ``-> (1 + e)``) and the plane's
    offset (``d -> d + d' + e d``).
    """
    cal, d = result.calibration, float(result.plane[3])
    J = np.zeros((N_PARAMS, 5))
    J[3:6, :3] = np.eye(3)
    J[3:6, 3] = cal.translation / LEVER_MM
    J[6:8, 3] = np.asarray(cal.scale) / LEVER_MM
    J[10, 3] = d / LEVER_MM
    J[10, 4] = 1.0
    C = J @ offset_covariance(poses, result.plane[:3], sigma_mm=sigma_mm) @ J.T
    T = np.eye(N_PARAMS)
    T[:3, :3] = left_jacobian_inverse(matrix_to_rotvec(cal.rotation))
    return T @ C @ T.T


def covariance_max(A, B) -> np.ndarray:
    """A covariance at least ``A`` and at least ``B`` in every direction: in the basis that
    diagonalises both (``A^-1/2 B A^-1/2 = U diag(lambda) U^T``), ``A`` raised to ``B`` where
    ``lambda > 1``: ``A^1/2 U diag(max(1, lambda)) U^T A^1/2``. Independent of the parameters'
    units. ``A`` is regularised at 1e-12 of its largest eigenvalue."""
    w, V = np.linalg.eigh(np.asarray(A, float))
    w = np.maximum(w, 1e-12 * max(w[-1], 1e-300))
    half, ihalf = (V * np.sqrt(w)) @ V.T, (V / np.sqrt(w)) @ V.T
    lam, U = np.linalg.eigh(ihalf @ np.asarray(B, float) @ ihalf)
    C = half @ (U * np.maximum(lam, 1.0)) @ U.T @ half
    return 0.5 * (C + C.T)


def floor_sigma_mm(frame_offsets_mm, n_params: int = N_PARAMS, budget_mm: float = TRACKING_NOISE_MM) -> tuple:
    """The per-frame error (mm along the plane normal) the floor of :func:`stated_uncertainty`
    assumes, and the frames' own estimate of it.

    The frames' mean offsets from the fitted plane estimate the per-frame error, ``s^2 =
    sum m_i^2 / (F - 11)``; with few frames the fit absorbs much of it along the weak direction
    (measured: 0.04 mm where the error was 0.12 mm), so the data cannot rule out more than the
    upper 95 % bound ``s sqrt(nu / chi2_0.05(nu))``, ``nu = F - 11``. The floor takes that bound,
    but not more than the configured tracking budget: ``min(budget, upper)``. With many frames
    the data decide (the PLUS single-wall sweep: s = 0.021 mm over 100 frames, far below the
    0.15 mm budget).

    Returns ``(sigma_used, s)``.
    """
    from planecal.trust.distributions import chi2_isf

    m = np.asarray(frame_offsets_mm, float)
    nu = max(len(m) - n_params, 1)
    s = float(np.sqrt(np.sum(m**2) / nu))
    # the 5 % quantile, chi2_isf(nu, 0.95): scipy.stats.chi2.ppf(0.05, nu) to 1e-12, without
    # importing scipy.stats (1-2 s) inside the calibration
    return float(min(budget_mm, s * np.sqrt(nu / chi2_isf(nu, 0.95)))), s


def stated_uncertainty(result, steps, poses, grid, *, formal_std, frame_offsets_mm,
                       budget_mm: float = TRACKING_NOISE_MM) -> dict:
    """The uncertainty the calibration states: the frame jackknife, floored by the motion.

    The delete-one-frame jackknife (``steps``, :func:`jackknife_steps`) estimates the spread from
    the frames themselves; with few frames its estimate along the weak direction (the image's
    depth against the plane's offset) can fall far below what the motion allows at the frames'
    per-frame error (measured on 15-frame sessions: 1 in 10 at a quarter to a half of
    :func:`motion_floor`, its true error 3-5 x the jackknife; docs/unknown_plane.md). The
    stated covariance is the jackknife raised to :func:`motion_floor` (at the per-frame error
    of :func:`floor_sigma_mm`) where it is below (:func:`covariance_max`).

    Parameters
    ----------
    result : PlaneRefineResult
    steps : (F, 11)
    poses : sequence of (4, 4)
        ``reference_from_marker`` of the inlier frames.
    grid : (G, 2)
        Pixels over which mapped-point figures are given.
    formal_std : (11,)
        For ``ratio_to_formal``.
    frame_offsets_mm : (F,)
        Each inlier frame's mean signed distance (mm) of its mapped echo points to the plane.
    budget_mm : float
        The configured tracking error per frame (``diagnostics.tracking_noise_mm``).

    Returns
    -------
    dict
        JSON-ready: ``method``, ``frames``, ``std`` (8 calibration parameters), ``plane``,
        ``mapped_point_std_mm`` (``rms_mm``, ``max_mm``), ``point_error_mm`` (``p50``, ``p95``,
        ``max``), ``jackknife_mapped_point_std_mm`` (the jackknife alone), ``motion_floor``
        (``tracking_noise_mm`` the budget, ``frame_offset_rms_mm`` the frames' estimate,
        ``sigma_mm`` used, ``mapped_point_std_mm``, ``raised``), ``worst_direction_std_mm``,
        ``ratio_to_formal``, ``excludes``, ``covariance`` (11 x 11).
    """
    from planecal.trust.metric import point_std_mm, to_local

    cal = result.calibration
    jk = jackknife_covariance(steps, cal.rotation)
    sigma_mm, s_frames = floor_sigma_mm(frame_offsets_mm, budget_mm=budget_mm)
    floor = motion_floor(result, poses, sigma_mm=sigma_mm)
    C = covariance_max(jk, floor)
    sd = np.sqrt(np.clip(np.diag(C), 0, None))

    def pts(cov):
        return point_std_mm(cal, to_local(cal, cov[:8, :8]), grid)

    per, per_jk, per_floor = pts(C), pts(jk), pts(floor)
    rms = float(np.sqrt(np.mean(per**2)))
    rms_jk = float(np.sqrt(np.mean(per_jk**2)))
    return {
        "method": "delete-one-frame jackknife (one Gauss-Newton step per replicate), floored by the motion",
        "frames": int(np.sum(np.all(np.isfinite(steps), axis=1))),
        "std": {k: float(v) for k, v in zip(PARAM_NAMES[:8], sd[:8])},
        "plane": {"std_normal_deg": float(np.degrees(np.hypot(sd[8], sd[9]))), "std_d_mm": float(sd[10])},
        "mapped_point_std_mm": {"rms_mm": rms, "max_mm": float(per.max())},
        # the known-plane document's key (planecal.trust.uncertainty), over this grid's points
        "point_error_mm": {"p50": float(np.percentile(per, 50)), "p95": float(np.percentile(per, 95)),
                           "max": float(per.max())},
        "jackknife_mapped_point_std_mm": {"rms_mm": rms_jk, "max_mm": float(per_jk.max())},
        "motion_floor": {"tracking_noise_mm": float(budget_mm), "frame_offset_rms_mm": s_frames,
                         "sigma_mm": sigma_mm, "mapped_point_std_mm": float(np.sqrt(np.mean(per_floor**2))),
                         "raised": bool(rms > 1.001 * rms_jk)},
        "worst_direction_std_mm": worst_direction_std_mm(cal, C[:8, :8], grid),
        "ratio_to_formal": {k: float(a / b) if b > 0 else None for k, a, b in zip(PARAM_NAMES, sd, formal_std)},
        "excludes": EXCLUDED,
        "covariance": C.tolist(),
    }
