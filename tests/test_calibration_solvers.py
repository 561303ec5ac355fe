import numpy as np
import pytest

from ecs_runtime import se3
from ecs_runtime.calibration.camera import solve_camera, solve_linear
from ecs_runtime.calibration.ft import CalibrationError, check_samples, solve_ft
from ecs_runtime.calibration.sphere import find_sphere, fit_sphere
from ecs_runtime.ft_filter import GRAVITY_BASE

rng = np.random.default_rng(1)


def ft_poses(n):
    return np.stack([se3.rotvec_to_matrix(rng.normal(size=3) * 0.8) for _ in range(n)])


def test_ft_solver_recovers_bias_mass_and_com():
    Fb, tb, m, c = np.array([0.8, -0.5, 1.2]), np.array([0.02, 0.03, -0.01]), 0.2, np.array([0.01, -0.005, 0.12])
    rots = ft_poses(10)
    wrenches = []
    for R in rots:
        g = R.T @ GRAVITY_BASE
        wrenches.append(np.concatenate([Fb + m * g, tb + np.cross(m * c, g)]) + rng.normal(size=6) * np.array([4e-3] * 3 + [2e-4] * 3))
    sol = solve_ft(rots, np.array(wrenches))
    np.testing.assert_allclose(sol.calibration.force_bias_n, Fb, atol=0.01)
    assert sol.calibration.tool_mass_kg == pytest.approx(m, rel=0.02)
    np.testing.assert_allclose(sol.calibration.tool_com_m, c, atol=3e-3)
    assert sol.residual_force_rms_n < 0.01


def test_ft_solver_rejects_degenerate_pose_sets():
    with pytest.raises(CalibrationError, match="at least 8"):
        solve_ft(ft_poses(5), np.zeros((5, 6)))
    same = np.stack([np.eye(3)] * 10)
    with pytest.raises(CalibrationError, match="poses too alike"):
        solve_ft(same, np.tile([0, 0, -1.96, 0, 0, 0], (10, 1)))


def test_nan_and_frozen_samples_are_rejected():
    with pytest.raises(CalibrationError, match="NaN"):
        check_samples(np.array([[0, 0, np.nan, 0, 0, 0]] * 5, float), 3, 1e-6)
    with pytest.raises(CalibrationError, match="frozen"):
        check_samples(np.tile([0.1, 0.2, 0.3, 0, 0, 0], (50, 1)), 2, 1e-6)
    check_samples(rng.normal(size=(50, 6)), 1, 1e-6)


def camera_data(n, axes="all", noise_m=0.0005):
    T_bc = se3.make_pose(se3.rotvec_to_matrix([2.0, -0.5, 0.3]), [1.0, 0.3, 0.5])
    s = np.array([0.01, -0.02, 0.15])
    Ts, ps = [], []
    for _ in range(n):
        rv = rng.normal(size=3) * 0.4 if axes == "all" else np.array([0, 0, rng.normal() * 0.6])
        T = se3.make_pose(se3.rotvec_to_matrix(rv), [0.5, 0, 0.3] + rng.normal(size=3) * 0.08)
        p_base = T[:3, :3] @ s + T[:3, 3]
        ps.append(se3.transform_points(se3.inverse(T_bc), p_base[None])[0] + rng.normal(size=3) * noise_m)
        Ts.append(T)
    return np.array(ps), np.array(Ts), T_bc, s


def test_camera_solver_recovers_pose_and_agrees_with_the_closed_form():
    p, T, T_bc, s = camera_data(16)
    sol = solve_camera(p, T)
    assert np.linalg.norm(sol.T_base_camera[:3, 3] - T_bc[:3, 3]) < 2e-3
    assert np.degrees(se3.rotation_angle(sol.T_base_camera[:3, :3].T @ T_bc[:3, :3])) < 0.3
    np.testing.assert_allclose(sol.sphere_in_ee_m, s, atol=2e-3)
    T_lin, s_lin = solve_linear(p, T)
    assert np.linalg.norm(T_lin[:3, 3] - sol.T_base_camera[:3, 3]) < 1e-3
    assert np.linalg.norm(s_lin - sol.sphere_in_ee_m) < 1e-3


def test_camera_solver_rejects_bad_pose_sets():
    p, T, _, _ = camera_data(8)
    with pytest.raises(CalibrationError, match="at least 12"):
        solve_camera(p, T)
    p, T, _, _ = camera_data(16, axes="z")
    with pytest.raises(CalibrationError, match="one axis only"):
        solve_camera(p, T)
    p, T, _, _ = camera_data(16)
    p[3] += [0.05, 0, 0]  # one wrong detection
    with pytest.raises(CalibrationError, match="residual"):
        solve_camera(p, T)


def sphere_cloud(center, radius, n=800, visible="front", noise=0.0003):
    d = rng.normal(size=(n * 4, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    to_cam = -center / np.linalg.norm(center)
    d = d[d @ to_cam > 0.1]  # the camera sees the front
    if visible == "half":
        side = np.cross(to_cam, [0, 1, 0])
        d = d[d @ side > 0.3]  # cut by the image edge
    pts = center + radius * d[:n] + rng.normal(size=(min(n, len(d)), 3)) * noise
    x, y = np.meshgrid(np.linspace(-0.3, 0.3, 80), np.linspace(-0.3, 0.3, 80))
    table = np.column_stack([x.ravel(), y.ravel() + 0.0, np.full(x.size, 1.0)])  # a plane 1 m away
    return np.concatenate([pts, table])


def test_sphere_is_found_and_fitted():
    c = np.array([0.05, -0.02, 0.8])
    fit = find_sphere(sphere_cloud(c, 0.03), 0.03)
    np.testing.assert_allclose(fit.center, c, atol=1e-3)
    free = fit_sphere(sphere_cloud(c, 0.03)[:800])
    assert free.radius_m == pytest.approx(0.03, abs=1e-3)


def test_missing_or_half_visible_sphere_is_an_error():
    c = np.array([0.05, -0.02, 0.8])
    only_table = sphere_cloud(c, 0.03)[800:]
    with pytest.raises(CalibrationError, match="missing|not found"):
        find_sphere(only_table, 0.03)
    with pytest.raises(CalibrationError, match="partly visible"):
        find_sphere(sphere_cloud(c, 0.03, visible="half"), 0.03)
    with pytest.raises(CalibrationError, match="not found"):
        find_sphere(sphere_cloud(c, 0.03), 0.05)  # the wrong sphere
