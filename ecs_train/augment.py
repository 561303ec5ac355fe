"""Full + Aug (paper appendix): random ellipsoids inserted into the cloud between it and the camera; what an ellipsoid
hides from the camera disappears, and only its faces toward the camera stay, as a real occluder's would. Applied to
training windows."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ecs_runtime import se3
from ecs_runtime.calibration.files import load_camera

# A point is hidden when the ray to it enters a solid ellipsoid before this fraction of the way: a point on the
# ellipsoid's own surface facing the camera (entered exactly there) stays.
_ENTRY_BEFORE = 1.0 - 1e-6


def hidden_by_ellipsoids(points: np.ndarray, camera_position: np.ndarray, centers: np.ndarray,
                         radii: np.ndarray) -> np.ndarray:
    """(N,) bool: the segment from the camera to each point enters one of the solid, axis-aligned ellipsoids
    (centers, radii: (E, 3)) before it reaches the point. Exact, in each ellipsoid's unit-sphere coordinates; an
    ellipsoid around the camera hides nothing."""
    points = np.asarray(points, float)
    hidden = np.zeros(len(points), bool)
    for center, r in zip(np.atleast_2d(centers), np.atleast_2d(radii)):
        o = (np.asarray(camera_position, float) - center) / r
        d = (points - center) / r - o
        a = np.einsum("ij,ij->i", d, d)
        b = d @ o
        c = o @ o - 1.0
        disc = b * b - a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            entry = (-b - np.sqrt(disc)) / a
        hidden |= (disc > 0) & (c > 0) & (entry > 0) & (entry < _ENTRY_BEFORE)
    return hidden


def occlude(points: np.ndarray, camera_position: np.ndarray, rng: np.random.Generator, num_ellipsoids: int = 2,
            radius_range_m=(0.01, 0.04), points_per_ellipsoid: int = 300) -> np.ndarray:
    """(N, 3) -> (M, 3): the cloud with ellipsoids added near it, keeping only what the camera would still see."""
    points = np.asarray(points, float)
    centers, radii, blobs = [], [], []
    for _ in range(num_ellipsoids):
        center = points[rng.integers(len(points))] + rng.normal(size=3) * 0.02
        # Between the camera and the cloud, so it occludes something.
        center = center + 0.3 * (np.asarray(camera_position) - center) * rng.uniform(0.1, 0.5)
        r = rng.uniform(*radius_range_m, size=3)
        d = rng.normal(size=(points_per_ellipsoid, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        centers.append(center)
        radii.append(r)
        blobs.append(center + d * r)
    cloud = np.concatenate([points] + blobs)
    return cloud[~hidden_by_ellipsoids(cloud, camera_position, np.array(centers), np.array(radii))]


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
