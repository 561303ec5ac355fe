"""Full + Aug (paper appendix): random ellipsoids inserted into the cloud, then hidden-point removal (open3d, Katz et
al. 2007) from the camera's viewpoint, so what an ellipsoid hides disappears; applied to training windows."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d

from ecs_runtime import se3
from ecs_runtime.calibration.files import load_camera


def occlude(points: np.ndarray, camera_position: np.ndarray, rng: np.random.Generator, num_ellipsoids: int = 2,
            radius_range_m=(0.01, 0.04), points_per_ellipsoid: int = 300) -> np.ndarray:
    """(N, 3) -> (M, 3): the cloud with ellipsoids added near it, keeping only what the camera would still see."""
    points = np.asarray(points, float)
    blobs = []
    for _ in range(num_ellipsoids):
        center = points[rng.integers(len(points))] + rng.normal(size=3) * 0.02
        # Between the camera and the cloud, so it occludes something.
        center = center + 0.3 * (np.asarray(camera_position) - center) * rng.uniform(0.1, 0.5)
        radii = rng.uniform(*radius_range_m, size=3)
        d = rng.normal(size=(points_per_ellipsoid, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        blobs.append(center + d * radii)
    cloud = np.concatenate([points] + blobs)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
    diameter = np.linalg.norm(cloud.max(axis=0) - cloud.min(axis=0))
    _, visible = pcd.hidden_point_removal(np.asarray(camera_position, float), diameter * 100.0)
    return cloud[np.asarray(visible)]


class OcclusionAugment:
    def __init__(self, T_base_camera: np.ndarray, probability: float, num_ellipsoids: int, radius_range_m):
        self.T_base_camera = T_base_camera
        self.probability, self.num_ellipsoids, self.radius_range_m = probability, num_ellipsoids, radius_range_m

    @classmethod
    def from_config(cls, cfg) -> "OcclusionAugment":
        return cls(load_camera(Path(cfg.camera_file)), cfg.augment.occlusion_probability,
                   cfg.augment.num_ellipsoids, cfg.augment.radius_range_m)

    def __call__(self, cloud: np.ndarray, T_world_ee: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(B, T+1, P, 3) EE-frame clouds -> same shape, some occluded (the occluders' visible points stay,
        as a real occluder's would) then resampled back to P points."""
        out = cloud.copy()
        P = cloud.shape[2]
        for b, t in zip(*np.nonzero(rng.random(cloud.shape[:2]) < self.probability)):
            camera_in_ee = (se3.inverse(T_world_ee[b, t]) @ self.T_base_camera)[:3, 3]
            kept = occlude(cloud[b, t], camera_in_ee, rng, self.num_ellipsoids, self.radius_range_m)
            if len(kept) == 0:
                continue
            out[b, t] = kept[rng.choice(len(kept), P, replace=len(kept) < P)]
        return out
