"""How far the exported calibration moves when the calibration medium's speed of sound is off.

The calibration medium's speed ``c_cal`` (``speed_of_sound_m_s.calibration_medium``: water, from
its temperature) enters every calibration exported for another medium. With the scan-geometry
model (:mod:`planecal.imaging.model`) the recorded echoes are moved along their scan lines by
``c_cal / c0`` before the fit: a speed ``(1 + e)`` times the declared one moves them by a further
``(1 + e)`` (radial remaps compose by multiplying their ratios), and the refinement absorbs it into
the calibration. With the 8-DOF model the fit does not use the speed, but its conversion to the
imaging medium does. Either way the move of the exported calibration (RMS and max over the
image's grid, mm) for a stated 1 % error is an entry of the document's ``sensitivity``, like a
board's square (:mod:`planecal.trust.sensitivity`), computed here by central differences (two LM
refinements from the calibration, milliseconds).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

__all__ = ["SPEED_STEP", "medium_sensitivity"]

#: The stated error: 1 % of the calibration medium's speed (water 6-7 C off, or the wrong medium's table).
SPEED_STEP = 0.01


def _exported(imaging, cal):
    return imaging.for_medium(cal, imaging.imaging_speed).calibration


def medium_sensitivity(cal, imaging, planes, points, image_size) -> dict:
    """The sensitivity entry of ``speed_of_sound_m_s.calibration_medium``.

    Parameters
    ----------
    cal : Calibration
        The refined calibration (for ``imaging.estimate_speed``).
    imaging : planecal.imaging.model.ImagingModel
    planes : (K, 4), points : list of K (k_i, 2)
        The inlier measurements the refinement fitted, in the estimate's display.
    image_size : (w, h)
    """
    from planecal.estimation.refine import refine
    from planecal.geometry import matrix_to_rotvec
    from planecal.trust.metric import image_grid

    grid = image_grid(image_size)
    moved, params = [], []
    for sign in (1.0, -1.0):
        k = 1.0 + sign * SPEED_STEP
        if imaging.kind == "scan_geometry":
            pts = [imaging.geometry.remap(np.asarray(p, float), k) for p in points]
            c = refine(cal, planes, pts).calibration
            im = imaging
        else:
            c, im = cal, replace(imaging, calibration_speed=imaging.calibration_speed * k)
        moved.append(_exported(im, c).image_to_marker(grid))
        # the estimate's move in the refinement's increments (rotation increment, t, ax, ay)
        params.append(np.concatenate([matrix_to_rotvec(c.rotation @ cal.rotation.T), c.translation, c.scale]))
    d = np.linalg.norm(moved[0] - moved[1], axis=1) / 2.0
    return {"number": "speed_of_sound_m_s.calibration_medium", "kind": "medium_speed",
            "value": float(imaging.calibration_speed), "perturbation": "1 %",
            "moves_mm": {"rms": float(np.sqrt(np.mean(d**2))), "max": float(d.max())},
            "response": ((params[0] - params[1]) / 2.0).tolist(),
            "what_moves": f"the calibration exported for the imaging medium ({imaging.imaging_speed:g} m/s)"}
