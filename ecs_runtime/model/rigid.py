"""Rigid-body baseline (paper Sec. 4.2): the tool is its unbent geometry, commanded poses are executed exactly and
the table is a known plane; contact = tool points below the plane, line = the two extreme penetrating points
across the blade. Pure numpy over (K, T) batches."""
from __future__ import annotations

import numpy as np

from ecs_runtime import se3
from ecs_runtime.model.base import Features, ModelInput, Rollout
from ecs_runtime.spatula import Spatula, blade_points_in_tool


class RigidContactModel:
    name = "rigid"

    def __init__(self, spatula: Spatula, flange_to_tool_m: float, table_height_m: float = 0.0,
                 point_spacing_m: float = 0.004):
        T_ee_tool = se3.make_pose(np.eye(3), [0.0, 0.0, flange_to_tool_m])
        self.points_ee = se3.transform_points(T_ee_tool, blade_points_in_tool(spatula, point_spacing_m))
        self.table_height_m = table_height_m
        # Across the blade = the tool's y axis; the extreme penetrating points along it are the furthest pair of
        # an edge contact, without an O(N^2) search per sample.
        self.across = np.array([0.0, 1.0, 0.0])

    def encode(self, obs: ModelInput) -> np.ndarray:
        return np.asarray(obs.T_world_ee, float)

    def features_at(self, T_world_ee: np.ndarray) -> Features:
        """(..., 4, 4) poses -> features of the rigid tool at each."""
        R, p = T_world_ee[..., :3, :3], T_world_ee[..., :3, 3]
        z_world = np.einsum("...j,nj->...n", R[..., 2, :], self.points_ee) + p[..., 2:3]
        inside = z_world < self.table_height_m
        s = self.points_ee @ self.across
        lo = np.where(inside, s, np.inf).argmin(axis=-1)
        hi = np.where(inside, s, -np.inf).argmax(axis=-1)
        touching = inside.any(axis=-1)
        line = np.stack([self.points_ee[lo], self.points_ee[hi]], axis=-2)
        line = np.where(touching[..., None, None], line, 0.0)
        shape = touching.shape
        return Features(touching.astype(float), line, np.full(shape + (6,), np.nan))

    def current(self, state: np.ndarray) -> Features:
        return self.features_at(state)

    def rollout(self, state: np.ndarray, actions: np.ndarray) -> Rollout:
        """state: one pose (4, 4) for every sample, or one per sample (K, 4, 4); actions (K, T, 6)."""
        f = self.features_at(se3.propagate_frames(state, actions))
        return Rollout(f.probability, f.line_ee, f.wrench, np.zeros(np.shape(actions)))

    plan_rollout = rollout  # it computes nothing the cost does not read
