"""Plausible ranges of the physical quantities of a dataset, and the unit slips they catch.

A number can be finite and positive and still be wrong by a factor of 1000: a scanner speed
of sound of 1.54 (km/s, not m/s), a depth of 0.13 (m, not mm), a spacing of 0.0002 (m/px).
Each quantity has a range wide enough for every real acquisition; a value outside it is
refused with the range and, when multiplying by a usual unit factor lands inside it, the slip
that likely happened.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["QUANTITIES", "Quantity", "pose_unit_problem", "range_problem"]


@dataclass(frozen=True)
class Quantity:
    """A physical quantity: its unit, plausible range [lo, hi] and the usual unit slips as
    (factor to this unit, unit name)."""

    unit: str
    lo: float
    hi: float
    slips: tuple = ()
    why: str = ""


QUANTITIES = {
    # water 0-100 C: 1402-1555 m/s; gels and tissue-mimicking media 1400-1600; glycerol ~1900
    "speed_of_sound": Quantity("m/s", 1000.0, 2500.0, ((1000.0, "km/s"), (0.001, "mm/s"), (0.01, "cm/s")),
                               "speeds of sound in water, gels and tissue are 1400-1600 m/s"),
    # what a user images in: soft tissue (fat ~1450 to muscle ~1600 m/s), water, tissue-mimicking gels
    "imaging_speed": Quantity("m/s", 1300.0, 1800.0, ((1000.0, "km/s"), (0.001, "mm/s"), (0.01, "cm/s")),
                              "an imaging medium is soft tissue (1450-1600 m/s), water (1402-1529 m/s) or a gel"),
    "spacing": Quantity("mm/px", 0.005, 5.0, ((1000.0, "m/px"), (10.0, "cm/px"), (0.001, "um/px")),
                        "B-mode pixels are 0.02-1 mm"),
    "depth": Quantity("mm", 5.0, 500.0, ((1000.0, "m"), (10.0, "cm")), "imaging depths are 1-30 cm"),
    "square": Quantity("mm", 1.0, 500.0, ((1000.0, "m"), (10.0, "cm")), "printed checkerboard squares are 2-100 mm"),
    "image_size": Quantity("px", 16, 20000, (), "images are 16-20000 px wide and high"),
    "lag": Quantity("s", -2.0, 2.0, ((0.001, "ms"),), "tracker lags are tens to hundreds of ms"),
}


def range_problem(value: float, quantity: str) -> str:
    """Why ``value`` is implausible for ``quantity`` (a key of :data:`QUANTITIES`), or ``""``.

    >>> range_problem(1540, "speed_of_sound")
    ''
    >>> range_problem(1.54, "speed_of_sound")
    '1.54 m/s is outside the plausible range [1000, 2500] m/s (speeds of sound in water, gels and tissue are 1400-1600 m/s); given in km/s? 1.54 km/s = 1540 m/s'
    """
    q = QUANTITIES[quantity]
    v = float(value)
    if q.lo <= v <= q.hi:
        return ""
    msg = f"{v:g} {q.unit} is outside the plausible range [{q.lo:g}, {q.hi:g}] {q.unit}" + (f" ({q.why})" if q.why else "")
    hits = [(f, name) for f, name in q.slips if q.lo <= v * f <= q.hi]
    if hits:
        msg += ("; given in " + " or ".join(name for _, name in hits) + "? "
                + ", ".join(f"{v:g} {name} = {v * f:g} {q.unit}" for f, name in hits))
    return msg


#: Probe poses whose positions span less than this (mm), every one within MAX_REACH_M_AS_MM of
#: the tracker's origin, are taken as given in metres: a hand-held probe moves centimetres, and a
#: tracker's origin is not on it.
MIN_SPAN_MM, MAX_REACH_M_AS_MM = 2.0, 10.0


def pose_unit_problem(poses) -> str:
    """Why the probe's poses (each (4, 4), translations in mm) look given in metres, or ``""``.

    >>> T = np.tile(np.eye(4), (3, 1, 1)); T[:, :3, 3] = [[0.21, 0.05, 1.30], [0.26, 0.04, 1.31], [0.23, 0.09, 1.29]]
    >>> pose_unit_problem(T)[:60]
    "the probe's positions span only 0.05 mm over 3 frames, every"
    >>> T[:, :3, 3] *= 1000  # the same poses in mm
    >>> pose_unit_problem(T)
    ''
    """
    if len(poses) < 3:
        return ""
    t = np.array([np.asarray(p, float)[:3, 3] for p in poses])
    span, reach = float(np.max(np.ptp(t, axis=0))), float(np.max(np.linalg.norm(t, axis=1)))
    if span >= MIN_SPAN_MM or reach >= MAX_REACH_M_AS_MM:
        return ""
    return (f"the probe's positions span only {span:.3g} mm over {len(t)} frames, every one within {reach:.3g} mm "
            "of the tracker's origin: given in metres? (expected mm: multiply the translations by 1000)")
