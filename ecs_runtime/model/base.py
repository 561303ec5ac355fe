"""The interface the planner and the offline evaluation use, whatever the model behind it."""
from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as np


@dataclasses.dataclass(frozen=True)
class ModelInput:
    cloud_ee: np.ndarray  # (P, 3) prepared cloud, EE frame (ecs_runtime.perception.cloud.prepare_cloud)
    wrench_history: np.ndarray  # (4, 6) the last 4 filtered wrenches, EE frame
    T_world_ee: np.ndarray  # (4, 4) measured EE pose


@dataclasses.dataclass(frozen=True)
class Features:
    """Contact features, leading dims (..., ): probability (...), line (..., 2, 3) in that step's EE frame,
    wrench (..., 6) in the EE frame (NaN where the model does not predict it)."""
    probability: np.ndarray
    line_ee: np.ndarray
    wrench: np.ndarray


@dataclasses.dataclass(frozen=True)
class Rollout(Features):
    """Per sample and step t = 1..T (leading dims (K, T)); offset (K, T, 6) is the predicted action offset
    delta a_t (translation, rotation vector; zeros when the model does not predict one)."""
    offset: np.ndarray


class ContactModel(Protocol):
    name: str

    def encode(self, obs: ModelInput):
        """-> an opaque state that `current` and `rollout` take."""

    def current(self, state) -> Features:
        """The decoded features at t = 0."""

    def rollout(self, state, actions: np.ndarray) -> Rollout:
        """actions (K, T, 6), EE-frame pose deltas -> predicted features for each sample and step."""

    def plan_rollout(self, state, actions: np.ndarray) -> Rollout:
        """rollout, but only what the planner's cost reads (probability, line, offset) and as fast as the model can:
        the wrench may be NaN."""
