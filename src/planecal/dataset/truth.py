"""The ground-truth calibration of a simulated dataset for a given speed of sound.

``ground_truth.yaml`` holds the 8-DOF calibration that best fits the simulated scanner's exact
pixel -> marker map in the calibration medium (``calibration``), at the scanner's own speed
(``calibration_nominal``: exact, the display grid) and in the validation medium
(``calibration_validation``). A calibration is judged against the truth for the medium it is
for (:class:`planecal.imaging.model.ImagingModel`: the scanner's speed with the scan-geometry
model, the calibration medium's with the 8-DOF one); :func:`truth_for_speed` picks it, or fits
it for another speed from the simulated probe (``ultrasound_model``, ``marker_from_probe``).
Evaluation code only: never read by an estimation step.
"""

from __future__ import annotations

import numpy as np

__all__ = ["truth_for_speed"]

_STORED = (("scanner_speed_m_s", "calibration_nominal"), ("speed_calibration_medium_m_s", "calibration"),
           ("speed_validation_medium_m_s", "calibration_validation"))


def truth_for_speed(gt: dict, speed_m_s: float):
    """The true :class:`~planecal.Calibration` for images taken at ``speed_m_s`` m/s.

    Parameters
    ----------
    gt : dict
        :func:`planecal.dataset.load_ground_truth` of a simulated dataset.
    speed_m_s : float

    Returns
    -------
    planecal.Calibration
        The stored one whose medium has that speed, else the best 8-DOF fit over the fan of
        the simulated probe's exact map at that speed.
    """
    from planecal.calibration import Calibration

    model = gt.get("ultrasound_model") or {}
    for speed_key, cal_key in _STORED:
        if model.get(speed_key) is not None and float(model[speed_key]) == float(speed_m_s) and cal_key in gt:
            return Calibration.from_dict(gt[cal_key])
    from planecal.simulate.probe import ProbeModel, fit_calibration

    probe = ProbeModel.from_config(gt["simulation_config"])
    return fit_calibration(probe, np.asarray(gt["marker_from_probe"], float), float(speed_m_s)).calibration
