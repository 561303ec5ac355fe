"""Camera cloud -> model input (pure): camera frame -> EE frame with the calibration, crop to a box around the EE,
voxel downsample, then farthest-point sampling to exactly P points (padding by repetition when fewer remain).
The data set builder and the runtime both call `prepare_cloud`, so the model sees the same thing in both."""
from __future__ import annotations

import numpy as np

from ecs_runtime import se3
from ecs_runtime.config import CloudConfig


class EmptyCloudError(ValueError):
    """Nothing of the cloud is left in the crop box."""


def prepare_cloud(points_camera: np.ndarray, T_base_camera: np.ndarray, T_base_ee: np.ndarray,
                  cfg: CloudConfig) -> np.ndarray:
    """(N, 3) camera-frame points -> (P, 3) float32 points in the EE frame."""
    import open3d as o3d  # here, not at module level: see ecs_runtime.perception
    T_ee_camera = se3.inverse(T_base_ee) @ T_base_camera
    p = se3.transform_points(T_ee_camera, np.asarray(points_camera, float))
    p = p[np.all((p >= cfg.box_min_m) & (p <= cfg.box_max_m), axis=1)]
    if len(p) == 0:
        raise EmptyCloudError("no camera points in the crop box around the EE")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p)).voxel_down_sample(cfg.voxel_m)
    n = len(pcd.points)
    if n > cfg.num_points:
        pcd = pcd.farthest_point_down_sample(cfg.num_points)
    out = np.asarray(pcd.points, np.float32)
    if len(out) < cfg.num_points:  # repeat points rather than invent them
        out = out[np.arange(cfg.num_points) % len(out)]
    return out
