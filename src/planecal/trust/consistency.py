"""What the data say about the declared planes: each plane fitted freely with the calibration.

The declared numbers (:mod:`planecal.trust.declared`) enter every frame alike, so neither the
jackknife nor, for errors of 1-3 %, the goodness-of-fit test sees them (a 1 % error of a
phantom board's printed square moves a default-session calibration by ~6-7 mm with residuals
as small as the right numbers give). But a plane whose pose is unknown can be estimated with
the calibration when the probe is rotated enough (:mod:`planecal.unknown_plane`): so fit each
measured plane's tilt (2) and offset (1), about the centroid of its scanned region, jointly
with the 8 calibration parameters, starting at the declared values, and compare.

A wrong phantom or probe board shows here as a plane offset: declaring a board's square
``(1 + e)`` times too small scales its PnP translation by ``(1 - e)``, which moves the plane by
``e`` times the camera's distance from it (~600 mm), while the 8-DOF calibration absorbs most
of it. A wrong normal shows as a tilt (and an offset, if the pivot is far from the marker).

The estimate is Gauss-Newton on the augmented problem (the plane-line residuals of
:mod:`planecal.estimation.refine`, their plane derivatives from :mod:`planecal.trust.sensitivity`),
iterated from the declared planes; its uncertainty is the delete-one-frame jackknife (one
Gauss-Newton step per replicate from per-frame blocks, as :mod:`planecal.trust.uncertainty`
does). Two tests per plane, each at ``alpha / 2`` (Bonferroni): the offset, a Student t test
on ``F - 1`` degrees of freedom (``F`` jackknife replicates), where a wrong board shows; and the
tilt, Hotelling's T^2 on 2 and ``F - 2``, where a wrong normal shows. Before testing, the offset
is shrunk by :data:`OFFSET_ALLOWANCE_MM` and the tilt by :data:`TILT_ALLOWANCE_DEG` towards
zero: what the model and the data's shared errors move the free plane by with the right numbers.
With the paper's 8-DOF model (``imaging_model.kind: affine``) that is the model's misfit to the
scanner's non-affine range map (a curvilinear probe in water: 0.19 mm RMS over the fan), which
moved the free plane by 0.31 mm on average (up to 0.48) on exact echoes and 0.57-0.82 mm on the
rendered sessions the test was designed on: 1 mm. With the scan-geometry model (the default) the
misfit is gone (0.002 mm on average, 0.005 at most, on exact echoes: docs/imaging_model.md);
what every frame still shares is the phantom's tracked pose, measured once (0.29 mm on the
default session's floor board): :data:`GEOMETRY_OFFSET_ALLOWANCE_MM`, 0.3 mm. The tests are
conservative for any such bias up to the allowance.

The jackknife standard deviation of the offset is itself uncertain from session to session:
on 82 motion-level sessions of 20 frames with right numbers (the simulator's motion and truth,
no model misfit) the offset over its jackknife std had an RMS of 1.20 instead of 1 (up to 3.9),
on 60 sessions of 30 frames 0.88 (up to 2.4). The stated standard deviations and the tests use
the jackknife's times :data:`JACKKNIFE_INFLATION` (1.2).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from planecal.calibration import Calibration
from planecal.estimation.lm import lm_iteration
from planecal.estimation.refine import apply_step
from planecal.trust.declared import DeclaredGeometry, plane_derivatives
from planecal.trust.distributions import f2_sf, t_ppf, t_sf
from planecal.trust.metric import image_grid, mapping_metric
from planecal.trust.sensitivity import least_squares_response, number_columns, plane_jacobian, stack_measurements

#: Plane offset (mm) and tilt (deg) the test allows for the 8-DOF model's misfit (module docstring).
OFFSET_ALLOWANCE_MM = 1.0
#: The offset allowed with the scan-geometry model: the phantom's shared pose error (module docstring).
GEOMETRY_OFFSET_ALLOWANCE_MM = 0.3
TILT_ALLOWANCE_DEG = 0.1
#: Factor on the jackknife standard deviations (module docstring).
JACKKNIFE_INFLATION = 1.2


def _pivots(cal, decl, frames, plane_ids, points) -> dict:
    """Per plane, the centroid of its mapped echo points (phantom frame) projected onto it
    (the map is affine per measurement: the centroid of each measurement's points is mapped)."""
    out = {}
    pts = [np.asarray(p, float).reshape(-1, 2) for p in points]
    pts = [p[np.all(np.isfinite(p), axis=1)] for p in pts]
    for i in sorted(set(int(p) for p in plane_ids)):
        k = [j for j, p in enumerate(plane_ids) if int(p) == i and len(pts[j])]
        w = np.array([len(pts[j]) for j in k], float)
        X = cal.image_to_marker(np.array([pts[j].mean(axis=0) for j in k]))
        c = (w @ decl.phantom_from_points(np.asarray(frames)[k], X)) / w.sum()
        n, d = decl.planes[i, :3], decl.planes[i, 3]
        out[i] = c - (n @ c + d) * n
    return out


def _tilted(plane, E, alpha, pivot, offset) -> np.ndarray:
    """``plane`` turned by ``E @ alpha`` about ``pivot`` and moved ``offset`` along its normal."""
    n = plane[:3] + E @ alpha
    n /= np.linalg.norm(n)
    return np.concatenate([n, [-(n @ pivot) + (plane[:3] @ pivot + plane[3]) + offset]])


def _system(cal, decl, frames, plane_ids, stacked, pivots):
    """Residuals, augmented Jacobian, owners, derivatives and points at ``(cal, decl)``;
    ``stacked`` = ``(p, owner)`` of :func:`stack_measurements` (the points do not change)."""
    p, owner = stacked
    planes_k = decl.marker_planes(frames, plane_ids)[owner]
    nrm = np.linalg.norm(planes_k[:, :3], axis=1)
    deriv = plane_derivatives(decl, frames, plane_ids, scales=False, pivots=pivots)
    r, J, Jn, Jd = plane_jacobian(cal, planes_k[:, :3] / nrm[:, None], planes_k[:, 3] / nrm, p)
    return r, np.hstack([J, number_columns(Jn, Jd, deriv, owner)]), owner, deriv, p


@dataclass(frozen=True)
class PlaneFit:
    """Outcome of :func:`fit_planes`.

    Attributes
    ----------
    calibration : Calibration
        The free-plane calibration.
    declared : DeclaredGeometry
        The input with the planes as the data put them.
    pivots : dict
        Per measured plane, the pivot (3,) of its tilts, phantom frame.
    residuals : ndarray (m,)
    jacobian : ndarray (m, 8 + 3 P)
        Over the calibration's ``(delta, t, ax, ay)`` then, per measured plane in index order,
        ``tilt_1, tilt_2`` (rad, along the plane's tangent basis) and ``offset`` (mm, at its pivot).
    frame_of : ndarray (m,)
        Each residual's frame id.
    owner : ndarray (m,)
        Each residual's measurement index.
    points : ndarray (m, 2)
        Each residual's echo point, px.
    iterations : int
    """

    calibration: Calibration
    declared: DeclaredGeometry
    pivots: dict
    residuals: np.ndarray
    jacobian: np.ndarray
    frame_of: np.ndarray
    owner: np.ndarray
    points: np.ndarray
    iterations: int


def fit_planes(cal: Calibration, decl: DeclaredGeometry, frames, plane_ids, points, *,
               max_iterations: int = 30) -> PlaneFit:
    """The calibration and the measured planes estimated together, from the declared values
    (Levenberg-Marquardt, :func:`planecal.estimation.lm.lm_iteration`)."""
    frames = np.asarray(frames, int)
    plane_ids = np.asarray(plane_ids, int)
    pivots = _pivots(cal, decl, frames, plane_ids, points)
    state = (cal, decl)
    _, _, p0, owner0 = stack_measurements(decl.marker_planes(frames, plane_ids), points)
    stacked = (p0, owner0)
    r, A, owner, deriv, p = _system(cal, decl, frames, plane_ids, stacked, pivots)
    cost, lam, it = float(r @ r), 1e-6, 0
    for it in range(1, max_iterations + 1):
        def trial(step, state=state, deriv=deriv):
            c0, d0 = state
            R, t, s = apply_step(c0.rotation, c0.translation, c0.scale, step[:8])
            if np.any(s <= 0):
                return None
            planes = d0.planes.copy()
            for j, i in enumerate(sorted(deriv.tilt_axes)):
                q = step[8 + 3 * j: 11 + 3 * j]
                planes[i] = _tilted(planes[i], deriv.tilt_axes[i], q[:2], pivots[i], q[2])
            new = (Calibration(R, t, s), replace(d0, planes=planes))
            sysn = _system(*new, frames, plane_ids, stacked, pivots)
            return (new, sysn), float(sysn[0] @ sysn[0])

        JtJ = A.T @ A
        payload, cost, lam, rel = lm_iteration(JtJ, A.T @ r, cost, lam, trial,
                                               diag_floor=1e-12 * max(np.diag(JtJ).max(), 1e-300), lam_floor=1e-15)
        if payload is None:
            break
        state, (r, A, owner, deriv, p) = payload
        if rel < 1e-12:
            break
    return PlaneFit(state[0], state[1], pivots, r, A, frames[owner], owner, p, it)


def jackknife_steps(r, A, frame_of) -> np.ndarray:
    """Delete-one-frame replicate offsets (F, Q), one Gauss-Newton step each from the optimum
    (NaN rows where the rest is singular)."""
    H = A.T @ A
    frames = np.unique(frame_of)
    out = np.full((len(frames), A.shape[1]), np.nan)
    for j, f in enumerate(frames):
        sel = frame_of == f
        Ak = A[sel]
        try:
            out[j] = np.linalg.solve(H - Ak.T @ Ak, Ak.T @ r[sel])
        except np.linalg.LinAlgError:
            pass
    return out


def plane_consistency(cal: Calibration, decl: DeclaredGeometry, frames, plane_ids, points, image_size, *,
                      alpha: float = 0.01, min_frames: int = 8, offset_allowance_mm: float = OFFSET_ALLOWANCE_MM) -> dict:
    """Compare each measured plane as the data put it with the declared one.

    Parameters
    ----------
    cal : Calibration
        The calibration refined with the declared planes.
    decl : DeclaredGeometry
    frames, plane_ids : (K,) int; points : list of K (k_i, 2)
        The inlier measurements.
    image_size : (w, h)
    alpha : float
        Level of the per-plane test.
    min_frames : int
        Planes seen in fewer inlier frames are not tested (the jackknife needs frames).
    offset_allowance_mm : float
        The offset allowed before testing (:data:`OFFSET_ALLOWANCE_MM` for the 8-DOF model,
        :data:`GEOMETRY_OFFSET_ALLOWANCE_MM` with the scan-geometry one).

    Returns
    -------
    dict
        ``method``, ``alpha``, ``planes`` (per tested plane: ``plane`` (dataset.yaml field),
        ``n_frames``, ``pivot_mm`` (phantom frame), ``offset_mm`` and ``offset_std_mm``
        (signed along the declared normal), ``towards_probe`` (the data's plane is nearer the
        probe than the declared one), ``tilt_deg``, ``tilt_std_deg``, ``offset_p_value`` and
        ``tilt_p_value`` (of the offset and tilt shrunk by the allowances), ``p_value`` (the
        smaller, Bonferroni-adjusted: ``min(1, 2 min)``), ``contradicted`` (``p_value < alpha``),
        ``explained_by`` (the square-size errors that would give the offset:
        :func:`board_equivalents`), ``board_levers_mm`` (the offset per unit relative error of
        each board),
        ``detectable_offset_mm`` (the smallest offset the test catches with 95 % probability)),
        ``iterations`` (of the free-plane fit),
        ``calibration_move_mm`` (RMS over the image between the declared-plane and the
        free-plane calibrations), ``n_failed`` (jackknife replicates that were singular),
        ``determined`` (false when the data cannot fix the planes: then nothing is tested),
        ``contradicted``.
    """
    frames = np.asarray(frames, int)
    plane_ids = np.asarray(plane_ids, int)
    out = {"method": "each measured plane's tilt and offset (about its scanned region) estimated with the calibration; "
                     "delete-one-frame jackknife; per plane a t test of the offset and a T^2 test of the tilt, "
                     "each at alpha / 2", "alpha": alpha,
           "allowance": {"offset_mm": float(offset_allowance_mm), "tilt_deg": TILT_ALLOWANCE_DEG},
           "jackknife_inflation": JACKKNIFE_INFLATION, "planes": [],
           "determined": False, "contradicted": False}
    fit = fit_planes(cal, decl, frames, plane_ids, points)
    free_cal, free, pivots, A, frame_of = fit.calibration, fit.declared, fit.pivots, fit.jacobian, fit.frame_of
    out["iterations"] = fit.iterations
    steps = jackknife_steps(fit.residuals, A, frame_of)
    ok = np.all(np.isfinite(steps), axis=1)
    F = int(ok.sum())
    out["n_failed"] = int((~ok).sum())
    ev = np.linalg.eigvalsh(A.T @ A)
    if F < min_frames or ev[0] <= 1e-12 * ev[-1]:
        out["reason"] = (f"the plane(s) and the calibration are not determined together from {len(np.unique(frame_of))} "
                         "frames (too few, or too little rotation)")
        return out
    s = steps[ok]
    cov = JACKKNIFE_INFLATION ** 2 * (F - 1) / F * (s - s.mean(0)).T @ (s - s.mean(0))
    grid = image_grid(image_size)
    dtheta = _calibration_difference(cal, free_cal)
    out["calibration_move_mm"] = float(np.sqrt(max(dtheta @ mapping_metric(cal, grid) @ dtheta, 0.0)))
    out["determined"] = True
    levers = board_levers(fit, frames, plane_ids)
    Tp = decl.station_from_phantom
    for j, i in enumerate(sorted(pivots)):
        sl = slice(8 + 3 * j, 11 + 3 * j)
        n0, d0, c = decl.planes[i, :3], decl.planes[i, 3], pivots[i]
        nf, df = free.planes[i, :3], free.planes[i, 3]
        offset = float(-(nf @ c + df) / (nf @ n0))
        E = plane_derivatives(decl, frames[:1], np.array([i]), scales=False, planes=[i]).tilt_axes[i]
        tilt = E.T @ nf  # small-angle tilt (rad) along the declared tangent basis
        q = _shrunk(tilt, offset, offset_allowance_mm)
        C = cov[sl, sl]
        n_frames = int(len(np.unique(frames[plane_ids == i])))
        entry = {"plane": decl.plane_key(i), "n_frames": n_frames, "pivot_mm": c.tolist(),
                 "offset_mm": offset, "offset_std_mm": float(np.sqrt(C[2, 2])),
                 "tilt_deg": float(np.degrees(np.linalg.norm(tilt))),
                 "tilt_std_deg": float(np.degrees(np.sqrt(np.trace(C[:2, :2]) / 2))),
                 "tilt_cov_rad2": C[:2, :2].tolist(), "tilt_axes": E.tolist(), "n_replicates": F}
        probe_side = np.mean([np.sign((Tp[:3, :3] @ n0) @ T[:3, 3] + d0 - (Tp[:3, :3] @ n0) @ Tp[:3, 3])
                              for T in decl.station_from_marker.values()])
        entry["towards_probe"] = bool(offset * probe_side > 0)
        entry["detectable_offset_mm"] = _detectable(entry["offset_std_mm"], F, alpha, allowance=offset_allowance_mm)
        if n_frames < min_frames:
            entry.update(offset_p_value=None, tilt_p_value=None, p_value=None, contradicted=False,
                         reason=f"seen in {n_frames} frames < {min_frames}")
        else:
            entry.update(_tests(q, C, F, alpha))
        entry["explained_by"] = board_equivalents(decl, levers.get(i, {}), offset)
        entry["board_levers_mm"] = levers.get(i, {})
        out["planes"].append(entry)
    out["contradicted"] = any(e["contradicted"] for e in out["planes"])
    return out


def _tests(q, C, F: int, alpha: float) -> dict:
    """The offset's t test and the tilt's T^2 test of ``q`` (tilt_1, tilt_2, offset) against the
    jackknife covariance ``C`` (3, 3) of ``F`` replicates, each at ``alpha / 2``."""
    dof = F - 1
    so = np.sqrt(C[2, 2])
    p_off = float(2 * t_sf(dof, abs(q[2]) / so)) if so > 0 else (1.0 if q[2] == 0 else 0.0)
    try:
        t2 = float(q[:2] @ np.linalg.solve(C[:2, :2], q[:2]))
    except np.linalg.LinAlgError:
        t2 = 0.0 if not np.any(q[:2]) else float("inf")
    p_tilt = float(f2_sf(dof - 1, t2 * (dof - 1) / (2 * dof))) if dof > 2 else 1.0
    p = min(1.0, 2 * min(p_off, p_tilt))
    return {"offset_p_value": p_off, "tilt_p_value": p_tilt, "p_value": p, "contradicted": bool(p < alpha)}


def _detectable(std: float, F: int, alpha: float, power: float = 0.95, allowance: float = OFFSET_ALLOWANCE_MM) -> float:
    """The smallest plane offset (mm) the offset test catches with probability ``power``."""
    dof = max(F - 1, 1)
    return float(allowance + (t_ppf(dof, 1 - alpha / 4) + t_ppf(dof, power)) * std)


def detectable_tilt_deg(entry: dict, direction, alpha: float, power: float = 0.95) -> float | None:
    """The smallest tilt (deg) of the declared normal along ``direction`` (3,), phantom frame,
    that the tilt test of ``entry`` (a plane of :func:`plane_consistency`) catches with
    probability at least ``power``.

    A lower bound of the T^2 statistic for a tilt ``q`` along the unit tangent ``e`` is
    ``(e^T C^-1 q)^2 / (e^T C^-1 e)``, a squared normal with mean ``|q - allowance| / s_e``,
    ``s_e = (e^T C^-1 e)^-1/2``: the test then rejects with at least ``power`` once
    ``|q| >= allowance + (sqrt(T^2_crit) + t(power)) s_e`` (conservative: the offset the tilt
    also makes at the scanned region, which the offset test sees, is not counted).
    """
    if entry.get("tilt_cov_rad2") is None or entry.get("n_replicates") is None:
        return None
    F = int(entry["n_replicates"])
    dof = F - 1
    if dof <= 2:
        return None
    e = np.asarray(entry["tilt_axes"], float).T @ np.asarray(direction, float)
    if not np.linalg.norm(e) > 0:
        return None
    e = e / np.linalg.norm(e)
    try:
        info = float(e @ np.linalg.solve(np.asarray(entry["tilt_cov_rad2"], float), e))
    except np.linalg.LinAlgError:
        return None
    if not info > 0:
        return None
    n = dof - 1  # T^2 (dof - 1) / (2 dof) ~ F(2, dof - 1)
    t2_crit = n / 2 * ((alpha / 2) ** (-2.0 / n) - 1.0) * 2 * dof / n
    return float(TILT_ALLOWANCE_DEG + np.degrees((np.sqrt(t2_crit) + t_ppf(dof, power)) / np.sqrt(info)))


def _shrunk(tilt, offset, allowance: float = OFFSET_ALLOWANCE_MM) -> np.ndarray:
    """(tilt_1, tilt_2, offset) with the tilt's length and the offset's size reduced by the allowances."""
    t = np.linalg.norm(tilt)
    bt = np.radians(TILT_ALLOWANCE_DEG)
    tilt = tilt * (max(t - bt, 0.0) / t) if t > 0 else tilt
    return np.concatenate([tilt, [np.sign(offset) * max(abs(offset) - allowance, 0.0)]])


def _calibration_difference(a: Calibration, b: Calibration) -> np.ndarray:
    """``b - a`` as a local increment (8,) over ``(delta, t, ax, ay)``."""
    from planecal.geometry import matrix_to_rotvec

    return np.concatenate([matrix_to_rotvec(b.rotation @ a.rotation.T), b.translation - a.translation, b.scale - a.scale])


def board_levers(fit: PlaneFit, frames, plane_ids) -> dict:
    """Per plane index, how the free fit's offset (as reported: the data's plane along the
    declared normal, mm) answers a board declared ``(1 + e)`` times its printed square, per
    unit ``e``: ``{number: mm}``. The linear response of the augmented fit to the square-size
    columns (:func:`planecal.trust.declared.plane_derivatives`), at the solution."""
    decl = fit.declared
    deriv = plane_derivatives(decl, frames, plane_ids, pivots=fit.pivots)
    scales = [j for j, n in enumerate(deriv.names) if n in ("probe_scale", "phantom_scale")]
    if not scales:
        return {}
    pk = decl.marker_planes(frames, plane_ids)[fit.owner]
    nrm = np.linalg.norm(pk[:, :3], axis=1)
    _, _, Jn, Jd = plane_jacobian(fit.calibration, pk[:, :3] / nrm[:, None], pk[:, 3] / nrm, fit.points)
    K = number_columns(Jn, Jd, deriv, fit.owner)[:, scales]
    resp = least_squares_response(fit.jacobian, K)  # = -(d state / d e): the fit undoes the fault
    names = {"probe_scale": f"markers.{decl.probe_marker}.square_mm",
             "phantom_scale": f"markers.{decl.phantom_marker}.square_mm"}
    out = {}
    for j, i in enumerate(sorted(fit.pivots)):
        out[i] = {names[deriv.names[c]]: float(resp[8 + 3 * j + 2, k]) for k, c in enumerate(scales)}
    return out


def board_equivalents(decl: DeclaredGeometry, levers: dict, offset: float) -> list:
    """The square-size errors that would give the plane ``offset`` (mm), from its ``levers``
    (:func:`board_levers`): ``relative`` is ``e`` with the declared square ``(1 + e)`` times the
    printed one, ``would_be`` the printed square then."""
    value = {f"markers.{decl.probe_marker}.square_mm": decl.probe_square_mm,
             f"markers.{decl.phantom_marker}.square_mm": decl.phantom_square_mm}
    out = []
    for number, lever in levers.items():
        if lever == 0 or value.get(number) is None:
            continue
        e = offset / lever
        out.append({"number": number, "relative": float(e), "value": value[number],
                    "would_be": float(value[number] / (1 + e)), "offset_per_percent_mm": 0.01 * lever})
    return out
