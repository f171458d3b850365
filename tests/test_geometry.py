"""Geometry helpers against an independent implementation (scipy's rotations)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from planecal.geometry import matrix_to_rotvec, rotvec_to_matrix


def _rotations(rng, k=2000):
    axis = rng.normal(size=(k, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return {
        "uniform": Rotation.random(k, random_state=rng.integers(1 << 31)).as_matrix(),
        "near pi": rotvec_to_matrix(axis * (np.pi - rng.uniform(0, 1e-6, (k, 1)))),
        "exactly pi": rotvec_to_matrix(axis * np.pi),
        "small": rotvec_to_matrix(axis * rng.uniform(0, 2e-3, (k, 1))),
        "tiny": rotvec_to_matrix(axis * rng.uniform(0, 1e-9, (k, 1))),
        "not orthogonal (1e-6)": Rotation.random(k, random_state=3).as_matrix() + rng.normal(scale=1e-6, size=(k, 3, 3)),
    }


@pytest.mark.parametrize("kind", ["uniform", "near pi", "exactly pi", "small", "tiny", "not orthogonal (1e-6)"])
def test_matrix_to_rotvec_matches_scipy(kind):
    """Batched and one-matrix paths against scipy's ``Rotation.from_matrix(R).as_rotvec()``; a
    matrix off orthogonal is first replaced by its nearest rotation (SVD), as planecal does; the
    scipy versions allowed differ on such matrices (1.13 by up to 4e-6 rad, 1.17 not at all)."""
    R = _rotations(np.random.default_rng(0))[kind]
    if kind.startswith("not orthogonal"):
        U, _, Vt = np.linalg.svd(R)
        R_ref = U @ Vt
    else:
        R_ref = R
    ref = Rotation.from_matrix(R_ref).as_rotvec()
    np.testing.assert_allclose(matrix_to_rotvec(R), ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array([matrix_to_rotvec(m) for m in R[:300]]), ref[:300], rtol=0, atol=1e-12)
    assert matrix_to_rotvec(R.reshape(2, -1, 3, 3)).shape == (2, len(R) // 2, 3)


def test_matrix_to_rotvec_refuses_a_reflection():
    with pytest.raises(ValueError, match="non-positive determinant"):
        matrix_to_rotvec(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="non-positive determinant"):
        matrix_to_rotvec(np.stack([np.eye(3), np.diag([1.0, -1.0, 1.0])]))
