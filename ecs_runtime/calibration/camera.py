"""Camera pose in the base frame from a sphere on the flange seen in many poses (eye-to-hand).

Unknowns: T_base_camera (R_c, t_c) and the sphere centre s in the EE frame. Per pose i, with the sphere centre
p_i found in the camera frame and the EE pose (R_i, t_i):
    R_c p_i + t_c = R_i s + t_i.
Closed form (`solve_linear`): linear in (vec R_c, t_c, s), 15 unknowns, 3 equations per pose; R_c is then
projected onto SO(3) and t_c, s re-solved with it fixed. Refinement (`solve_camera`): nonlinear least squares
(scipy) over (rotation vector, t_c, s) from the closed form.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import least_squares

from ecs_runtime import se3
from ecs_runtime.calibration.ft import CalibrationError

MIN_POSES = 12


@dataclasses.dataclass(frozen=True)
class CameraSolution:
    T_base_camera: np.ndarray  # (4, 4)
    sphere_in_ee_m: np.ndarray  # (3,)
    residual_rms_m: float
    residual_max_m: float
    condition_number: float
    poses: int


def _rows(p_cam, T_base_ee):
    n = len(p_cam)
    A = np.zeros((3 * n, 15))
    b = np.zeros(3 * n)
    for i, (p, T) in enumerate(zip(p_cam, T_base_ee)):
        r = slice(3 * i, 3 * i + 3)
        A[r, 0:9] = np.kron(np.eye(3), p)  # (R_c p)_k = sum_j R_kj p_j, R_c row-major
        A[r, 9:12] = np.eye(3)
        A[r, 12:15] = -T[:3, :3]
        b[r] = T[:3, 3]
    return A, b


def check_conditioning(T_base_ee: np.ndarray, max_condition: float) -> float:
    """The sphere offset is observable only if the EE rotates about more than one axis."""
    rots = np.asarray(T_base_ee)[:, :3, :3]
    # Stack (R_i - R_0): its rank is 3 only when the rotations span two or more axes.
    M = np.concatenate([R - rots[0] for R in rots[1:]], axis=0)
    sv = np.linalg.svd(M, compute_uv=False)
    condition = float(sv[0] / max(sv[-1], 1e-300))
    if condition > max_condition:
        raise CalibrationError(f"poses rotate about one axis only (condition {condition:.3g} > {max_condition:g}): "
                               "the sphere offset along that axis cannot be told from the camera position")
    return condition


def solve_linear(p_cam: np.ndarray, T_base_ee: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed form: (T_base_camera, s)."""
    A, b = _rows(p_cam, T_base_ee)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    U, _, Vt = np.linalg.svd(x[:9].reshape(3, 3))
    R = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    # With R fixed, t_c and s are linear again.
    A2 = A[:, 9:]
    b2 = b - A[:, :9] @ R.reshape(-1)
    y, *_ = np.linalg.lstsq(A2, b2, rcond=None)
    return se3.make_pose(R, y[:3]), y[3:]


def residuals(T_base_camera, s, p_cam, T_base_ee) -> np.ndarray:
    """(n,) distance between the sphere centre seen by the camera and where the EE pose puts it, base frame."""
    seen = p_cam @ T_base_camera[:3, :3].T + T_base_camera[:3, 3]
    expected = np.einsum("nij,j->ni", T_base_ee[:, :3, :3], s) + T_base_ee[:, :3, 3]
    return np.linalg.norm(seen - expected, axis=1)


def solve_camera(p_cam: np.ndarray, T_base_ee: np.ndarray, *, max_condition: float = 50.0,
                 max_residual_m: float = 0.003) -> CameraSolution:
    p_cam = np.asarray(p_cam, float)
    T_base_ee = np.asarray(T_base_ee, float)
    n = len(p_cam)
    if n < MIN_POSES:
        raise CalibrationError(f"{n} usable poses; camera calibration needs at least {MIN_POSES}")
    if not (np.all(np.isfinite(p_cam)) and np.all(np.isfinite(T_base_ee))):
        raise CalibrationError("non-finite sphere centres or EE poses")
    condition = check_conditioning(T_base_ee, max_condition)
    T0, s0 = solve_linear(p_cam, T_base_ee)

    def f(v):
        T = se3.make_pose(se3.rotvec_to_matrix(v[:3]), v[3:6])
        seen = p_cam @ T[:3, :3].T + T[:3, 3]
        expected = np.einsum("nij,j->ni", T_base_ee[:, :3, :3], v[6:9]) + T_base_ee[:, :3, 3]
        return (seen - expected).ravel()

    v0 = np.concatenate([se3.matrix_to_rotvec(T0[:3, :3]), T0[:3, 3], s0])
    v = least_squares(f, v0, method="lm").x
    T = se3.make_pose(se3.rotvec_to_matrix(v[:3]), v[3:6])
    r = residuals(T, v[6:9], p_cam, T_base_ee)
    rms = float(np.sqrt(np.mean(r**2)))
    if rms > max_residual_m:
        raise CalibrationError(f"residual {rms * 1e3:.2f} mm rms > {max_residual_m * 1e3:.1f} mm: "
                               "a sphere detection or an EE pose is wrong")
    return CameraSolution(T, v[6:9], rms, float(r.max()), condition, n)
