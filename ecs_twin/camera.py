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

    def true_depth(self, model: mujoco.MjModel, data: mujoco.MjData, pixels: np.ndarray | None = None,
                   incidence: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Per pixel (all, or the given indices): true depth (NaN where nothing is hit) and |cos| of the angle
        between ray and surface normal (None unless incidence: only the noise model reads it)."""
        if pixels is None:
            vec, geomid, dist, normal, unit, ray_z = (self._vec, self._geomid, self._dist, self._normal,
                                                      self._unit_world, self._ray_z)
        else:
            unit, ray_z = self._unit_world[pixels], self._ray_z[pixels]
            vec = np.ascontiguousarray(unit.reshape(-1))
            geomid, dist, normal = np.zeros(len(pixels), np.int32), np.zeros(len(pixels)), np.zeros(3 * len(pixels))
        mujoco.mj_multiRay(model, data, self.T_world_sensor[:3, 3].copy(), vec, None, True, -1,
                           geomid, dist, normal, len(dist), self.cfg.max_depth_m * 2.0)
        hit = geomid != NO_HIT
        depth = np.where(hit, dist * ray_z, np.nan)
        if not incidence:
            return depth, None
        return depth, np.abs(np.sum(normal.reshape(-1, 3) * unit, axis=1))

    def pixels_seeing(self, box_min_world, box_max_world) -> np.ndarray:
        """Indices of the pixels inside the image rectangle that bounds a world box's projection (a sensor ROI)."""
        corners = np.array([[x, y, z] for x in (box_min_world[0], box_max_world[0])
                            for y in (box_min_world[1], box_max_world[1]) for z in (box_min_world[2], box_max_world[2])])
        c = se3.transform_points(se3.inverse(self.T_world_sensor), corners)
        c = c[c[:, 2] > 1e-6]
        if len(c) == 0:
            return np.zeros(0, int)
        u = c[:, 0] / c[:, 2] * self.cfg.fx_px + self.cfg.cx_px
        v = c[:, 1] / c[:, 2] * self.cfg.fy_px + self.cfg.cy_px
        u0, u1 = np.clip([np.floor(u.min()), np.ceil(u.max())], 0, self.cfg.width_px).astype(int)
        v0, v1 = np.clip([np.floor(v.min()), np.ceil(v.max())], 0, self.cfg.height_px).astype(int)
        uu, vv = np.meshgrid(np.arange(u0, u1), np.arange(v0, v1))
        return (vv * self.cfg.width_px + uu).ravel()

    def cloud(self, model, data, rng: np.random.Generator | None, frame: str = "sensor",
              box_world: tuple | None = None) -> np.ndarray:
        """(N, 3) float32 valid points, in the sensor's optical frame or ("world") the world frame.

        box_world = (min, max): cast only the rays that can see the box and keep only the points inside it,
        as a scanner's 3-D region of interest does."""
        pixels = None if box_world is None else self.pixels_seeing(*box_world)
        depth, cos = self.true_depth(model, data, pixels, incidence=rng is not None)
        rays = self._rays_sensor if pixels is None else self._rays_sensor[pixels]
        if rng is not None:
            depth = apply_depth_model(depth, cos, self.cfg, rng)
        else:
            depth = np.where((depth >= self.cfg.min_depth_m) & (depth <= self.cfg.max_depth_m), depth, np.nan)
        valid = np.isfinite(depth)
        points = rays[valid] * depth[valid, None]
        if frame == "world" or box_world is not None:
            world = se3.transform_points(self.T_world_sensor, points)
            if box_world is not None:
                inside = np.all((world >= box_world[0]) & (world <= box_world[1]), axis=1)
                world, points = world[inside], points[inside]
            if frame == "world":
                points = world
        if frame not in ("sensor", "world"):
            raise ValueError(f"frame must be 'sensor' or 'world', got {frame!r}")
        return points.astype(np.float32)
