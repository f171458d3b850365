"""How far the calibration moves when a declared number is wrong: implicit differentiation.

The refined calibration ``theta`` minimises ``|r(theta, q)|^2`` with ``q`` the declared numbers
(:mod:`planecal.trust.declared`). A change ``dq`` moves the optimum by

    d theta = -(J^T J)^-1 J^T (dr/dq) dq,

``J = dr/dtheta`` over ``(delta, t, ax, ay)`` (:mod:`planecal.estimation.refine`) and ``dr/dq``
from the derivatives of the marker-frame planes: with ``r = (A u + B v + C) / g``,
``A = ax n.r1``, ``B = ay n.r2``, ``C = n.t + d``,

    dr/dn = (u/g - r A/g^2) ax r1 + (v/g - r B/g^2) ay r2 + t/g,    dr/dd = 1/g.

The calibration's move is stated in millimetres of mapped points over the image
(:mod:`planecal.trust.metric`), for a stated perturbation of each number: 1 % of a square size,
1 mm of a plane's offset, 1 deg of its normal (the worst tilt direction); ``response`` is the
calibration's move (8,) over ``(delta, t, ax, ay)`` for it. ``every_board`` is the move when every
board is printed 1 % off together (the probe's and the phantom's squares scaled alike: what a
printer's fit-to-page does, and what the plane test cannot see, :mod:`planecal.trust.axial`). It
is not in the jackknife: an error in a declared number is shared by every frame.
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration
from planecal.estimation.refine import residuals_and_jacobian
from planecal.trust.declared import DeclaredGeometry, plane_derivatives
from planecal.trust.metric import image_grid, mapping_jacobian, mapping_metric

#: The stated perturbations: relative for a square size, mm for an offset, rad for a tilt.
SQUARE_STEP = 0.01
OFFSET_STEP_MM = 1.0
TILT_STEP_RAD = np.radians(1.0)


def stack_measurements(planes, points):
    """Per-point planes and points of K measurements, with each point's measurement index.

    Returns ``n`` (m, 3), ``d`` (m,), ``p`` (m, 2), ``owner`` (m,); unusable planes and
    non-finite points are left out, as :func:`planecal.estimation.refine.stack_lines` does.
    """
    N, D, P, O = [], [], [], []
    for k, (pl, pts) in enumerate(zip(np.asarray(planes, float).reshape(-1, 4), points)):
        nrm = np.linalg.norm(pl[:3])
        if not np.all(np.isfinite(pl)) or not nrm > 1e-12:
            continue
        pts = np.asarray(pts, float).reshape(-1, 2)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        N.append(np.repeat((pl[:3] / nrm)[None], len(pts), axis=0))
        D.append(np.full(len(pts), pl[3] / nrm))
        P.append(pts)
        O.append(np.full(len(pts), k))
    return np.concatenate(N), np.concatenate(D), np.concatenate(P), np.concatenate(O)


def plane_jacobian(cal: Calibration, n, d, p):
    """Residuals (m,), ``dr/dtheta`` (m, 8), ``dr/dn`` (m, 3) and ``dr/dd`` (m,) per point."""
    R, t, (ax, ay) = cal.rotation, cal.translation, cal.scale
    r, J = residuals_and_jacobian(R, t, cal.scale, n, d, p)
    A, B = ax * (n @ R[:, 0]), ay * (n @ R[:, 1])
    g2 = A * A + B * B
    g = np.sqrt(g2)
    cA = p[:, 0] / g - r * A / g2
    cB = p[:, 1] / g - r * B / g2
    Jn = (cA * ax)[:, None] * R[:, 0] + (cB * ay)[:, None] * R[:, 1] + t[None] / g[:, None]
    return r, J, Jn, 1.0 / g


def number_columns(Jn, Jd, deriv, owner) -> np.ndarray:
    """``dr/dq`` (m, Q) from the per-point plane derivatives and the measurements' ``deriv``."""
    return np.einsum("mi,miq->mq", Jn, deriv.dn[owner]) + Jd[:, None] * deriv.dd[owner]


def least_squares_response(J, K) -> np.ndarray:
    """``(J^T J)^-1 J^T K`` (P, Q) from the normal equations (J is tall: m >> P)."""
    H = J.T @ J
    return np.linalg.lstsq(H, J.T @ K, rcond=None)[0] if np.linalg.cond(H) > 1e14 else np.linalg.solve(H, J.T @ K)


def calibration_response(J, K) -> np.ndarray:
    """``d theta / d q`` (8, Q): the optimum's move per unit of each number."""
    return -least_squares_response(J, K)


def _move(D, M, G) -> tuple[float, float]:
    """RMS and max (mm) over the grid of the mapped-point move ``D`` (8,)."""
    rms = float(np.sqrt(max(D @ M @ D, 0.0)))
    return rms, float(np.max(np.linalg.norm(G @ D, axis=1)))


def _worst_tilt(D2, M, G) -> tuple[float, float, np.ndarray]:
    """The tilt direction (2,) of largest RMS move for the columns ``D2`` (8, 2)."""
    w, V = np.linalg.eigh(D2.T @ M @ D2)
    v = V[:, -1]
    rms, mx = _move(D2 @ v, M, G)
    return rms, mx, v


def _advice(entry: dict, decl: DeclaredGeometry) -> str:
    k, mm = entry["kind"], entry["moves_mm"]["rms"]
    lead = f"a {entry['perturbation']} error in {entry['number']} moves this calibration by {mm:.2g} mm"
    if k in ("probe_square", "phantom_square"):
        across = decl.probe_squares_across if k == "probe_square" else decl.phantom_squares_across
        what = f"the {'probe' if k == 'probe_square' else decl.phantom} board"
        n = f"its {across} squares" if across else "all its squares"
        return (f"{lead}: measure {what}'s printed squares with a ruler over {n} (printers scale by 1-3 % "
                "when fitting to the page) and enter the width divided by their number, with its tolerance "
                "(square_tolerance_mm: declared as measured)")
    if k == "plane_offset":
        return f"{lead}: measure where the plane lies relative to {decl.phantom}'s marker origin (along its normal) to 0.5 mm"
    return (f"{lead}: check the plane's declared normal against the phantom (is the marker glued flat on it, "
            "is the plate level?)")


def sensitivity(cal: Calibration, decl: DeclaredGeometry, frames, plane_ids, planes, points, image_size) -> dict:
    """The calibration's move for a stated error in each declared number.

    Parameters
    ----------
    cal : Calibration
        The refined calibration.
    decl : DeclaredGeometry
    frames, plane_ids : (K,) int
        Frame id and plane index of each inlier measurement.
    planes : (K, 4), points : list of K (k_i, 2)
        The measurements the refinement fitted (marker-frame planes, echo points, px).
    image_size : (w, h)
        The image the mapped points are judged over.

    Returns
    -------
    dict
        ``method``, ``numbers`` (one entry per declared number, largest move first: ``number``
        (dataset.yaml field), ``kind``, ``value``, ``perturbation``, ``moves_mm`` {``rms``,
        ``max``}, ``response`` (8,): the calibration's move), ``every_board`` (the same for every
        board 1 % off together; None without boards), ``not_used`` (declared numbers the calibration does not depend on, each with
        ``number``, ``value`` and ``why``), ``largest`` and ``advice``.
    """
    n, d, p, owner = stack_measurements(planes, points)
    frames = np.asarray(frames, int)
    plane_ids = np.asarray(plane_ids, int)
    deriv = plane_derivatives(decl, frames, plane_ids)
    _, J, Jn, Jd = plane_jacobian(cal, n, d, p)
    D = calibration_response(J, number_columns(Jn, Jd, deriv, owner))
    grid = image_grid(image_size)
    M, G = mapping_metric(cal, grid), mapping_jacobian(cal, grid)
    col = {name: j for j, name in enumerate(deriv.names)}
    out = []

    def entry(number, kind, value, perturbation, resp, **extra):
        rms, mx = _move(resp, M, G)
        return {"number": number, "kind": kind, "value": value, "perturbation": perturbation,
                "moves_mm": {"rms": rms, "max": mx}, "response": resp.tolist(), **extra}

    if "probe_scale" in col:
        out.append(entry(f"markers.{decl.probe_marker}.square_mm", "probe_square", decl.probe_square_mm, "1 %",
                         D[:, col["probe_scale"]] * SQUARE_STEP))
    if "phantom_scale" in col:
        out.append(entry(f"markers.{decl.phantom_marker}.square_mm", "phantom_square", decl.phantom_square_mm, "1 %",
                         D[:, col["phantom_scale"]] * SQUARE_STEP))
    boards = [col[k] for k in ("probe_scale", "phantom_scale") if k in col]
    every = entry("markers.*.square_mm (every board together)", "every_board", None, "1 %",
                  D[:, boards].sum(axis=1) * SQUARE_STEP) if boards else None
    for i in sorted(deriv.tilt_axes):
        key, pl = decl.plane_key(i), decl.planes[i]
        out.append(entry(f"{key} d", "plane_offset", float(pl[3]), "1 mm", D[:, col[f"plane{i}_offset"]] * OFFSET_STEP_MM))
        D2 = D[:, [col[f"plane{i}_tilt1"], col[f"plane{i}_tilt2"]]] * TILT_STEP_RAD
        _, _, v = _worst_tilt(D2, M, G)
        out.append(entry(f"{key} normal", "plane_tilt", pl[:3].tolist(), "1 deg", D2 @ v,
                         worst_tilt_direction=(deriv.tilt_axes[i] @ v).tolist()))
    out.sort(key=lambda e: -e["moves_mm"]["rms"])
    not_used = []
    sp = decl.speeds_m_s or {}
    for k in ("scanner", "calibration_medium"):
        if sp.get(k) is not None:
            not_used.append({"number": f"speed_of_sound_m_s.{k}", "value": sp[k],
                             "why": "the scales are estimated from the data; the speeds enter only the validation's "
                                    "speed-of-sound correction"})
    if decl.nominal_spacing_mm is not None:
        not_used.append({"number": "ultrasound.nominal_spacing_mm", "value": list(decl.nominal_spacing_mm),
                         "why": "a starting value and the scale plausibility check only"})
    res = {"method": "implicit differentiation of the refinement's optimum, d theta = -(J^T J)^-1 J^T dr/dq; "
                     "moves are RMS / max over a 9 x 9 grid of the image of the mapped points, mm",
           "numbers": out, "every_board": every, "not_used": not_used, "largest": out[0]["number"] if out else None,
           "advice": _advice(out[0], decl) if out else None}
    return res
