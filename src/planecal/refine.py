"""Public entry point of the refinement (a stable import path of the public API).

``from planecal.refine import refine``; the implementation is :mod:`planecal.estimation.refine`.
"""

from planecal.estimation.refine import RefineResult, refine

__all__ = ["RefineResult", "refine"]
