"""Scripted experiments on the twin, shared by its tests and tools/bench/twin_acceptance.py."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ecs_runtime import se3
from ecs_twin.twin import GRAVITY, Observation, Twin


@dataclasses.dataclass(frozen=True)
class PressResult:
    target_force_n: float
    contact_force_n: float  # summed table contact normal force
    ft_normal_force_n: float  # F/T reading (noise-free), weight removed, along world z
    tip_deflection_m: float
    controller_error_m: float  # |realized - commanded| EE position
    line_length_m: float
    max_penetration_m: float


def press_to_force(twin: Twin, T_start: np.ndarray, force_n: float, max_depth_m: float = 0.1,
                   iterations: int = 12) -> Observation:
    """Lowers the commanded target from T_start until the table pushes back with force_n (bisection on depth)."""
    lo, hi = 0.0, max_depth_m
    obs = None
    for _ in range(iterations):
        depth = 0.5 * (lo + hi)
        T = T_start.copy()
        T[2, 3] -= depth
        obs = twin.move_to(T)
        lo, hi = (depth, hi) if obs.truth.normal_force_n < force_n else (lo, depth)
    return obs


def ft_normal_force(twin: Twin, obs: Observation) -> float:
    """The F/T's (noise-free) force on the sensor with the tool weight removed, along world +z."""
    R = obs.T_world_ee[:3, :3]
    force_world = R @ twin.true_wrench()[:3] - twin.tool_mass_kg * GRAVITY
    return float(force_world[2])


def press_series(twin: Twin, spatula: str, forces_n=(3.0, 6.0, 10.0, 13.0)) -> list[PressResult]:
    twin.reset(0, spatula, "empty")
    T0 = twin.T_target.copy()
    out = []
    for f in forces_n:
        obs = press_to_force(twin, T0, f)
        g = obs.truth
        out.append(PressResult(f, g.normal_force_n, ft_normal_force(twin, obs), twin.tip_deflection_m(),
                               float(np.linalg.norm(obs.T_world_ee[:3, 3] - obs.T_world_target[:3, 3])),
                               line_length(g.line_world_m), g.max_penetration_m))
    return out


def line_length(line) -> float:
    return 0.0 if line is None else float(np.linalg.norm(line[1] - line[0]))


def roll_sweep(twin: Twin, spatula: str, angles_deg=(0.0, 3.0, 6.0, 9.0, 12.0), force_n: float = 10.0):
    """Rolls the tool about the blade's long axis (through the tip centre) and presses at force_n each time.

    Returns [(angle_deg, normal_force_n, line_length_m)].
    """
    twin.reset(0, spatula, "empty")
    T0 = twin.T_target.copy()
    tip = np.asarray(twin.cfg.arm.start_tip_position_m)
    pitch = math.radians(twin.cfg.arm.start_blade_pitch_deg)
    axis = np.array([math.cos(pitch), 0.0, -math.sin(pitch)])
    out = []
    for angle in angles_deg:
        R = se3.rotvec_to_matrix(axis * math.radians(angle))
        T_roll = se3.make_pose(R, tip) @ se3.make_pose(np.eye(3), -tip) @ T0
        T_roll[2, 3] += 0.01  # start each press from above the table
        twin.move_to(T_roll)
        obs = press_to_force(twin, T_roll, force_n)
        out.append((angle, obs.truth.normal_force_n, line_length(obs.truth.line_world_m)))
    return out


def random_contact_actions(twin: Twin, spatula: str, n: int, seed: int, max_translation_m: float = 0.01,
                           max_rotation_deg: float = 4.0, target_force_n: float = 6.0):
    """n random actions (each axis within the bounds) that keep the tool near contact; physics health figures.

    A press-down bias (towards target_force_n) keeps the tool in contact, as the collection heuristic will.
    Returns dict with the count of NaN states, MuJoCo warnings, in-contact steps and the worst static penetration.
    """
    rng = np.random.default_rng(seed)
    twin.reset(seed, spatula, "empty")
    press_to_force(twin, twin.T_target.copy(), target_force_n, iterations=8)
    bound = np.array([max_translation_m] * 3 + [math.radians(max_rotation_deg)] * 3)
    nan_states, in_contact, worst_pen, forces = 0, 0, 0.0, []
    home = twin.T_target.copy()
    for _ in range(n):
        a = rng.uniform(-1.0, 1.0, 6) * bound
        # Keep contact: steer z (world) towards the force band and pull the pose back towards home.
        obs_f = twin.ground_truth().normal_force_n
        T = twin.ee_pose() @ se3.exp6(a)
        T[:3, 3] += 0.3 * (home[:3, 3] - T[:3, 3]) * np.array([1, 1, 0])
        T[2, 3] += np.clip((obs_f - target_force_n) / twin.cell.arm.translational_stiffness_n_per_m, -0.01, 0.01)
        R_err = se3.matrix_to_rotvec(home[:3, :3] @ T[:3, :3].T)
        T[:3, :3] = se3.rotvec_to_matrix(0.3 * R_err) @ T[:3, :3]
        obs = twin.move_to(T)
        if not (np.all(np.isfinite(twin.data.qpos)) and np.all(np.isfinite(twin.data.qvel))):
            nan_states += 1
            break
        if obs.truth.in_contact:
            in_contact += 1
            if obs.settled:
                worst_pen = max(worst_pen, obs.truth.max_penetration_m)
        forces.append(obs.truth.normal_force_n)
    return {"actions": n, "nan_states": nan_states, "warnings": twin.warnings(), "in_contact": in_contact,
            "max_static_penetration_m": worst_pen, "median_force_n": float(np.median(forces))}


def camera_table_fit(twin: Twin) -> dict:
    """Lifts the tool away, fits a plane to the camera's table points (optical frame) and compares the residual
    with the camera's noise model (depth std = depth_noise_per_m * z^2, plus quantisation)."""
    twin.reset(0, twin.spatula, "empty")
    T = twin.T_target.copy()
    T[2, 3] += 0.3
    twin.move_to(T)
    cloud = twin.camera_cloud().astype(float)
    T_ws = twin.camera.T_world_sensor
    world = cloud @ T_ws[:3, :3].T + T_ws[:3, 3]
    table = cloud[np.abs(world[:, 2]) < 0.01]
    centroid = table.mean(axis=0)
    normal = np.linalg.svd(table - centroid, full_matrices=False)[2][-1]
    residual = (table - centroid) @ normal
    cfg = twin.cfg.camera
    model_std = float(np.sqrt(np.mean((cfg.depth_noise_per_m * table[:, 2] ** 2) ** 2 + cfg.depth_unit_m**2 / 12)))
    return {"points": len(table), "pixels": cfg.width_px * cfg.height_px, "valid_points": len(cloud),
            "residual_std_m": float(np.std(residual)), "model_std_m": model_std,
            "normal_tilt_rad": float(np.arccos(min(1.0, abs((T_ws[:3, :3] @ normal)[2]))))}


def scanner_blade_spacing(twin: Twin, force_n: float = 5.0) -> dict:
    """Median nearest-neighbour spacing of scanner points on the blade near its contact line."""
    from scipy.spatial import cKDTree

    twin.reset(0, twin.spatula, "empty")
    press_to_force(twin, twin.T_target.copy(), force_n, iterations=6)
    scan = twin.scan().astype(float)
    blade = scan[scan[:, 2] > 0.0005]
    tip = twin.ground_truth().line_world_m.mean(axis=0)
    near = blade[np.linalg.norm(blade[:, :2] - tip[:2], axis=1) < 0.02]
    spacing = cKDTree(near).query(near, k=2)[0][:, 1] if len(near) > 1 else np.array([np.inf])
    return {"points_near_tip": len(near), "median_spacing_m": float(np.median(spacing))}
