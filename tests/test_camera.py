import numpy as np
import pytest

from real2sim.camera import (
    backproject_depth,
    backproject_pixels,
    intrinsics_matrix,
    invert_rigid,
    look_at,
    project_points,
    rigidity_error,
    transform_points,
)


def test_backproject_project_round_trip():
    K = intrinsics_matrix(500.0, 510.0, 319.5, 239.5)
    rng = np.random.default_rng(0)
    u = rng.uniform(0, 640, 200)
    v = rng.uniform(0, 480, 200)
    z = rng.uniform(0.2, 3.0, 200)
    pts = backproject_pixels(u, v, z, K)
    uv, zz = project_points(pts, K)
    np.testing.assert_allclose(uv[:, 0], u, atol=1e-9)
    np.testing.assert_allclose(uv[:, 1], v, atol=1e-9)
    np.testing.assert_allclose(zz, z)


def test_backproject_depth_principal_point_and_invalid():
    K = intrinsics_matrix(100.0, 100.0, 2.0, 1.0)
    d = np.zeros((3, 5), np.float32)
    d[1, 2] = 1.5
    d[0, 4] = 2.0
    P = backproject_depth(d, K)
    np.testing.assert_allclose(P[1, 2], [0, 0, 1.5])
    np.testing.assert_allclose(P[0, 4], [2 / 100 * 2.0, -1 / 100 * 2.0, 2.0])
    assert np.all(P[0, 0] == 0)


def test_project_behind_camera_is_nan():
    uv, _ = project_points(np.array([[0.0, 0.0, -1.0]]), np.eye(3))
    assert np.isnan(uv).all()


def test_look_at_is_rigid_and_points_at_target():
    T = look_at(np.array([1.0, -0.5, 0.8]), np.array([0.0, 0.1, 0.0]), roll=0.3)
    assert rigidity_error(T) < 1e-12
    target_cam = transform_points(invert_rigid(T), np.array([[0.0, 0.1, 0.0]]))[0]
    assert target_cam[2] > 0
    np.testing.assert_allclose(target_cam[:2], 0, atol=1e-12)
    np.testing.assert_allclose(invert_rigid(T) @ T, np.eye(4), atol=1e-12)


@pytest.mark.parametrize("bad", [np.diag([1, 1, 2, 1.0]), np.diag([1, 1, -1, 1.0])])
def test_rigidity_error_detects_scale_and_reflection(bad):
    assert rigidity_error(bad) > 0.5
