"""Full + Aug: the occlusion augmentation of ecs_runtime.dataset.augment applied to training windows."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ecs_runtime import se3
from ecs_runtime.calibration.files import load_camera
from ecs_runtime.dataset.augment import occlude


class OcclusionAugment:
    def __init__(self, T_base_camera: np.ndarray, probability: float, num_ellipsoids: int, radius_range_m):
        self.T_base_camera = T_base_camera
        self.probability, self.num_ellipsoids, self.radius_range_m = probability, num_ellipsoids, radius_range_m

    @classmethod
    def from_config(cls, cfg, root: Path) -> "OcclusionAugment":
        return cls(load_camera(root / cfg.camera_file), cfg.augment.occlusion_probability,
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
