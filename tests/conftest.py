"""Shared fixtures: a tiny simulated session (session-scoped, reused by other test files)."""

from __future__ import annotations

import pytest

TINY_CONFIG = {
    "session": {"n_intrinsics_images": 6, "n_single_plane": 6, "n_multi_plane": 4, "n_validation": 3, "workers": 2},
}
TINY_SEED = 7


@pytest.fixture(scope="session")
def tiny_session(tmp_path_factory):
    """Path of a tiny simulated dataset folder (dataset.yaml + ground_truth.yaml + images).

    6 intrinsics images, 6 single-plane, 4 multi-plane and 3 validation frames, seed 7.
    Treat it as read-only: other tests share it.
    """
    from planecal.simulate import simulate_session

    out = tmp_path_factory.mktemp("sim") / "sim_tiny"
    return simulate_session(out, seed=TINY_SEED, config=TINY_CONFIG)


_SECTION_OF = {
    "threshold_px": ("ransac", "threshold_px"), "seed": ("ransac", "seed"), "confidence": ("ransac", "confidence"),
    "min_iterations": ("ransac", "min_iterations"), "max_iterations": ("ransac", "max_iterations"),
    "refine_points": ("refine", "points"), "tolerance_mm": ("diagnostics", "tolerance_mm"),
    "tracking_noise_mm": ("diagnostics", "tracking_noise_mm"), "uncertainty": ("diagnostics", "uncertainty"),
}


def calibration_options(competing=None, **flat):
    """``CalibrationOptions`` from flat test keywords (``threshold_px=3.0, refine_points="endpoints"``,
    ``competing=CompetingOptions(...)``): the schema's defaults for the rest."""
    from planecal.estimation.options import CalibrationOptions

    sections: dict = {}
    for key, value in flat.items():
        sec, name = _SECTION_OF[key]
        sections.setdefault(sec, {})[name] = value
    out = CalibrationOptions().replace(**sections)
    return out if competing is None else out.replace(competing=competing)
