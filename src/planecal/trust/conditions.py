"""The paper's section 4.3 degenerate configurations: measured, matched, and put in words.

Measured on the inlier measurements: the spread of the image lines' directions (all parallel:
translation ambiguity along them), how far the plane normals (marker frame) are from one
common plane (co-planar normals: intersections all parallel, translation ambiguity along their
common direction), and how far the planes are from one common point (scale ambiguity). An
undetermined direction is matched against the ambiguity each condition predicts, which names
the motion problem and its remedy (:data:`ADVICE`).
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration
from planecal.trust.options import TOLERANCE_MM

ADVICE = {
    "one_orientation": (
        "the probe kept one orientation (it was only translated): all image lines and all plane "
        "intersections are parallel",
        "rotate the probe between frames: tilt it in the scan plane (about its elevation axis), "
        "rotate it about its lateral axis and turn it about the vertical",
    ),
    "parallel_lines": (
        "all image lines are parallel (the probe was translated, or rotated only about its lateral "
        "axis or about the plane's normal)",
        "tilt the probe in the scan plane (rotate it about its elevation axis) so that the plane's "
        "line crosses the image at different angles, and rotate it about its lateral axis",
    ),
    "parallel_intersections": (
        "all plane intersections are parallel (the probe was rotated about one axis parallel to the plane)",
        "rotate the probe about a second axis as well: about its lateral axis, in the scan plane and "
        "about the vertical, not only about one axis",
    ),
    "common_point": (
        "all planes pass through one point (the probe was rotated about one point of the plane)",
        "scan other regions of the plane: move the probe across the plane and change its height, "
        "not only rotate it about one point",
    ),
    # the plane unknown (its pose estimated with the calibration; planecal.trust.motion)
    "translation_only": (
        "the probe only translates (it kept one orientation): with the plane unknown this determines neither the "
        "plane nor the calibration",
        "tilt the probe about two different axes parallel to the plane (rock it sideways and front-to-back by 15-30 "
        "degrees) at several heights above the plane",
    ),
    "one_axis": (
        "the probe rotates about one axis only: with the plane unknown, the image's position along that axis and the "
        "plane's distance cannot be told apart",
        "tilt the probe about a second axis parallel to the plane as well (rock it sideways and front-to-back by "
        "15-30 degrees) at several heights above the plane; turns about the plane's normal do not count",
    ),
    "small_tilts": (
        "the probe's tilts are too small: with the plane unknown, the depth of the image below the marker is told "
        "from the plane's distance only through the tilts, to second order in the tilt angle",
        "tilt the probe about two different axes parallel to the plane by 15-30 degrees (rock it sideways and "
        "front-to-back) at several heights above the plane; moving it up and down or turning it about the plane's "
        "normal does not help",
    ),
    "unknown": (
        "the measurements constrain this combination weakly (no section 4.3 condition is met)",
        "vary the probe's rotation about all three axes and scan different regions of the plane (section 4.3)",
    ),
}


def line_angles(cal: Calibration, planes, points=None, *, moments=None) -> np.ndarray:
    """Directions (rad, mod pi) of the image lines in mm-scaled image coordinates: of the
    detected points' own lines when ``points`` are given (or their
    :class:`~planecal.estimation.line_moments.LineMoments`, ``moments``: the same directions without a
    pass over the points), else of the predicted lines."""
    ax, ay = cal.scale
    if moments is not None:
        # the major axis of the mm-scaled scatter D S D, S = [u v] [[S_uu, S_uv], [S_uv, S_vv]] [u v]^T
        B = np.stack([moments.u, moments.v], -1)  # (L, 2, 2), columns u, v
        W = np.array([[moments.s_uu, moments.s_uv], [moments.s_uv, moments.s_vv]]).transpose(2, 0, 1)
        S = B @ W @ np.swapaxes(B, 1, 2) * np.outer((ax, ay), (ax, ay))[None]
        ang = 0.5 * np.arctan2(2 * S[:, 0, 1], S[:, 0, 0] - S[:, 1, 1])
        return np.mod(np.where(moments.k >= 2, ang, np.nan), np.pi)
    if points is not None:
        out = []
        for p in points:
            q = np.asarray(p, float).reshape(-1, 2) * (ax, ay)
            if len(q) < 2:
                out.append(np.nan)
                continue
            _, _, vt = np.linalg.svd(q - q.mean(0), full_matrices=False)
            out.append(np.arctan2(vt[0, 1], vt[0, 0]))
        return np.mod(np.asarray(out), np.pi)
    lines = cal.plane_to_image_line(planes)  # (A, B, C) in px
    # the line A u + B v + C = 0 has direction (B, -A) in px, (ax B, -ay A) in mm
    return np.mod(np.arctan2(-ay * lines[:, 0], ax * lines[:, 1]), np.pi)


def section_43(cal: Calibration, planes, frames, image_size=None, points=None, *, moments=None) -> dict:
    """The paper's section 4.3 conditions on the inlier measurements.

    Parameters
    ----------
    cal : Calibration
    planes : (K, 4)
        Marker-frame plane of each inlier measurement.
    frames : (K,)
        Frame id of each.
    moments : LineMoments, optional
        Of ``planes, points``: the line directions from them (:func:`line_angles`).

    Returns
    -------
    dict
        ``line_angle_spread_deg``: RMS spread of the image lines' directions (0 when all are
        parallel); ``normal_spread_deg``: RMS angle of the marker-frame normals from their mean
        (0 for one orientation); ``normal_out_of_plane_deg``: RMS angle of the normals out of
        their best common plane (0 when all intersections are parallel);
        ``common_point_rms_mm``: RMS distance of the planes from the point closest to all of
        them (0 when they share a point; null when the normals do not span 3-D) and
        ``common_point_angle_deg``, that distance seen from the image centre;
        ``intersection_direction``: the normals' least direction (marker frame), the common
        direction of the intersections when they are parallel.
    """
    P = np.asarray(planes, float).reshape(-1, 4)
    nrm = np.linalg.norm(P[:, :3], axis=1, keepdims=True)
    P = P / nrm
    n, d = P[:, :3], P[:, 3]
    ang = line_angles(cal, P, points, moments=moments)
    ang = ang[np.isfinite(ang)]
    c = np.exp(2j * ang).mean()  # circular statistics on doubled angles (lines are mod pi)
    spread = float(np.degrees(0.5 * np.sqrt(max(-2.0 * np.log(max(abs(c), 1e-300)), 0.0))))
    mean_n = n.mean(0)
    mean_n /= np.linalg.norm(mean_n) or 1.0
    normal_spread = float(np.degrees(np.sqrt(np.mean(np.arccos(np.clip(n @ mean_n, -1, 1)) ** 2))))
    _, s, Vt = np.linalg.svd(n, full_matrices=False)
    out_of_plane = float(np.degrees(np.arcsin(min(1.0, s[-1] / np.sqrt(len(n))))))
    common = common_angle = common_point = None
    # a common point is only defined when the normals span 3-D; normals (nearly) in one plane
    # make it ill-conditioned, and that is the parallel-intersections condition instead
    if np.degrees(np.arcsin(min(1.0, s[-1] / np.sqrt(len(n))))) >= np.degrees(TOLERANCE_MM / LEVER_MM):
        X, *_ = np.linalg.lstsq(n, -d, rcond=None)
        common = float(np.sqrt(np.mean((n @ X + d) ** 2)))
        common_point = X
        # relative to the distance of that point from the image centre (scale-free)
        w, h = (image_size if image_size is not None else (640, 480))
        dist = float(np.linalg.norm(cal.image_to_marker(np.array([(w - 1) / 2, (h - 1) / 2])) - X))
        common_angle = float(np.degrees(np.arctan2(common, dist)))
    return {
        "n_measurements": int(len(P)),
        "n_frames": int(len(set(np.asarray(frames).tolist()))),
        "line_angle_spread_deg": round(spread, 4),
        "normal_spread_deg": round(normal_spread, 4),
        "normal_out_of_plane_deg": round(out_of_plane, 4),
        "common_point_rms_mm": None if common is None else round(common, 4),
        "common_point_angle_deg": None if common_angle is None else round(common_angle, 4),
        "intersection_direction": Vt[-1].round(6).tolist(),
        "_line_direction": float(0.5 * np.angle(c)),
        "_common_point": None if common_point is None else common_point.tolist(),
    }


#: Order of preference when several conditions explain the undetermined directions (a single
#: orientation makes the lines parallel *and* the intersections parallel: the first names it).
CONDITIONS = ("one_orientation", "parallel_lines", "parallel_intersections", "common_point")


def ambiguities(cal: Calibration, checks: dict, planes) -> dict:
    """The parameter change (delta, t, ax, ay) each section 4.3 condition leaves undetermined.

    ``parallel_lines``: a translation along the (common) image-line direction;
    ``parallel_intersections``: a translation along the planes' common intersection direction;
    ``common_point``: scaling the image about the planes' common point (scales and t together).
    """
    R, t, s = cal.rotation, cal.translation, cal.scale
    P = np.asarray(planes, float).reshape(-1, 4)
    a = float(checks.get("_line_direction", 0.5 * np.angle(np.exp(2j * line_angles(cal, P)).mean())))
    out = {}
    q = np.zeros(8)
    q[3:6] = R @ np.array([np.cos(a), np.sin(a), 0.0])
    out["parallel_lines"] = q
    q = np.zeros(8)
    q[3:6] = np.asarray(checks["intersection_direction"], float)
    out["parallel_intersections"] = q
    if checks.get("_common_point") is not None:
        q = np.zeros(8)
        q[3:6] = t - np.asarray(checks["_common_point"], float)
        q[6:8] = s
        out["common_point"] = q
    return out


#: Lever arm (mm) over which an angle of the section 4.3 checks is judged: the marker of a
#: tracked probe is 100-200 mm from the image. A spread of angles theta "meets" a condition
#: when theta * LEVER_MM < tolerance (0.57 deg at 1 mm): such a spread gives no leverage.
LEVER_MM = 100.0


def classify(cal: Calibration, subspace: np.ndarray, checks: dict, planes, metric,
             tolerance_mm: float = TOLERANCE_MM) -> tuple[str, dict]:
    """Which section 4.3 condition explains the undetermined ``subspace`` (8, k) of directions.

    First the checks: a condition whose angle (:func:`condition_angle_deg`) is below
    ``degrees(tolerance_mm / LEVER_MM)`` is met. Else, for each condition, the share (cosine,
    in the mapped-point metric) of its predicted ambiguity that lies in the subspace: those with
    a share of at least 0.7 whose angle is within 3 x the smallest. ``one_orientation`` absorbs
    the two parallel conditions it implies. ``"unknown"`` when nothing explains it.
    """
    U = np.asarray(subspace, float).reshape(8, -1)
    L = np.linalg.cholesky(metric)
    B, _ = np.linalg.qr(L.T @ U)  # orthonormal basis of the subspace in whitened coordinates
    share = {}
    for k, q in ambiguities(cal, checks, planes).items():
        w = L.T @ q
        nw = np.linalg.norm(w)
        share[k] = round(float(np.linalg.norm(B.T @ w) / nw), 4) if nw > 0 else 0.0
    # one orientation leaves both translations free
    share["one_orientation"] = min(share["parallel_lines"], share["parallel_intersections"])
    ang = {k: condition_angle_deg(k, checks) for k in CONDITIONS}
    limit = float(np.degrees(tolerance_mm / LEVER_MM))
    keep = [k for k in CONDITIONS if ang[k] < limit]
    if not keep:
        matched = [k for k in CONDITIONS if share.get(k, 0.0) >= 0.7]
        if not matched:
            return "unknown", share
        best = min(ang[k] for k in matched)
        keep = [k for k in matched if ang[k] <= 3.0 * best + 1e-9]
    if "one_orientation" in keep:  # it implies the other two
        keep = [k for k in keep if k not in ("parallel_lines", "parallel_intersections")]
    return "+".join(keep), share


def condition_angle_deg(cond: str, checks: dict) -> float:
    """How far the measurements are from a condition, as an angle (0: exactly met)."""
    if cond == "one_orientation":
        return float(checks["normal_spread_deg"])
    if cond == "parallel_lines":
        return float(checks["line_angle_spread_deg"])
    if cond == "parallel_intersections":
        return float(checks["normal_out_of_plane_deg"])
    a = checks.get("common_point_angle_deg")
    return float(np.inf if a is None else a)


def advice(cause: str) -> tuple[str, str]:
    """(problem, remedy) texts of a cause from :func:`classify` (causes joined by '+')."""
    parts = [ADVICE[c] for c in cause.split("+")]
    return "; ".join(p for p, _ in parts), "; ".join(a for _, a in parts)


def explain_measurements(planes, points, frames, *, tolerance_mm: float = TOLERANCE_MM) -> tuple[str, str, dict]:
    """The section 4.3 problem of measurements that admit no calibration hypothesis at all.

    Used when RANSAC's minimal samples are all degenerate, so that there is no calibration to
    analyse: the checks are taken on all candidates (lines from their own points, normals
    and the common point from the planes; the common point's angle is seen from the marker
    origin). Returns ``(problem, remedy, checks)``.
    """
    P = np.asarray(planes, float).reshape(-1, 4)
    probe = Calibration(np.eye(3), np.zeros(3), (1.0, 1.0))
    checks = section_43(probe, P, frames, (1, 1), points)
    ang = {k: condition_angle_deg(k, checks) for k in CONDITIONS}
    limit = float(np.degrees(tolerance_mm / LEVER_MM))
    keep = [k for k in CONDITIONS if ang[k] < limit]
    if "one_orientation" in keep:
        keep = [k for k in keep if k not in ("parallel_lines", "parallel_intersections")]
    problem, remedy = advice("+".join(keep) if keep else "unknown")
    return problem, remedy, {k: v for k, v in checks.items() if not k.startswith("_")}
