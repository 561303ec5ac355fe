"""F/T bias, tool mass and centre of mass by linear least squares over static poses.

Per pose i, with g_i the gravity vector in the sensor frame (from the EE orientation), the mean reading is
    F_i   = F_b + m g_i
    tau_i = tau_b + (m c) x g_i = tau_b - [g_i]x (m c)
which is linear in x = (F_b, tau_b, m, m c): 10 unknowns, 6 equations per pose.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ecs_runtime import se3
from ecs_runtime.ft_filter import GRAVITY_BASE, FtCalibration

MIN_POSES = 8


class CalibrationError(ValueError):
    """The data cannot give a trustworthy calibration; the message says why. Nothing is written."""


@dataclasses.dataclass(frozen=True)
class FtSolution:
    calibration: FtCalibration
    residual_force_rms_n: float
    residual_torque_rms_nm: float
    condition_number: float
    poses: int


def check_samples(samples: np.ndarray, pose_index: int, min_std: float) -> None:
    """Rejects NaN and frozen streams (a sensor that repeats one value is broken, not quiet)."""
    if samples.ndim != 2 or samples.shape[1] != 6 or len(samples) < 2:
        raise CalibrationError(f"pose {pose_index}: need at least 2 wrench samples of 6 values")
    if not np.all(np.isfinite(samples)):
        raise CalibrationError(f"pose {pose_index}: NaN or infinite wrench samples")
    if np.all(np.std(samples, axis=0) < min_std):
        raise CalibrationError(f"pose {pose_index}: wrench samples are frozen (no variation at all)")


def solve_ft(rotations: np.ndarray, mean_wrenches: np.ndarray, max_condition: float = 1e3) -> FtSolution:
    """rotations: (n, 3, 3) R_base_sensor; mean_wrenches: (n, 6) sensor-frame means."""
    rotations = np.asarray(rotations, float)
    mean_wrenches = np.asarray(mean_wrenches, float)
    n = len(rotations)
    if n < MIN_POSES:
        raise CalibrationError(f"{n} poses; F/T calibration needs at least {MIN_POSES}")
    if not np.all(np.isfinite(mean_wrenches)) or not np.all(np.isfinite(rotations)):
        raise CalibrationError("non-finite rotations or wrenches")
    A = np.zeros((6 * n, 10))
    b = mean_wrenches.reshape(-1)
    for i, R in enumerate(rotations):
        g = R.T @ GRAVITY_BASE
        A[6 * i:6 * i + 3, 0:3] = np.eye(3)
        A[6 * i:6 * i + 3, 6] = g
        A[6 * i + 3:6 * i + 6, 3:6] = np.eye(3)
        A[6 * i + 3:6 * i + 6, 7:10] = -se3.skew(g)
    singular = np.linalg.svd(A, compute_uv=False)
    condition = float(singular[0] / max(singular[-1], 1e-300))
    if condition > max_condition:
        raise CalibrationError(f"poses too alike (condition number {condition:.3g} > {max_condition:g}): "
                               "tilt the tool about at least two axes")
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    mass = float(x[6])
    if mass <= 0:
        raise CalibrationError(f"solved tool mass {mass:.4f} kg is not positive; check the sensor's sign")
    residual = (A @ x - b).reshape(n, 6)
    calib = FtCalibration(x[0:3], x[3:6], mass, x[7:10] / mass)
    return FtSolution(calib, float(np.sqrt(np.mean(residual[:, :3] ** 2))),
                      float(np.sqrt(np.mean(residual[:, 3:] ** 2))), condition, n)
