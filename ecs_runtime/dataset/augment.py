"""Occlusion augmentation (paper appendix): random ellipsoids inserted into the cloud, then hidden-point removal
(open3d, Katz et al. 2007) from the camera's viewpoint, so what an ellipsoid hides disappears."""
from __future__ import annotations

import numpy as np
import open3d as o3d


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
