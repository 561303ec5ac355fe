import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ecs_runtime import se3

rng = np.random.default_rng(0)
ROTVECS = np.concatenate([rng.normal(size=(200, 3)), [[0, 0, 0], [np.pi, 0, 0], [0, 1e-9, 0], [0, 0, 3.14159]]])


def test_rotvec_and_matrix_match_scipy():
    R = se3.rotvec_to_matrix(ROTVECS)
    np.testing.assert_allclose(R, Rotation.from_rotvec(ROTVECS).as_matrix(), atol=1e-12)
    back = se3.matrix_to_rotvec(R)
    np.testing.assert_allclose(se3.rotvec_to_matrix(back), R, atol=1e-9)


def test_quaternions_match_scipy_and_have_nonnegative_w():
    R = Rotation.from_rotvec(ROTVECS).as_matrix()
    q = se3.matrix_to_quat(R)
    xyzw = Rotation.from_matrix(R).as_quat()
    ref = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    ref *= np.where(ref[:, :1] < 0, -1, 1)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(np.abs(np.sum(q * ref, axis=1)), 1.0, atol=1e-9)
    np.testing.assert_allclose(se3.quat_to_matrix(q), R, atol=1e-12)


def test_exp_log_inverse_and_compose():
    a = np.concatenate([rng.normal(size=(50, 3)) * 0.1, rng.normal(size=(50, 3))], axis=1)
    T = se3.exp6(a)
    np.testing.assert_allclose(se3.log6(T)[:, :3], a[:, :3], atol=1e-12)
    np.testing.assert_allclose(se3.exp6(se3.log6(T)), T, atol=1e-9)
    np.testing.assert_allclose(T @ se3.inverse(T), np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    p = rng.normal(size=(7, 3))
    expected = Rotation.from_rotvec(a[0, 3:]).apply(p) + a[0, :3]
    np.testing.assert_allclose(se3.transform_points(T[0], p), expected, atol=1e-12)


def test_rotation_angle():
    assert se3.rotation_angle(se3.rotvec_to_matrix([0, 0, 0.3])) == pytest.approx(0.3)


def test_an_action_about_a_point_moves_that_point_by_its_translation():
    """action_about_point: the point moves by u and the frame turns about it; the EE origin then moves by
    u + p - R p (a 90 degree yaw about a point 0.27 m down the tool swings the origin by 0.27 m sideways and up)."""
    p = np.array([0.0, 0.0, 0.27])
    about = np.array([0.01, 0.0, 0.0, 0.0, np.pi / 2, 0.0])
    a = se3.action_about_point(about, p)
    np.testing.assert_allclose(a[:3], [0.01 + 0.0 - 0.27, 0.0, 0.27], atol=1e-12)
    np.testing.assert_allclose(a[3:], about[3:])
    moved = se3.transform_points(se3.exp6(a), p[None])[0]
    np.testing.assert_allclose(moved, p + about[:3], atol=1e-12)
    batch = np.concatenate([rng.normal(size=(20, 5, 3)) * 0.01, rng.normal(size=(20, 5, 3)) * 0.1], axis=-1)
    q = rng.normal(size=3) * 0.2
    np.testing.assert_allclose(se3.action_at_point(se3.action_about_point(batch, q), q), batch, atol=1e-12)
    np.testing.assert_allclose(se3.action_about_point(batch, np.zeros(3)), batch)
