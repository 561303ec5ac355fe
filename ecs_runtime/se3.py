"""SE(3) math on numpy arrays, batched over leading axes.

Conventions used across ecs:
  - Quaternions are (w, x, y, z), unit norm, returned with w >= 0.
  - Rotation vectors (axis-angle) are axis * angle, angle in [0, pi].
  - A pose is a 4x4 homogeneous matrix T_a_b: the pose of frame b in frame a (maps points in b to a).
  - An action or offset is a 6-vector (dx, dy, dz, rx, ry, rz): translation in m and a rotation vector in rad,
    both in the frame it is applied in (right-multiplied: T_new = T @ exp(action)).
"""
from __future__ import annotations

import dataclasses

import numpy as np

_EPS = 1e-12


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    v = np.asarray(v, float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues' formula. (..., 3) -> (..., 3, 3)."""
    R = _rodrigues_components(np.moveaxis(np.asarray(rotvec, float), -1, 0))
    return np.moveaxis(R, (0, 1), (-2, -1))


def _rodrigues_components(v: np.ndarray) -> np.ndarray:
    """Component-major Rodrigues: v (3, ...) -> R (3, 3, ...). R = cos I + sin/theta [v]x + (1 - cos)/theta^2 v v^T,
    written out per entry: on batches of small matrices this is several times faster than stacked 3x3 products."""
    x, y, z = v
    theta2 = x * x + y * y + z * z
    small = theta2 < 1e-16
    theta = np.sqrt(np.where(small, 1.0, theta2))
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(theta) / theta)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(theta)) / (theta * theta))
    c = 1.0 - b * theta2
    bx, by, bz, ax, ay, az = b * x, b * y, b * z, a * x, a * y, a * z
    bxy, bxz, byz = bx * y, bx * z, by * z
    return np.array([[c + bx * x, bxy - az, bxz + ay],
                     [bxy + az, c + by * y, byz - ax],
                     [bxz - ay, byz + ax, c + bz * z]])


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 4) quaternion (w, x, y, z) with w >= 0 (Shepperd's method)."""
    R = np.asarray(R, float)
    batch = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    tr = np.trace(R, axis1=1, axis2=2)
    diag = np.stack([R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    choice = np.argmax(np.concatenate([tr[:, None], diag], axis=1), axis=1)
    q = np.empty((R.shape[0], 4))
    for i in range(R.shape[0]):
        m, c = R[i], choice[i]
        if c == 0:
            s = 2.0 * np.sqrt(max(1.0 + tr[i], _EPS))
            q[i] = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        elif c == 1:
            s = 2.0 * np.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], _EPS))
            q[i] = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
        elif c == 2:
            s = 2.0 * np.sqrt(max(1.0 + m[1, 1] - m[0, 0] - m[2, 2], _EPS))
            q[i] = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
        else:
            s = 2.0 * np.sqrt(max(1.0 + m[2, 2] - m[0, 0] - m[1, 1], _EPS))
            q[i] = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(batch + (4,))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) (w, x, y, z) -> (..., 3, 3); the quaternion is normalised first."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - z * w)
    out[..., 0, 2] = 2 * (x * z + y * w)
    out[..., 1, 0] = 2 * (x * y + z * w)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - x * w)
    out[..., 2, 0] = 2 * (x * z - y * w)
    out[..., 2, 1] = 2 * (y * z + x * w)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 3) rotation vector, via the quaternion (stable near 0 and pi)."""
    q = matrix_to_quat(R)
    w = np.clip(q[..., 0], -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, w)
    scale = np.where(s < 1e-12, 2.0, angle / np.where(s < 1e-12, 1.0, s))
    return v * scale[..., None]


def make_pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    R, p = np.asarray(R, float), np.asarray(p, float)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def pose_from_pq(position: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    return make_pose(quat_to_matrix(quat_wxyz), position)


def pose_to_pq(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    T = np.asarray(T, float)
    return T[..., :3, 3].copy(), matrix_to_quat(T[..., :3, :3])


def exp6(action: np.ndarray) -> np.ndarray:
    """(..., 6) action (translation, rotation vector) -> (..., 4, 4) pose with that rotation and translation."""
    action = np.asarray(action, float)
    return make_pose(rotvec_to_matrix(action[..., 3:]), action[..., :3])


def action_about_point(action: np.ndarray, point: np.ndarray) -> np.ndarray:
    """An action (..., 6) whose translation moves `point` (EE coordinates) and whose rotation turns about it, as the
    exp6 action of the EE frame: exp6 moves the frame's origin, so turning the blade in place about its contact,
    ~0.27 m from the flange, takes a large translation of the origin, t = u + p - R(w) p."""
    action = np.asarray(action, float)
    p = np.asarray(point, float)
    out = action.copy()
    out[..., :3] += p - np.einsum("...ij,j->...i", rotvec_to_matrix(action[..., 3:]), p)
    return out


def action_at_point(action: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Inverse of action_about_point: an exp6 action of the EE frame as the motion of `point` and a turn about it."""
    action = np.asarray(action, float)
    p = np.asarray(point, float)
    out = action.copy()
    out[..., :3] -= p - np.einsum("...ij,j->...i", rotvec_to_matrix(action[..., 3:]), p)
    return out


def log6(T: np.ndarray) -> np.ndarray:
    """Inverse of exp6: (..., 4, 4) -> (..., 6)."""
    T = np.asarray(T, float)
    return np.concatenate([T[..., :3, 3], matrix_to_rotvec(T[..., :3, :3])], axis=-1)


def inverse(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_pose(Rt, -(Rt @ T[..., :3, 3:4])[..., 0])


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Applies T (4x4) to points (N, 3)."""
    points = np.asarray(points, float)
    return points @ T[:3, :3].T + T[:3, 3]


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle in rad of rotation matrices (..., 3, 3)."""
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def propagate_frames(T0: np.ndarray, actions: np.ndarray, offsets: np.ndarray | None = None) -> np.ndarray:
    """EE frames along a rollout: T_t = T_{t-1} exp6(a_t) exp6(delta a_t), t = 1..T (paper Sec. 3.2).

    T0 (4, 4) or (K, 4, 4); actions and offsets (K, T, 6) -> (K, T, 4, 4)."""
    path = propagate(T0, actions, offsets)
    return make_pose(np.moveaxis(path.R, (0, 1, 2, 3), (1, 2, 3, 0)), np.moveaxis(path.p, (0, 1, 2), (1, 2, 0)))


@dataclasses.dataclass(frozen=True)
class Frames:
    """A batch of rollouts' frames, component-major (step, component(s), sample): R (T, 3, 3, K) and p (T, 3, K) of
    T_t = T_{t-1} exp6(a_t) exp6(delta a_t), and commanded (T, 3, K), the position of T_{t-1} exp6(a_t): where the
    arm is sent at step t, before the contact carries it by the offset."""
    R: np.ndarray
    p: np.ndarray
    commanded: np.ndarray


def propagate(T0: np.ndarray, actions: np.ndarray, offsets: np.ndarray | None = None) -> Frames:
    """The frames of propagate_frames and the commanded positions in one pass, in the layout the planner's cost
    takes: T0 (4, 4) or (K, 4, 4); actions and offsets (K, T, 6)."""
    a = np.asarray(actions, float).transpose(1, 2, 0)  # (T, 6, K)
    T, _, K = a.shape
    R_action = _rodrigues_components(a[:, 3:].transpose(1, 0, 2))  # (3, 3, T, K)
    o = None if offsets is None else np.asarray(offsets, float).transpose(1, 2, 0)
    R_offset = None if o is None else _rodrigues_components(o[:, 3:].transpose(1, 0, 2))
    T0 = np.asarray(T0, float)
    R = np.broadcast_to(T0[:3, :3, None], (3, 3, K)) if T0.ndim == 2 else T0[:, :3, :3].transpose(1, 2, 0)
    p = np.broadcast_to(T0[:3, 3, None], (3, K)) if T0.ndim == 2 else T0[:, :3, 3].T
    Rs, ps, commanded = np.empty((T, 3, 3, K)), np.empty((T, 3, K)), np.empty((T, 3, K))
    for t in range(T):
        commanded[t] = p = p + (R * a[t, None, :3]).sum(axis=1)
        R = (R[:, :, None] * R_action[None, :, :, t]).sum(axis=1)
        if o is not None:
            p = p + (R * o[t, None, :3]).sum(axis=1)
            R = (R[:, :, None] * R_offset[None, :, :, t]).sum(axis=1)
        Rs[t], ps[t] = R, p
    return Frames(Rs, ps, commanded)
