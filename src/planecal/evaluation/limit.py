"""The accuracy limit: Cramer-Rao lower bound (CRLB) of the 8 calibration parameters.

The bound is built from the measurement model alone, independently of the estimator it
judges (:mod:`planecal.estimation.refine` is not used): its Jacobians are central finite differences
of the forward model, the signed distance of a measured line point to the image line the
calibration predicts for the frame's marker-frame plane (:meth:`Calibration.plane_to_image_line`,
the model's definition).

Measurement model, per frame ``i`` with marker-frame plane ``P_i`` and points ``p_ik`` on
its image line:

    r_ik = dist(p_ik, line(theta, P_i(xi_i, zeta))) + e_ik

* ``e_ik ~ N(0, line_px^2)``, independent: the line-point noise perpendicular to the line
  (or, for frames measured by their two end points, a 2 x 2 ``endpoint_cov``: the errors of
  a line fitted to many echo points are correlated at its two ends);
* ``xi_i ~ N(0, pose_cov)``, independent per frame: the probe-marker pose error, as a right
  perturbation ``T_est = T_true @ [R(omega), tau]`` (``xi = (omega rad, tau mm)`` in the
  marker frame), which moves the marker-frame plane to ``[R(omega), tau]^-1 P_i``;
* ``zeta ~ N(0, phantom_pose_cov)``, one for all frames: the phantom-marker pose error (a
  right perturbation of ``camera_from_phantom``), which moves every frame's plane.

``theta = (rotvec (rad), t (mm), ax, ay (mm/px))`` as :meth:`Calibration.params` orders them.
Linearised at the truth, the residuals are Gaussian with covariance
``C = blockdiag(line_px^2 I + K_i pose_cov K_i^T) + G phantom_pose_cov G^T`` and the Fisher
information is ``J^T C^-1 J`` (the pose errors are nuisance noise, marginalised). Its inverse
bounds the covariance of any unbiased estimator; an estimator that ignores the pose noise's
correlation within a frame (an unweighted least-squares fit) can only be above it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planecal.calibration import Calibration
from planecal.geometry import invert_rigid, make_transform, matrix_to_rotvec, rotvec_to_matrix, transform_planes

_STEP = np.array([1e-6] * 3 + [1e-4] * 3 + [1e-7] * 2)  # finite-difference steps: rad, mm, mm/px
_POSE_STEP = np.array([1e-6] * 3 + [1e-4] * 3)


@dataclass(frozen=True)
class NoiseModel:
    """The measurement noise of the bound.

    Attributes
    ----------
    line_px : float
        Standard deviation (px) of each line point's offset perpendicular to the line.
    pose_cov : ndarray, shape (6, 6)
        Covariance of the per-frame probe-marker pose error ``(omega rad, tau mm)``.
    phantom_pose_cov : ndarray, shape (6, 6)
        Covariance of the phantom-marker pose error, shared by all frames.
    endpoint_cov : ndarray, shape (2, 2), optional
        Covariance of the perpendicular errors at a frame's two measurement points, used
        instead of ``line_px^2 I`` (every frame then has exactly two points).
    """

    line_px: float
    pose_cov: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    phantom_pose_cov: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    endpoint_cov: np.ndarray | None = None

    def line_cov(self, k: int) -> np.ndarray:
        """The line-noise covariance (k, k) of a frame with k points."""
        if self.endpoint_cov is None:
            return self.line_px**2 * np.eye(k)
        if k != 2:
            raise ValueError(f"NoiseModel: endpoint_cov needs two points per frame, got {k}")
        return np.asarray(self.endpoint_cov, float)

    def to_dict(self) -> dict:
        return {"line_px": float(self.line_px), "pose_cov": np.asarray(self.pose_cov).tolist(),
                "phantom_pose_cov": np.asarray(self.phantom_pose_cov).tolist(),
                "endpoint_cov": None if self.endpoint_cov is None else np.asarray(self.endpoint_cov).tolist()}


def pose_perturbation(xi) -> np.ndarray:
    """The rigid (4, 4) ``[R(omega), tau]`` of a pose error ``xi = (omega, tau)``."""
    xi = np.asarray(xi, float)
    return make_transform(rotvec_to_matrix(xi[:3]), xi[3:6])


def pose_error(T_est, T_true) -> np.ndarray:
    """Pose errors ``xi`` (..., 6) with ``T_est = T_true @ pose_perturbation(xi)``."""
    D = invert_rigid(np.asarray(T_true, float)) @ np.asarray(T_est, float)
    return np.concatenate([matrix_to_rotvec(D[..., :3, :3]), D[..., :3, 3]], axis=-1)


def pose_error_covariance(T_est, T_true) -> np.ndarray:
    """Second moment (6, 6) of the pose errors of (F, 4, 4) tracked poses against the truth
    (about zero, so a systematic error counts as noise)."""
    xi = pose_error(T_est, T_true).reshape(-1, 6)
    if len(xi) == 0:
        raise ValueError("pose_error_covariance: no poses")
    return xi.T @ xi / len(xi)


def _stack(planes, points):
    planes = np.asarray(planes, float).reshape(-1, 4)
    pts = [np.asarray(p, float).reshape(-1, 2) for p in points]
    if len(pts) != len(planes):
        raise ValueError(f"limit: {len(planes)} planes but {len(pts)} point arrays")
    idx = np.concatenate([np.full(len(p), i) for i, p in enumerate(pts)]) if pts else np.zeros(0, int)
    return planes, np.concatenate(pts) if pts else np.zeros((0, 2)), idx.astype(int)


def _residuals(params, planes, points, idx) -> np.ndarray:
    """Signed distances (m,) of the points to the lines the calibration predicts for their
    frames' planes (``planes[idx]``)."""
    lines = Calibration.from_params(params).plane_to_image_line(planes)[idx]
    return np.sum(points * lines[:, :2], axis=1) + lines[:, 2]


def _jac(f, x0, steps) -> np.ndarray:
    cols = []
    for j, h in enumerate(steps):
        e = np.zeros_like(x0)
        e[j] = h
        cols.append((f(x0 + e) - f(x0 - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def measurement_jacobians(cal: Calibration, planes, points, marker_from_phantom=None):
    """Jacobians of all residuals at the truth, by central differences of the forward model.

    Parameters
    ----------
    cal : Calibration
    planes : (F, 4)
    points : sequence of F arrays (k_i, 2)
    marker_from_phantom : (F, 4, 4), optional

    Returns
    -------
    J : (m, 8) over theta; K : (m, 6) of each residual over its own frame's probe pose
    error; G : (m, 6) over the shared phantom pose error (zeros without
    ``marker_from_phantom``); idx : (m,) the frame of each residual.
    """
    planes, pts, idx = _stack(planes, points)
    theta = cal.params()
    J = _jac(lambda th: _residuals(th, planes, pts, idx), theta, _STEP)
    # every frame's residuals depend on its own pose error only: perturb all frames at once
    K = _jac(lambda xi: _residuals(theta, transform_planes(invert_rigid(pose_perturbation(xi)), planes), pts, idx),
             np.zeros(6), _POSE_STEP)
    if marker_from_phantom is None:
        G = np.zeros((len(pts), 6))
    else:
        M = np.asarray(marker_from_phantom, float).reshape(-1, 4, 4)
        plane_ph = transform_planes(invert_rigid(M), planes)
        G = _jac(lambda z: _residuals(theta, transform_planes(M @ pose_perturbation(z), plane_ph), pts, idx),
                 np.zeros(6), _POSE_STEP)
    return J, K, G, idx


def frame_information(cal: Calibration, planes, points, noise: NoiseModel, marker_from_phantom=None):
    """Each frame's additive Fisher terms, so that any subset of frames is summed cheaply.

    Returns
    -------
    A : (F, 8, 8) ``J_i^T B_i^-1 J_i``; U : (F, 8, 6) ``J_i^T B_i^-1 G_i``; W : (F, 6, 6)
    ``G_i^T B_i^-1 G_i``, with ``B_i`` the frame's line and probe-pose noise covariance.
    """
    if not noise.line_px > 0 and noise.endpoint_cov is None:
        raise ValueError(f"fisher_information: line_px must be > 0, got {noise.line_px}")
    S_t = np.asarray(noise.pose_cov, float)
    J, K, G, idx = measurement_jacobians(cal, planes, points, marker_from_phantom)
    nf = len(np.asarray(planes).reshape(-1, 4))
    A, U, W = np.zeros((nf, 8, 8)), np.zeros((nf, 8, 6)), np.zeros((nf, 6, 6))
    for i in range(nf):
        s = idx == i
        if not s.any():
            continue
        B = noise.line_cov(int(s.sum())) + K[s] @ S_t @ K[s].T
        Bi_J = np.linalg.solve(B, J[s])
        A[i] = J[s].T @ Bi_J
        U[i] = Bi_J.T @ G[s]
        W[i] = G[s].T @ np.linalg.solve(B, G[s])
    return A, U, W


def combine_information(A, U, W, phantom_pose_cov=None) -> np.ndarray:
    """The Fisher information (8, 8) of a set of frames from their terms (summed over the
    first axis); the shared phantom error enters by Woodbury (it correlates all frames)."""
    F = np.sum(A, axis=0)
    S_p = None if phantom_pose_cov is None else np.asarray(phantom_pose_cov, float)
    if S_p is not None and np.any(S_p):
        Us, Ws = np.sum(U, axis=0), np.sum(W, axis=0)
        F = F - Us @ S_p @ np.linalg.solve(np.eye(6) + Ws @ S_p, Us.T)
    return 0.5 * (F + F.T)


def fisher_information(cal: Calibration, planes, points, noise: NoiseModel, marker_from_phantom=None) -> np.ndarray:
    """Fisher information (8, 8) of theta at ``cal`` (the truth).

    Parameters
    ----------
    cal : Calibration
        The true calibration.
    planes : (F, 4)
        True marker-frame plane of each frame.
    points : sequence of F arrays (k_i, 2)
        Where each frame's line is measured, px (points on the true line).
    noise : NoiseModel
    marker_from_phantom : (F, 4, 4), optional
        Needed for the phantom-pose term.
    """
    shared = marker_from_phantom is not None and bool(np.any(noise.phantom_pose_cov))
    A, U, W = frame_information(cal, planes, points, noise, marker_from_phantom if shared else None)
    return combine_information(A, U, W, noise.phantom_pose_cov if shared else None)


def covariance_from_information(F) -> np.ndarray:
    """The inverse of a Fisher information (8, 8).

    Raises
    ------
    numpy.linalg.LinAlgError
        The frames do not determine all 8 parameters (singular information).
    """
    d = np.sqrt(np.clip(np.diag(F), 0, None))
    if not np.all(d > 0) or np.linalg.cond(F / np.outer(d, d)) > 1e12:
        raise np.linalg.LinAlgError("crlb: the frames do not determine all 8 parameters")
    return np.linalg.inv(F)


def crlb(cal: Calibration, planes, points, noise: NoiseModel, marker_from_phantom=None) -> np.ndarray:
    """The bound (8, 8) on the covariance of theta: the inverse Fisher information.

    Raises
    ------
    numpy.linalg.LinAlgError
        The frames do not determine all 8 parameters (singular information).
    """
    return covariance_from_information(fisher_information(cal, planes, points, noise, marker_from_phantom))


def image_grid(image_size=(640, 480), n: int = 9) -> np.ndarray:
    """The n x n pixel grid (n^2, 2) over the image (as :func:`calibration_error` uses)."""
    u = np.linspace(0, image_size[0] - 1, n)
    v = np.linspace(0, image_size[1] - 1, n)
    return np.stack(np.meshgrid(u, v), -1).reshape(-1, 2)


def mapped_point_jacobian(cal: Calibration, uv) -> np.ndarray:
    """Jacobians (P, 3, 8) over theta of the marker-frame points that pixels (P, 2) map to,
    by central differences of :meth:`Calibration.image_to_marker`."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    J = _jac(lambda th: Calibration.from_params(th).image_to_marker(uv).ravel(), cal.params(), _STEP)
    return J.reshape(len(uv), 3, 8)


def mapped_point_covariance(cal: Calibration, cov, uv) -> np.ndarray:
    """Covariances (P, 3, 3) of the marker-frame points that pixels (P, 2) map to, from a
    parameter covariance (8, 8)."""
    J = mapped_point_jacobian(cal, uv)
    return np.einsum("pij,jk,plk->pil", J, np.asarray(cov, float), J)


def mapped_rms_mm(cal: Calibration, cov, image_size=(640, 480)) -> float:
    """Expected RMS (mm) over the 9 x 9 image grid of the mapped-point error: the bound's
    counterpart of ``calibration_error(...).mapping_rms_mm``."""
    C = mapped_point_covariance(cal, cov, image_grid(image_size))
    return float(np.sqrt(np.mean(np.trace(C, axis1=1, axis2=2))))


def rotation_rms_deg(cal: Calibration, cov) -> float:
    """Expected rotation error angle (RMS, deg) from a parameter covariance: the angle of
    ``R_true^T R`` is the norm of ``log(R_true^T R(rotvec))``, linearised at the truth."""
    w0, R0 = cal.params()[:3], cal.rotation
    h = np.asarray(_STEP[:3], float)
    # the central differences of _jac, the six rotations at once (one call: each product is a
    # little off orthogonal, which sends matrix_to_rotvec through its SVD path)
    V = matrix_to_rotvec(R0.T @ rotvec_to_matrix(np.concatenate([w0 + np.diag(h), w0 - np.diag(h)])))
    J = ((V[:3] - V[3:]) / (2 * h)[:, None]).T
    return float(np.degrees(np.sqrt(np.trace(J @ np.asarray(cov)[:3, :3] @ J.T))))


def translation_rms_mm(cov) -> float:
    """Expected translation error (RMS, mm) from a parameter covariance."""
    return float(np.sqrt(np.trace(np.asarray(cov)[3:6, 3:6])))
