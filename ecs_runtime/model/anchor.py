"""A learned model's contact line, held to the tool's known geometry.

The encoder reads the tool's shape from the cloud; on a tool unlike those it was trained on it can misplace the whole
contact along the blade (the unseen spatula, 2 cm longer than the training tools: 17 mm behind the scanned contact in
every state of a servoing run, while the unbent geometry was within 1-3 mm). With the blade pressed flat on the first
goal line after the approach, the geometry is at its most trustworthy (the blade barely bends), so the difference
between its contact and the encoder's there is taken as the encoder's error on this tool: a fixed offset in the
tool's (EE) frame, added to every line the model gives for the rest of the run. What the model learned about how the
line moves and bends stays its own.

And every endpoint stays on the blade: across it (the tool's y axis, which is the EE's) no further out than half its
width, since a contact cannot reach past the tool's edge. On the unseen spatula tilted onto one corner, the encoder put
that corner 3-6 mm past the edge in every state of a tilt run (train_a: 1-2 mm), and MPPI, matching the corner it was
shown to the goal's, held the real one that far inside it; the geometry's corner was within 0.5 mm."""
from __future__ import annotations

import dataclasses

import numpy as np

from ecs_runtime.model.base import Features, Rollout


class AnchorRefused(ValueError):
    """The model and the tool's geometry disagree by more than a model's error: wrong spatula file or wrong model."""


def line_offset(learned_line_ee: np.ndarray, geometry_line_ee: np.ndarray, max_offset_m: float) -> np.ndarray:
    """(3,) EE-frame offset moving the learned contact's midpoint onto the geometry's; AnchorRefused beyond
    max_offset_m."""
    offset = np.asarray(geometry_line_ee, float).mean(axis=0) - np.asarray(learned_line_ee, float).mean(axis=0)
    distance = float(np.linalg.norm(offset))
    if not distance <= max_offset_m:
        raise AnchorRefused(f"the model puts the contact {1e3 * distance:.1f} mm from where the tool's geometry puts "
                            f"it with the blade pressed on the first goal line (runtime.model.line_anchor_max_m = "
                            f"{max_offset_m}): is --spatula the tool on the arm, and the model one trained for it?")
    return offset


class AnchoredModel:
    """Any ContactModel with every contact line moved by a fixed EE-frame offset, and, given half_width_m, each
    endpoint's EE y clipped to +-half_width_m (the blade's edges)."""

    def __init__(self, model, offset_ee: np.ndarray, half_width_m: float | None = None):
        self.model = model
        self.name = model.name
        self.offset = np.asarray(offset_ee, float).reshape(3)
        self.half_width_m = half_width_m

    def _moved(self, features):
        line = np.asarray(features.line_ee, float) + self.offset
        if self.half_width_m is not None:
            line[..., 1] = np.clip(line[..., 1], -self.half_width_m, self.half_width_m)
        return dataclasses.replace(features, line_ee=line)

    def encode(self, obs):
        return self.model.encode(obs)

    def current(self, state) -> Features:
        return self._moved(self.model.current(state))

    def rollout(self, state, actions: np.ndarray) -> Rollout:
        return self._moved(self.model.rollout(state, actions))

    def plan_rollout(self, state, actions: np.ndarray) -> Rollout:
        return self._moved(self.model.plan_rollout(state, actions))
