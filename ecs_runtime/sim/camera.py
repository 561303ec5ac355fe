"""Ray-cast depth sensors: a D435-like camera (noisy) and a high-fidelity scanner (noise-free), by mj_multiRay."""
from __future__ import annotations

import math

import mujoco
import numpy as np

from ecs_runtime import se3
from ecs_runtime.config import DepthCameraConfig

NO_HIT = -1


def look_at(position, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """T_world_camera for an optical frame (x right, y down, z forward) at `position` looking at `target`."""
    position, target, up = (np.asarray(v, float) for v in (position, target, up))
    z = target - position
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight down or up: pick world -y as image right
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return se3.make_pose(np.stack([x, y, z], axis=1), position)


def pixel_rays(cfg: DepthCameraConfig) -> np.ndarray:
    """(H*W, 3) ray directions in the optical frame, scaled so that z = 1 (so depth = distance * ray_z)."""
    u, v = np.meshgrid(np.arange(cfg.width_px) + 0.5, np.arange(cfg.height_px) + 0.5)
    return np.stack([(u.ravel() - cfg.cx_px) / cfg.fx_px, (v.ravel() - cfg.cy_px) / cfg.fy_px,
                     np.ones(u.size)], axis=1)


def apply_depth_model(depth_m: np.ndarray, cos_incidence: np.ndarray, cfg: DepthCameraConfig,
                      rng: np.random.Generator) -> np.ndarray:
    """D435-like corruption of true depths (NaN = no hit): noise ~ z^2, grazing and random dropouts, quantisation.

    Returns the measured depth with NaN where the pixel is invalid.
    """
    z = depth_m.copy()
    if cfg.depth_noise_per_m > 0:
        z += rng.normal(size=z.shape) * cfg.depth_noise_per_m * z**2
    if cfg.depth_unit_m > 0:
        z = np.round(z / cfg.depth_unit_m) * cfg.depth_unit_m
    invalid = ~np.isfinite(z) | (z < cfg.min_depth_m) | (z > cfg.max_depth_m)
    invalid |= np.abs(cos_incidence) < math.cos(math.radians(cfg.grazing_dropout_deg))
    if cfg.dropout_fraction > 0:
        invalid |= rng.random(z.shape) < cfg.dropout_fraction
    z[invalid] = np.nan
    return z


class RayCastSensor:
    """A static depth sensor in a MuJoCo scene. Returns points in its optical frame or in the world frame."""

    def __init__(self, cfg: DepthCameraConfig):
        self.cfg = cfg
        self.T_world_sensor = look_at(cfg.position_m, cfg.look_at_m)
        self._rays_sensor = pixel_rays(cfg)
        norms = np.linalg.norm(self._rays_sensor, axis=1)
        self._unit_world = (self._rays_sensor / norms[:, None]) @ self.T_world_sensor[:3, :3].T
        self._ray_z = 1.0 / norms  # z component of each unit ray, optical frame
        n = len(norms)
        self._vec = np.ascontiguousarray(self._unit_world.reshape(-1))
        self._geomid = np.zeros(n, np.int32)
        self._dist = np.zeros(n)
        self._normal = np.zeros(3 * n)

    def true_depth(self, model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Per pixel: true depth (NaN where nothing is hit) and the cosine between ray and surface normal."""
        n = len(self._dist)
        mujoco.mj_multiRay(model, data, self.T_world_sensor[:3, 3].copy(), self._vec, None, True, -1,
                           self._geomid, self._dist, self._normal, n, self.cfg.max_depth_m * 2.0)
        hit = self._geomid != NO_HIT
        depth = np.where(hit, self._dist * self._ray_z, np.nan)
        cos = np.abs(np.sum(self._normal.reshape(-1, 3) * self._unit_world, axis=1))
        return depth, cos

    def cloud(self, model, data, rng: np.random.Generator | None, frame: str = "sensor") -> np.ndarray:
        """(N, 3) float32 valid points, in the sensor's optical frame or ("world") the world frame."""
        depth, cos = self.true_depth(model, data)
        if rng is not None:
            depth = apply_depth_model(depth, cos, self.cfg, rng)
        else:
            depth = np.where((depth >= self.cfg.min_depth_m) & (depth <= self.cfg.max_depth_m), depth, np.nan)
        valid = np.isfinite(depth)
        points = self._rays_sensor[valid] * depth[valid, None]
        if frame == "world":
            points = se3.transform_points(self.T_world_sensor, points)
        elif frame != "sensor":
            raise ValueError(f"frame must be 'sensor' or 'world', got {frame!r}")
        return points.astype(np.float32)
