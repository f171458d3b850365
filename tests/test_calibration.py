"""Calibration: construction checks and the maps, against direct geometric definitions."""

import numpy as np
import pytest

from planecal import Calibration
from planecal.geometry import rotvec_to_matrix, transform_planes
from planecal.simulate.instances import random_calibration


@pytest.fixture
def cal():
    return random_calibration(np.random.default_rng(3))


def test_accessors_and_matrix(cal):
    R, t, (ax, ay) = cal.rotation, cal.translation, cal.scale
    M = cal.matrix
    assert M.shape == (4, 4)
    np.testing.assert_allclose(M[:3, 0], ax * R[:, 0])
    np.testing.assert_allclose(M[:3, 1], ay * R[:, 1])
    np.testing.assert_allclose(M[:3, 2], np.cross(R[:, 0], R[:, 1]))
    np.testing.assert_allclose(M[:3, 3], t)
    np.testing.assert_array_equal(M[3], [0, 0, 0, 1])
    assert cal.rotation.shape == (3, 3) and cal.translation.shape == (3,) and cal.scale.shape == (2,)


def test_image_to_marker_follows_the_model(cal):
    uv = np.random.default_rng(0).uniform(0, 640, size=(5, 7, 2))
    X = cal.image_to_marker(uv)
    assert X.shape == (5, 7, 3)
    # X = R (ax u, ay v, 0) + t, written out independently
    probe = np.stack([cal.scale[0] * uv[..., 0], cal.scale[1] * uv[..., 1], np.zeros(uv.shape[:-1])], -1)
    np.testing.assert_allclose(X, probe @ cal.rotation.T + cal.translation, atol=1e-12)
    back, elev = cal.marker_to_image(X)
    np.testing.assert_allclose(back, uv, atol=1e-9)
    np.testing.assert_allclose(elev, 0, atol=1e-9)


def test_plane_to_image_line_points_lie_on_plane(cal):
    rng = np.random.default_rng(1)
    n = rng.normal(size=(20, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    # planes through random points of the scan plane, so their lines cross the image
    X0 = cal.image_to_marker(rng.uniform(0, 480, size=(20, 2)))
    planes = np.concatenate([n, -(n * X0).sum(1, keepdims=True)], axis=1)
    lines = cal.plane_to_image_line(planes)
    np.testing.assert_allclose(np.hypot(lines[:, 0], lines[:, 1]), 1.0)
    for plane, line in zip(planes, lines):
        # two pixels on the line must map to points of the plane
        a, b, c = line
        u = np.array([0.0, 640.0])
        v = -(a * u + c) / b
        X = cal.image_to_marker(np.stack([u, v], 1))
        np.testing.assert_allclose(X @ plane[:3] + plane[3], 0, atol=1e-8)


def test_plane_mapping_convention():
    # plane_a = inv(a_from_b).T @ plane_b: a point on the plane stays on it
    rng = np.random.default_rng(2)
    T = np.eye(4)
    T[:3, :3] = rotvec_to_matrix(rng.normal(size=3))
    T[:3, 3] = rng.normal(size=3) * 50
    plane_b = np.array([0.0, 0.6, 0.8, -12.0])
    Xb = np.array([3.0, 20.0, (12.0 - 0.6 * 20.0) / 0.8])
    Xa = T[:3, :3] @ Xb + T[:3, 3]
    plane_a = transform_planes(T, plane_b)
    assert abs(plane_a[:3] @ Xa + plane_a[3]) < 1e-9
    np.testing.assert_allclose(np.linalg.norm(plane_a[:3]), 1.0)


def test_round_trips(cal):
    np.testing.assert_allclose(Calibration.from_matrix(cal.matrix).matrix, cal.matrix, atol=1e-12)
    np.testing.assert_allclose(Calibration.from_params(cal.params()).matrix, cal.matrix, atol=1e-12)
    np.testing.assert_allclose(Calibration.from_dict(cal.to_dict()).matrix, cal.matrix)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(rotation=np.eye(2), translation=[0, 0, 0], scale=[1, 1]), "shape"),
        (dict(rotation=np.eye(3), translation=[0, 0], scale=[1, 1]), "shape"),
        (dict(rotation=np.eye(3), translation=[0, 0, 0], scale=[1]), "shape"),
        (dict(rotation=np.eye(3), translation=[0, 0, 0], scale=[0.2, -0.1]), "> 0"),
        (dict(rotation=np.eye(3), translation=[0, 0, 0], scale=[0.2, 0.0]), "> 0"),
        (dict(rotation=np.eye(3) * 1.01, translation=[0, 0, 0], scale=[0.2, 0.2]), "orthonormal"),
        (dict(rotation=np.diag([1.0, 1.0, -1.0]), translation=[0, 0, 0], scale=[0.2, 0.2]), "determinant"),
        (dict(rotation=np.eye(3), translation=[0, np.nan, 0], scale=[0.2, 0.2]), "non-finite"),
    ],
)
def test_invalid_input_is_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Calibration(**kwargs)


def test_immutable(cal):
    with pytest.raises(ValueError):
        cal.rotation[0, 0] = 2.0
