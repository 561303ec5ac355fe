"""Model Predictive Path Integral control over action sequences (Williams et al.; the update of pytorch_mppi),
numpy only. The cost function maps (K, T, 6) sampled sequences to (K,) costs."""
from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from ecs_runtime.config import MppiConfig


class CostNotFinite(ArithmeticError):
    """Every sample's cost is NaN or infinite: the model gave garbage; nothing may be executed."""


@dataclasses.dataclass(frozen=True)
class Plan:
    sequence: np.ndarray  # (T, 6) the updated mean; sequence[0] is the action to execute
    cost: float  # cost of the mean sequence before the last update (sample 0 of the last iteration)
    min_cost: float
    costs_per_iteration: tuple[float, ...]  # weighted mean cost of each iteration's samples

    @property
    def action(self) -> np.ndarray:
        return self.sequence[0]


class Mppi:
    def __init__(self, cfg: MppiConfig, action_dim: int = 6):
        self.cfg = cfg
        self.base_sigma = np.asarray(cfg.noise_sigma, float)[:action_dim]
        self.sigma = self.base_sigma
        self.temperature = cfg.temperature
        self.bound = np.asarray(cfg.action_max, float)[:action_dim]
        self.rng = np.random.default_rng(cfg.seed)
        self.mean = np.zeros((cfg.horizon, action_dim))

    def plan(self, cost_fn: Callable[[np.ndarray], np.ndarray]) -> Plan:
        K, lam = self.cfg.num_samples, self.temperature
        history = []
        cost = min_cost = float("nan")
        for _ in range(self.cfg.iterations):
            noise = self.rng.normal(size=(K,) + self.mean.shape)
            rho = self.cfg.noise_correlation
            if rho > 0:
                for t in range(1, noise.shape[1]):
                    noise[:, t] = rho * noise[:, t - 1] + np.sqrt(1.0 - rho * rho) * noise[:, t]
            noise *= self.sigma
            noise[0] = 0.0  # sample 0 is the current mean itself
            samples = np.clip(self.mean + noise, -self.bound, self.bound)
            costs = np.asarray(cost_fn(samples), float) + self.control_cost(samples)
            finite = np.isfinite(costs)
            if not finite.any():
                raise CostNotFinite("every MPPI sample's cost is NaN or infinite")
            costs = np.where(finite, costs, np.inf)
            cost, min_cost = float(costs[0]), float(costs.min())
            weights = np.exp(-(costs - min_cost) / lam)
            weights /= weights.sum()
            history.append(float(weights[finite] @ costs[finite]))  # 0 * inf would be NaN
            self.mean = np.einsum("k,ktd->td", weights, samples)
        return Plan(self.mean.copy(), cost, min_cost, tuple(history))

    def control_cost(self, samples: np.ndarray) -> np.ndarray:
        """w * sum over the sequence of (a / sigma)^2: without it, components the task cost is blind to (pressing
        along the tool axis, spinning the wrist) random-walk to their bounds. Weighed by the configured sigma, so a
        widened search (explore) does not make large actions cheaper."""
        return self.cfg.control_cost_weight * np.square(samples / self.base_sigma).sum(axis=(1, 2))

    def explore(self, scale: float, temperature: float = 0.0) -> None:
        """Samples scale x noise_sigma and weighs them at temperature from here on (1 and 0: as configured, as
        stall_temperature's 0); a scale above 1 also drops the warm start, which is what the search was stuck near."""
        if scale > 1.0 and self.sigma is self.base_sigma:
            self.mean = np.zeros_like(self.mean)
        self.sigma = self.base_sigma if scale <= 1.0 else self.base_sigma * scale
        self.temperature = temperature if temperature > 0 else self.cfg.temperature

    def shift(self) -> None:
        """After executing mean[0]: warm start the next plan with the rest of the sequence."""
        self.mean = np.concatenate([self.mean[1:], np.zeros((1, self.mean.shape[1]))])
