"""Split-half repeatability of the unknown-plane calibration.

``n_halves`` random halves of the frames are drawn (each half independently); each is calibrated
from scratch (RANSAC, LM: nothing is carried over from the all-frame calibration) and the
spread of each parameter, and of the marker-frame position of image points across the image,
is taken over all the half-calibrations. The halves are drawn from the same F frames, so their
spread estimates the standard error of the all-frame calibration itself (for a mean, the
variance of a random half is ``(S^2 / (F/2)) (1 - 1/2) = S^2 / F``: halving the frames and the
finite-population factor cancel), directly comparable to the frame jackknife; two independent
recordings of F/2 frames each would differ by sqrt(2) times more. Like the jackknife it
contains what the formal covariance misses (errors correlated within a frame, model misfit),
and not what all frames share (a tracker bias, a wrong speed of sound, a curved floor).
"""

from __future__ import annotations

import logging

import numpy as np

from planecal.errors import PlanecalError
from planecal.geometry import matrix_to_rotvec
from planecal.unknown_plane.procedure import calibrate_unknown_plane
from planecal.unknown_plane.uncertainty import image_grid

log = logging.getLogger(__name__)


def split_half(frames, *, options=None, image_size, reference=None, progress=None, **kwargs) -> dict:
    """Calibrate ``n_halves`` random halves of ``frames`` and summarise the spread.

    Parameters
    ----------
    frames : list of PoseFrame
    options : PlaneUnknownOptions, optional
        ``unknown_plane.repeatability_halves`` random halves (each ``len(frames) // 2`` frames
        drawn without replacement, seeded by ``ransac.seed``), each calibrated with
        ``unknown_plane.repeatability_min_iterations`` and
        ``repeatability_points_per_line`` echo points per line.
    image_size : (w, h)
        The image, for the grid of reconstructed points (5 x 5 over the whole image).
    reference : UnknownPlaneOutcome, optional
        The all-frame calibration: the parameter spreads are reported about it as well.
    kwargs
        Passed to :func:`calibrate_unknown_plane`.

    Returns
    -------
    dict
        JSON-ready: ``n_calibrated`` halves and ``failed`` (with reasons), per parameter
        ``std`` and ``range`` over the halves (rotation as the angle to the mean rotation,
        deg; translation mm; scales mm/px; plane normal angle deg and offset mm), and
        ``points``: per grid point the 3-D standard deviation of its marker-frame position
        (``rms_mm``, ``max_mm``, ``grid_px``, ``per_point_mm``).
    """
    from planecal.unknown_plane.options import PlaneUnknownOptions

    base = options if options is not None else PlaneUnknownOptions()
    upo = base.unknown_plane
    n_halves = upo.repeatability_halves
    options = base.replace(unknown_plane={"min_iterations": upo.repeatability_min_iterations})
    kwargs.setdefault("max_points_per_line", upo.repeatability_points_per_line)
    frames = list(frames)
    rng = np.random.default_rng(base.ransac.seed)
    F = len(frames)
    cals, planes, failed = [], [], []
    for s in range(n_halves):
        half = np.sort(rng.permutation(F)[: F // 2])
        sub = [frames[i] for i in half]
        try:
            half_options = options.replace(ransac={"seed": int(rng.integers(2**31))})
            up = calibrate_unknown_plane(sub, jackknife=False, options=half_options, **kwargs)
        except PlanecalError as exc:
            failed.append(f"half {s}: {type(exc).__name__}: {exc}")
            continue
        cals.append(up.calibration)
        planes.append(up.plane)
        if progress is not None:
            progress()
    if len(cals) < 2:
        raise PlanecalError(f"split-half repeatability: only {len(cals)} halves calibrated ({failed[:2]})")
    R = np.stack([c.rotation for c in cals])
    from scipy.spatial.transform import Rotation

    Rm = Rotation.from_matrix(R).mean().as_matrix()
    ang = np.degrees(np.linalg.norm(matrix_to_rotvec(np.einsum("kij,lj->kil", R, Rm)), axis=1))
    rv = np.degrees(matrix_to_rotvec(np.einsum("kij,lj->kil", R, Rm)))
    t = np.stack([c.translation for c in cals])
    sc = np.stack([c.scale for c in cals])
    P = np.stack(planes)
    nm = P[:, :3].mean(axis=0)
    nm /= np.linalg.norm(nm)
    n_ang = np.degrees(np.arccos(np.clip(P[:, :3] @ nm, -1, 1)))
    grid = image_grid(image_size)
    X = np.stack([grid @ c.h.T + c.translation for c in cals])
    sd = np.sqrt(np.sum(np.var(X, axis=0, ddof=1), axis=1))

    def stat(x):
        x = np.asarray(x, float)
        return {"mean": float(x.mean()), "std": float(x.std(ddof=1)), "range": float(x.max() - x.min())}

    out = {
        "n_halves": int(n_halves),
        "n_calibrated": len(cals),
        "frames_per_half": F // 2,
        "failed": failed,
        "parameters": {
            "rotation_angle_to_mean_deg": {"rms": float(np.sqrt(np.mean(ang**2))), "max": float(ang.max())},
            **{f"r{a}_deg": stat(rv[:, k]) for k, a in enumerate("xyz")},
            **{f"t{a}_mm": stat(t[:, k]) for k, a in enumerate("xyz")},
            "ax_mm_per_px": stat(sc[:, 0]),
            "ay_mm_per_px": stat(sc[:, 1]),
            "plane_normal_angle_to_mean_deg": {"rms": float(np.sqrt(np.mean(n_ang**2))), "max": float(n_ang.max())},
            "plane_d_mm": stat(P[:, 3]),
        },
        "points": {"rms_mm": float(np.sqrt(np.mean(sd**2))), "max_mm": float(sd.max()),
                   "grid_px": grid.tolist(), "per_point_mm": sd.tolist()},
    }
    if reference is not None:
        c0 = reference.calibration
        X0 = grid @ c0.h.T + c0.translation
        dev = np.linalg.norm(X - X0, axis=2)
        out["points"]["rms_to_all_frames_mm"] = float(np.sqrt(np.mean(dev**2)))
    return out
