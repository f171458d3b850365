"""The judgement of a competing surface: information, or a warning that the choice is open.

:func:`planecal.estimation.competing.check_competing` searches the candidates RANSAC's model
left unused for a second consistent model and keeps the shallower one (the phantom's surface
is the first echo). Whether that choice is the physics' or a guess is decided here:

- **resolved** (recorded in ``diagnostics.competing_models`` and the report, not a warning,
  not a reason): RANSAC's own best model was kept, the competitor lies deeper along the scan
  lines (the depth is known: the two share frames), and its lines run near-parallel to the
  kept model's (median image angle at most the physics prior's ``max_angle_deg``, 8 deg: back
  faces run within 0.3 deg, reverberations within 5.1 deg in the default session). That is a
  plate's back face or a reverberation, and the first-echo rule confirms what RANSAC found.
  How many frames the competitor explains does not matter then: a strong back face explains
  all of them.
- **open** (a warning, and a reason not to be confident): RANSAC's own best model was the
  deeper one and was replaced; or the two share no frame, so which is deeper is unknown; or the
  competitor's lines are not near-parallel to the kept ones (not a back face or a
  reverberation, so the first-echo rule does not apply).
"""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration

#: The physics prior's near-parallel bound (config ``candidate_prior.max_angle_deg``'s default).
MAX_ANGLE_DEG = 8.0


def _model(m: dict) -> Calibration:
    return Calibration(np.asarray(m["rotation"], float), np.asarray(m["translation"], float), np.asarray(m["scale"], float))


def line_angle_deg(kept: dict, other: dict, arr, inliers) -> float | None:
    """Median image angle (deg) between the two models' lines of the kept model's inlier
    measurements (the plane of each, as each model maps it); None when no line exists."""
    idx = np.flatnonzero(inliers)
    if not len(idx):
        return None
    la = _model(kept).plane_to_image_line(arr.planes[idx])
    lb = _model(other).plane_to_image_line(arr.planes[idx])
    c = np.abs(np.sum(la[:, :2] * lb[:, :2], axis=1))
    ok = np.isfinite(c)
    return float(np.degrees(np.median(np.arccos(np.clip(c[ok], 0.0, 1.0))))) if ok.any() else None


def judge_competitor(record: dict, arr, inliers, *, max_angle_deg: float = MAX_ANGLE_DEG) -> tuple[dict, str | None]:
    """Decide whether a competing surface was resolved by the physics.

    Parameters
    ----------
    record : dict
        ``diagnostics["competing_models"]`` as :func:`check_competing` writes it.
    arr : planecal.measurements.plane_lines.MeasurementArrays
        The measurements given to RANSAC.
    inliers : ndarray (M,) bool
        The kept model's inliers over ``arr``.
    max_angle_deg : float
        Near-parallel bound.

    Returns
    -------
    (dict, str or None)
        Keys to add to the record (``resolved``, ``line_angle_deg``, ``note``: the report's
        line, or ``open_because``) and the warning (None when resolved or nothing was found).
    """
    models = record.get("models") or []
    if not record.get("found") or len(models) != 2:
        return {}, None
    kept = next(m for m in models if m.get("kept"))
    other = next(m for m in models if not m.get("kept"))
    angle = line_angle_deg(kept, other, arr, inliers)
    depth, unit = record.get("depth_offset"), record.get("depth_unit", "mm")
    n_frames = len(np.unique(arr.frames))
    shared = f"{len(other['inlier_frames'])} of {n_frames} frames"
    gap = "an unknown distance" if depth is None else f"{depth:.1f} {unit}"
    ang = "unknown" if angle is None else f"{angle:.1f} deg"
    why = None
    if kept.get("role") != "ransac":
        why = "RANSAC's best model was the deeper one and was replaced by the shallower"
    elif depth is None:
        why = "the two models share no frame, so which surface is deeper is unknown"
    elif angle is None or angle > max_angle_deg:
        why = (f"the second model's lines are {ang} from the kept ones' (more than {max_angle_deg:g} deg: not a back "
               "face or a reverberation, so the first-echo rule does not decide)")
    add = {"resolved": why is None, "line_angle_deg": angle}
    if why is None:
        add["note"] = (f"a second consistent surface {gap} deeper along the scan lines, near-parallel ({ang}), explains "
                       f"{shared} ({record.get('offset_mm', float('nan')):.1f} mm apart over the image): a back face or "
                       "a reverberation; RANSAC's model is the first echo and was kept")
        return add, None
    add["open_because"] = why
    warning = (f"two consistent surfaces: {why}; the other explains {shared} with lines {gap} from the kept one's "
               f"along the scan lines, {ang} apart in angle ({record.get('offset_mm', float('nan')):.1f} mm apart over "
               f"the image); kept the shallower ({len(kept['inlier_frames'])} inlier frames). If the phantom's surface "
               "is the deeper echo (a membrane or film above it), set candidate_prior.enabled and "
               "competing_models.enabled to false; in any case check the calibration against a wire phantom")
    return add, warning
