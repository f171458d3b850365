"""Public entry point of robust estimation (a stable import path of the public API).

``from planecal.robust import ransac``; the implementation is :mod:`planecal.estimation.ransac`.
"""

from planecal.estimation.ransac import RansacResult, ransac, required_iterations

__all__ = ["RansacResult", "ransac", "required_iterations"]
