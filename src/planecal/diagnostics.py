"""Checks of a calibration: observability (paper section 4.3), goodness of fit, verdict.

The question is not "did LM converge" but "do the measurements determine this calibration,
and does the model explain them". Three independent pieces of evidence, all JSON-ready:

* **Observability.** The information matrix ``J^T J / sigma^2`` of the refinement (noise-only)
  is analysed in the metric of *mapped points*: a parameter change ``p`` moves the marker-frame
  point of pixel ``g`` by ``G_g p``; over a grid of the image ``p^T M p`` with
  ``M = mean_g G_g^T G_g`` is its mean square displacement (mm^2). The generalised eigenvectors
  of ``(J^T J / sigma^2, M)`` are the independent directions of the calibration, each with the
  RMS mapped-point standard deviation (mm) it leaves, and each is put in words (which rotation,
  which translation, which scale, in the image's axes). A direction whose *noise-only* standard
  deviation exceeds the tolerance (default 1 mm) is **not determined**: even the optimistic
  noise model cannot fix it to the tolerance; :func:`raise_if_degenerate` refuses the
  calibration. A direction whose misfit-aware (jackknife) standard deviation exceeds the
  tolerance is **poorly determined**: a warning with the standard deviation and the motion
  that fixes it.
* **Section 4.3 conditions**, measured on the inlier measurements: the spread of the image
  lines' directions (all parallel: translation ambiguity along them), how far the plane normals
  (marker frame) are from one common plane (co-planar normals: intersections all parallel,
  translation ambiguity along their common direction), and how far the planes are from one
  common point (scale ambiguity). The undetermined direction is matched against the ambiguity
  each condition predicts, which names the motion problem and its remedy.
* **Goodness of fit.** The refinement's residuals against the noise the measurements report:
  each candidate's scatter about its own fitted line (the segmentation's ``rms_px``) and a
  tracking budget ``tracking_noise_mm`` (the tracker's error at the image along the plane
  normal). A chi-square test per inlier line; far above means the geometry is inconsistent.
"""

from __future__ import annotations

import numpy as np
from scipy.special import chdtrc, chdtri

from planecal.calibration import Calibration
from planecal.errors import DegenerateConfigurationError, PoorlyDeterminedError
from planecal.geometry import skew
from planecal.refine import _stack, residuals_and_jacobian

#: Accuracy a calibration is for (mm): the predicted standard deviation of mapped points is
#: judged against it. 1 mm is the order of the PRA a freehand 3D system is used at.
TOLERANCE_MM = 1.0

#: Tracking error at the image along the plane normal (mm, RMS per frame) that the goodness of
#: fit allows besides the segmentation's scatter. Camera tracking of the 10 mm probe board: the
#: solvePnP pose error of the simulator's corners (0.18 mm, 0.033 deg median; docs/simulation.md)
#: moves a point 100-200 mm from the board by ~0.1-0.2 mm; set 0.25 for an optical tracker
#: specified at 0.25 mm RMS (e.g. NDI Polaris).
TRACKING_NOISE_MM = 0.15

#: Significance of the goodness-of-fit test: a consistent calibration is flagged once in 1000.
GOF_ALPHA = 1e-3

#: Redundancy (independent line constraints minus the 8 parameters) below which a variance
#: estimated from the data is not trustworthy: with nu degrees of freedom the relative standard
#: error of an estimated standard deviation is about 1 / sqrt(2 nu), 25 % at nu = 8.
MIN_REDUNDANCY = 8

AXES = ("lateral (u)", "axial (v)", "elevation (scan-plane normal)")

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
    "unknown": (
        "the measurements constrain this combination weakly (no section 4.3 condition is met)",
        "vary the probe's rotation about all three axes and scan different regions of the plane (section 4.3)",
    ),
}


# --------------------------------------------------------------------------- metric

def image_grid(extent, n: int = 9) -> np.ndarray:
    """``n x n`` pixels (n*n, 2) spanning ``[0, w-1] x [0, h-1]``, ``extent = (w, h)``."""
    w, h = (float(x) for x in extent)
    u, v = np.linspace(0, w - 1, n), np.linspace(0, h - 1, n)
    return np.stack(np.meshgrid(u, v), -1).reshape(-1, 2)


def mapping_jacobian(cal: Calibration, grid) -> np.ndarray:
    """d X_marker / d (delta, t, ax, ay) of each grid pixel, shape (G, 3, 8).

    ``delta`` is the left rotation increment of :mod:`planecal.refine`
    (``R <- exp([delta]x) R``).
    """
    grid = np.asarray(grid, float)
    R, (ax, ay) = cal.rotation, cal.scale
    local = np.stack([ax * grid[:, 0], ay * grid[:, 1], np.zeros(len(grid))], 1) @ R.T
    G = np.zeros((len(grid), 3, 8))
    G[:, :, 0:3] = -np.stack([skew(x) for x in local])
    G[:, :, 3:6] = np.eye(3)
    G[:, :, 6] = R[:, 0] * grid[:, :1]
    G[:, :, 7] = R[:, 1] * grid[:, 1:2]
    return G


def mapping_metric(cal: Calibration, grid) -> np.ndarray:
    """``M`` (8, 8): ``p^T M p`` is the mean square mapped-point displacement (mm^2) of ``p``."""
    G = mapping_jacobian(cal, grid)
    return np.einsum("gki,gkj->ij", G, G) / len(G)


def point_std_mm(cal: Calibration, cov_local: np.ndarray, grid) -> np.ndarray:
    """RMS (sqrt of the trace) standard deviation of each grid pixel's mapped point, (G,) mm."""
    G = mapping_jacobian(cal, grid)
    return np.sqrt(np.clip(np.einsum("gki,ij,gkj->g", G, cov_local, G), 0, None))


def to_local(cal: Calibration, cov_params: np.ndarray) -> np.ndarray:
    """A covariance over ``(rotvec, t, ax, ay)`` mapped to ``(delta, t, ax, ay)``."""
    from planecal.geometry import left_jacobian_inverse, matrix_to_rotvec

    T = np.eye(8)
    T[:3, :3] = np.linalg.inv(left_jacobian_inverse(matrix_to_rotvec(cal.rotation)))
    return T @ cov_params @ T.T


# --------------------------------------------------------------------------- directions

def describe_direction(cal: Calibration, p: np.ndarray, grid) -> dict:
    """A parameter direction (delta, t, ax, ay) in words: its parts and the mm each moves.

    Returns ``{"text": str, "parts": {"rotation"|"translation"|"ax"|"ay": mm}}``: the parts
    moving the mapped points by at least a quarter of the largest part are named, largest
    first (``parts``: RMS mm each part alone moves for a direction of 1 mm RMS; parts can
    partly cancel). The rotation axis and the translation direction are given in the image's
    axes (lateral u, axial v, elevation), the frame the user moves the probe in.
    """
    G = mapping_jacobian(cal, grid)
    R = cal.rotation

    def rms(sel):
        q = np.zeros(8)
        q[sel] = p[sel]
        return float(np.sqrt(np.mean(np.sum((G @ q) ** 2, axis=1))))

    parts = {"rotation": rms(slice(0, 3)), "translation": rms(slice(3, 6)), "ax": rms(6), "ay": rms(7)}
    big = max(parts.values()) or 1.0
    words = []
    for name, mm in sorted(parts.items(), key=lambda kv: -kv[1]):
        if mm < 0.25 * big:
            continue
        if name in ("rotation", "translation"):
            v = R.T @ (p[0:3] if name == "rotation" else p[3:6])
            v = v / (np.linalg.norm(v) or 1.0)
            main = [f"{abs(c):.2f} {AXES[i].split(' ')[0]}" for i, c in enumerate(v) if abs(c) >= 0.3]
            k = int(np.argmax(np.abs(v)))
            where = f"the {AXES[k]} axis" if abs(v[k]) > 0.9 else "(" + ", ".join(main) + ")"
            words.append(f"{name} {'about' if name == 'rotation' else 'along'} {where}")
        else:
            words.append(f"scale {name} ({'lateral' if name == 'ax' else 'axial'} pixel spacing)")
    return {"text": " with ".join(words), "parts": {k: round(v, 6) for k, v in parts.items()}}


def directions(info: np.ndarray, metric: np.ndarray):
    """Generalised eigen-directions of an information matrix in the mapped-point metric.

    Parameters
    ----------
    info : (8, 8)
        Information matrix (inverse covariance) over (delta, t, ax, ay).
    metric : (8, 8)
        :func:`mapping_metric`.

    Returns
    -------
    std_mm : (8,)
        RMS mapped-point standard deviation along each direction, largest first (inf when
        the information matrix is singular along it).
    vectors : (8, 8)
        Columns: the directions in parameter space, scaled to 1 mm RMS displacement.
    """
    L = np.linalg.cholesky(metric)
    Li = np.linalg.inv(L)
    A = Li @ info @ Li.T
    A = 0.5 * (A + A.T)
    mu, W = np.linalg.eigh(A)  # ascending: the worst-determined first
    tiny = 1e-12 * max(abs(mu[-1]), 1e-300)
    std = np.where(mu > tiny, 1.0 / np.sqrt(np.maximum(mu, tiny)), np.inf)
    return std, Li.T @ W


# --------------------------------------------------------------------------- section 4.3

def _line_angles(cal: Calibration, planes, points=None) -> np.ndarray:
    """Directions (rad, mod pi) of the image lines in mm-scaled image coordinates: of the
    detected points' own lines when ``points`` are given, else of the predicted lines."""
    ax, ay = cal.scale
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


def section_43(cal: Calibration, planes, frames, image_size=None, points=None) -> dict:
    """The paper's section 4.3 conditions on the inlier measurements.

    Parameters
    ----------
    cal : Calibration
    planes : (K, 4)
        Marker-frame plane of each inlier measurement.
    frames : (K,)
        Frame id of each.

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
    ang = _line_angles(cal, P, points)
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
    a = float(checks.get("_line_direction", 0.5 * np.angle(np.exp(2j * _line_angles(cal, P)).mean())))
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


# --------------------------------------------------------------------------- goodness of fit

def own_line_rms(points) -> float:
    """RMS distance (px) of points (k, 2) to their own total-least-squares line: the
    candidate's ``rms_px`` as the segmentation reports it."""
    p = np.asarray(points, float).reshape(-1, 2)
    if len(p) < 3:
        return float("nan")
    s = np.linalg.svd(p - p.mean(0), compute_uv=False)
    return float(s[-1] / np.sqrt(len(p)))


def _offset_tilt(r, pts):
    """Least-squares offset ``a`` (px) and tilt ``b`` (px per px) of signed residuals ``r`` (k,)
    along a line's points ``pts`` (k, 2): ``r ~ a + b s``, ``s`` the centred position along
    the points' principal direction. Also ``k``, ``sum s^2`` and the half length (px)."""
    c = pts - pts.mean(0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    sp = c @ vt[0]
    ss = float(sp @ sp)
    a = float(r.mean())
    b = float((sp @ (r - a)) / ss) if ss > 0 else 0.0
    return a, b, len(r), ss, float(0.5 * (sp.max() - sp.min()))


def goodness_of_fit(cal: Calibration, planes, points, *, tracking_noise_mm: float = TRACKING_NOISE_MM,
                    alpha: float = GOF_ALPHA) -> dict:
    """Chi-square test of the residuals against the noise the measurements report.

    Each inlier line ``i`` has ``k_i`` echo points with signed residuals ``r`` to the line the
    calibration predicts. A consistent model leaves, per line, an offset ``a_i`` and a tilt
    ``b_i`` of ``r`` along the line (its two constraints on the calibration), with variances

    - ``Var a_i = s_i^2 / k_i + sigma_t^2`` and
    - ``Var b_i = s_i^2 / sum_j s_ij^2 + (sigma_t / h_i)^2``,

    where ``s_i`` is the candidate's scatter about its own line (the segmentation's
    ``rms_px``), ``s_ij`` the points' positions along the line, ``h_i`` its half length (px)
    and ``sigma_t = tracking_noise_mm / a`` (``a`` the mean pixel spacing) the tracking budget:
    the pose error shifts the whole line by ``sigma_t`` RMS and tilts it so that its ends move by
    ``sigma_t`` RMS relative to its centre. ``X = sum_i a_i^2 / Var a_i + b_i^2 / Var b_i`` is
    chi-square on ``nu = 2 L - 8`` degrees of freedom (the 8 parameters were fitted to the same
    residuals); ``ratio = sqrt(X / nu)`` is about 1 when the model explains the data, and the
    test rejects at ``p < alpha``.

    Returns
    -------
    dict
        ``ratio``, ``critical_ratio``, ``chi2``, ``dof``, ``p_value``, ``rms_px``,
        ``expected_rms_px``, ``segmentation_rms_px`` (median), ``tracking_noise_px``,
        ``tracking_noise_mm``, ``consistent`` (bool, or None when the points carry no scatter:
        end points only).
    """
    s_i = np.array([own_line_rms(p) for p in points])
    if not np.isfinite(s_i).any() or len(points) < 5:
        return {"consistent": None, "reason": "the measurements carry no point scatter (end points only)"}
    s_i = np.where(np.isfinite(s_i), s_i, np.nanmedian(s_i))
    track_px = float(tracking_noise_mm / np.mean(cal.scale))
    X, ms = 0.0, np.empty(len(points))
    for i, (pl, pts) in enumerate(zip(planes, points)):
        n, d, pp = _stack(np.asarray(pl)[None], [pts])
        r, _ = residuals_and_jacobian(cal.rotation, cal.translation, cal.scale, n, d, pp)
        ms[i] = float(np.mean(r ** 2))
        a, b, k, ss, h = _offset_tilt(r, pp)
        var = s_i[i] ** 2 * k / max(k - 2, 1)  # the own-line fit took 2 degrees of freedom
        X += a * a / (var / k + track_px ** 2)
        if ss > 0 and h > 0:
            X += b * b / (var / ss + (track_px / h) ** 2)
    dof = max(2 * len(points) - 8, 1)
    p_value = float(chdtrc(dof, X))
    return {
        "ratio": round(float(np.sqrt(X / dof)), 4),
        "chi2": round(float(X), 3),
        "dof": int(dof),
        "p_value": p_value,
        "critical_ratio": round(float(np.sqrt(chdtri(dof, alpha) / dof)), 4),
        "rms_px": round(float(np.sqrt(np.mean(ms))), 4),
        "expected_rms_px": round(float(np.sqrt(np.mean(s_i ** 2 + track_px ** 2))), 4),
        "segmentation_rms_px": round(float(np.median(s_i)), 4),
        "tracking_noise_px": round(track_px, 4),
        "tracking_noise_mm": float(tracking_noise_mm),
        "consistent": bool(p_value >= alpha),
    }


GOF_ADVICE = (
    "the residuals are {ratio:.2f} x what the segmentation and tracking noise explain (chi-square "
    "p = {p:.1e}): the geometry is inconsistent. Usual causes: a wrong marker square size "
    "(markers.*.square_mm), a wrong phantom pose or plane (phantoms.*), the wrong echo taken for the plane"
)


# --------------------------------------------------------------------------- observability

def information(cal: Calibration, planes, points):
    """``J^T J`` (8, 8) over (delta, t, ax, ay), the number of points and the cost at ``cal``."""
    n, d, p = _stack(planes, points)
    r, J = residuals_and_jacobian(cal.rotation, cal.translation, cal.scale, n, d, p)
    return J.T @ J, len(p), float(r @ r)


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
        # the misfit-aware covariance's own worst directions: eig(L^T C L), p = L^-T w
        L = np.linalg.cholesky(M)
        lam, W = np.linalg.eigh(L.T @ jackknife_cov_local @ L)
        misfit = []
        for k in np.argsort(lam)[::-1]:
            s = float(np.sqrt(max(lam[k], 0.0)))
            entry = {"std_mm": round(s, 5), "status": "poorly determined" if s > tolerance_mm else "determined"}
            if entry["status"] != "determined" or not misfit:
                p = np.linalg.solve(L.T, W[:, k])
                entry.update(_explain(cal, p, p, grid, checks, planes, M, tolerance_mm))
            misfit.append(entry)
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


# --------------------------------------------------------------------------- all together

def assess(cal: Calibration, planes, points, frames, *, where: str, image_size=None, rms_px: float | None = None,
           tolerance_mm: float = TOLERANCE_MM, tracking_noise_mm: float = TRACKING_NOISE_MM,
           uncertainty: bool = True) -> tuple[dict, dict | None, list]:
    """Diagnose a refined calibration; refuse it when the motion does not determine it.

    Parameters
    ----------
    cal : Calibration
        The refined calibration (or, when the refinement itself found the normal equations
        singular, the RANSAC one: the analysis then names the cause of the refusal).
    planes : (K, 4), points : list of K (k_i, 2), frames : (K,)
        The inlier measurements the refinement fitted.
    where : str
        Names the sequence and frames in the refusal.
    image_size : (w, h), optional
        The image the mapped-point std is judged over (default: the extent of the points).
    rms_px : float, optional
        Noise level of the noise-only information matrix (default: the RMS residual at ``cal``).
    uncertainty : bool
        Compute the jackknife (the misfit-aware uncertainty and the "poorly determined" warnings).

    Returns
    -------
    (diagnostics, uncertainty, warnings)
        ``diagnostics``: ``observability``, ``section_4_3``, ``goodness_of_fit``,
        ``uncertainty_trust`` and ``warnings``; ``uncertainty``: :func:`planecal.uncertainty.jackknife`
        without its per-pixel and covariance arrays (or None); ``warnings``: the texts.

    Raises
    ------
    DegenerateConfigurationError
        When a direction is not determined (:func:`raise_if_degenerate`).
    """
    from planecal.uncertainty import jackknife

    planes = np.asarray(planes, float).reshape(-1, 4)
    if image_size is None:
        allp = np.concatenate([np.asarray(p, float).reshape(-1, 2) for p in points])
        image_size = (float(np.ceil(allp[:, 0].max())) + 1, float(np.ceil(allp[:, 1].max())) + 1)
    grid = image_grid(image_size)
    JtJ, m, cost = information(cal, planes, points)
    sigma2 = (rms_px ** 2) if rms_px is not None else cost / max(m - 8, 1)
    checks = section_43(cal, planes, frames, image_size, points)
    obs = observability(cal, JtJ / max(sigma2, 1e-300), grid, checks, planes, tolerance_mm=tolerance_mm)
    public_checks = {k: v for k, v in checks.items() if not k.startswith("_")}
    diag = {"section_4_3": public_checks, "observability": obs}
    raise_if_degenerate(obs, where)

    warnings = []
    n_lines = len(planes)
    redundancy = 2 * n_lines - 8
    trust = {"n_inlier_frames": checks["n_frames"], "n_measurements": n_lines, "redundancy": int(redundancy),
             "min_redundancy": MIN_REDUNDANCY, "trustworthy": bool(redundancy >= MIN_REDUNDANCY)}
    # one Gauss-Newton step per replicate agrees with full LM refits to ~2 % from 8 redundant
    # constraints on; below, a replicate is (nearly) exactly determined and far from the
    # solution, where only LM is right (and cheap: few frames)
    refit = "gauss_newton" if trust["trustworthy"] else "lm"
    unc = jackknife(cal, planes, points, frames, grid, refit=refit) if uncertainty else None
    if unc is not None:
        obs_j = observability(cal, JtJ / max(sigma2, 1e-300), grid, checks, planes, tolerance_mm=tolerance_mm,
                              jackknife_cov_local=np.asarray(unc["cov_local"]))
        obs["misfit_directions"] = obs_j["misfit_directions"]
        for d in obs["misfit_directions"] or []:
            if d["status"] == "poorly determined":
                warnings.append(
                    f"poorly determined: {d['text']} has a misfit-aware (jackknife) mapped-point std of "
                    f"{d['std_mm']:.2f} mm > {tolerance_mm:g} mm ({d['problem']}); {d['advice']}"
                )
                break
    if unc is not None and unc.get("n_failed"):
        warnings.append(
            f"poorly determined: frames {unc['failed_frames']} are essential (removing one leaves the calibration "
            "undetermined), so the jackknife could not assess them; add frames with more varied probe motion"
        )
    if not trust["trustworthy"]:
        warnings.append(
            f"only {n_lines} inlier line measurements ({checks['n_frames']} frames) for 8 parameters: "
            f"{redundancy} redundant constraints < {MIN_REDUNDANCY}, so the stated uncertainty and the "
            f"goodness of fit are not trustworthy; add frames (at least {(8 + MIN_REDUNDANCY + 1) // 2} single-plane "
            "frames, better 15 or more)"
        )
    gof = goodness_of_fit(cal, planes, points, tracking_noise_mm=tracking_noise_mm)
    diag["goodness_of_fit"] = gof
    if gof.get("consistent") is False:
        warnings.append(GOF_ADVICE.format(ratio=gof["ratio"], p=gof["p_value"]))
    diag["uncertainty_trust"] = trust
    diag["warnings"] = list(warnings)
    if unc is not None:
        unc = {k: v for k, v in unc.items() if k not in ("point_std_mm",)}
        unc["trustworthy"] = trust["trustworthy"]
    return diag, unc, warnings


def verdict(ransac_confident: bool, warnings, informational=()) -> dict:
    """``confident``: True when nothing is known to be wrong with the calibration.

    That is: RANSAC reached its confidence before its iteration bound, every direction of the
    calibration is determined to the tolerance by the misfit-aware uncertainty, the residuals
    pass the goodness-of-fit test, the redundancy suffices for the uncertainty to be
    trustworthy, and no plausibility check (inlier share, scales) failed. ``reasons`` lists
    what failed. ``informational`` warnings are reported but are not reasons (a second surface
    that the first-echo rule resolved: the choice is made by the physics, not guessed).
    """
    reasons = [w for w in warnings if w not in set(informational)]
    if not ransac_confident and not any("iteration bound" in w for w in reasons):
        reasons.append("RANSAC stopped at its iteration bound")
    return {"confident": not reasons, "reasons": reasons}


def diagnostics_markdown(sequences: dict, dataset: str) -> str:
    """A report section on the diagnostics of each sequence's all-frame calibration.

    Parameters
    ----------
    sequences : dict
        ``{sequence: calibration dict}`` as ``calibration_all.json`` holds them
        (:meth:`CalibrationOutcome.to_dict` plus ``kind``).
    """
    L = [f"# Calibration diagnostics: {dataset}", "",
         "Checks of each sequence's all-frame calibration (`diagnostics` and `uncertainty` in calibration.json). "
         "Directions are the independent parameter combinations, with the RMS standard deviation (mm) of the "
         "mapped points over the image they leave: noise-only (from the refinement's information matrix) and "
         "misfit-aware (jackknife over frames). A direction above the tolerance is not determined (noise-only: "
         "the calibration is refused) or poorly determined (jackknife: a warning). Section 4.3 checks: 0 means "
         "the degenerate configuration.", ""]
    for name, d in sequences.items():
        dg, u = d.get("diagnostics") or {}, d.get("uncertainty")
        L.append(f"## {name}")
        L.append("")
        if not dg:
            L += ["no diagnostics recorded", ""]
            continue
        obs, c, g = dg.get("observability", {}), dg.get("section_4_3", {}), dg.get("goodness_of_fit", {})
        L.append(f"- confident: **{'yes' if dg.get('confident') else 'no'}**")
        if obs.get("directions"):
            w = obs["directions"][0]
            L.append(f"- worst direction (noise-only): {w.get('text', '')}: {w['std_mm']:.3g} mm "
                     f"(tolerance {obs['tolerance_mm']:g} mm; condition {obs.get('condition') or float('nan'):.3g})")
            md = obs.get("misfit_directions")
            if md:
                L.append(f"- worst direction (jackknife): {md[0].get('text', '')}: {md[0]['std_mm']:.3g} mm")
        if u and "point_error_mm" in u:
            pe = u["point_error_mm"]
            L.append(f"- misfit-aware mapped-point std: p50 {pe['p50']:.3f} mm, p95 {pe['p95']:.3f} mm "
                     f"({u['n_replicates']} replicates; trustworthy: {'yes' if u.get('trustworthy') else 'no'})")
        if c.get("line_angle_spread_deg") is not None:
            cp = c.get("common_point_angle_deg")
            L.append(f"- section 4.3: image-line directions spread {c['line_angle_spread_deg']:.2f} deg; normals out of a "
                     f"common plane {c['normal_out_of_plane_deg']:.2f} deg; planes from a common point "
                     f"{'n/a' if cp is None else f'{cp:.2f} deg'}; normals spread {c['normal_spread_deg']:.2f} deg")
        if g.get("consistent") is not None:
            L.append(f"- goodness of fit: residuals {g['ratio']:.2f} x the reported noise (critical {g['critical_ratio']:.2f}, "
                     f"chi-square {g['chi2']:.1f} on {g['dof']} dof, p = {g['p_value']:.2g}): "
                     f"{'consistent' if g['consistent'] else 'INCONSISTENT'}")
        for w in dg.get("warnings", []):
            L.append(f"- WARNING: {w}")
        L.append("")
    return "\n".join(L) + "\n"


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
