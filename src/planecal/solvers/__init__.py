"""Minimal solvers for single-plane ultrasound calibration.

``solve_minimal``        Algorithm 2: 4 plane-line measurements, scales unknown -> <= 2 solutions.
``solve_minimal_batch``  the same on K samples at once (closed-form elimination, vectorised).
``solve_known_scale``    Algorithm 1: 3 measurements, known (ax, ay) -> <= 8 solutions.

Solvers never raise on degenerate or non-finite data: they return no solution.
"""

from planecal.solvers.batch import BatchSolutions, solve_minimal_batch
from planecal.solvers.known_scale import solve_known_scale
from planecal.solvers.minimal import solve_minimal

__all__ = ["BatchSolutions", "solve_known_scale", "solve_minimal", "solve_minimal_batch"]
