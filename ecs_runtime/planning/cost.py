"""Paper Eq. 3: track the next T goal lines with the predicted world-frame contact line, and keep contact."""
from __future__ import annotations

import numpy as np

from ecs_runtime import se3
from ecs_runtime.config import CostConfig
from ecs_runtime.geometry import line_distance


def goal_window(goals: np.ndarray, index: int, horizon: int) -> np.ndarray:
    """(T, 2, 3): goals index .. index + T - 1, the last goal repeated past the end."""
    idx = np.minimum(np.arange(index, index + horizon), len(goals) - 1)
    return goals[idx]


def advance_goal(line: np.ndarray, goals: np.ndarray, index: int, epsilon_m: float) -> int:
    """The goal index past g_i when line (the predicted next line: the paper's rule; or the current one) is within
    epsilon of it, or when it is already nearer the goal after it (a tool carried past a goal would otherwise chase
    it backwards for ever)."""
    while index < len(goals):
        here = line_distance(line, goals[index])
        if here < epsilon_m or (index + 1 < len(goals) and line_distance(line, goals[index + 1]) < here):
            index += 1
        else:
            break
    return index


def resample_goals(goals: np.ndarray, max_spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The goal lines with lines interpolated (endpoint by endpoint, matched the cheaper way round) between
    consecutive ones, so that none lies more than max_spacing_m from the one before: each step of MPPI's horizon
    then aims about one action's reach ahead, not a whole goal spacing, and a path that turns is not cut short.
    -> (lines (M, 2, 3), source (M,)): source[j] is the index of the given line at or after line j."""
    goals = np.asarray(goals, float)
    lines, source = [goals[0]], [0]
    for i in range(1, len(goals)):
        a, b = goals[i - 1], goals[i]
        distance = line_distance(a, b)
        if np.linalg.norm(b - a, axis=1).mean() > distance:  # line_distance matched them the other way round
            b = b[::-1]
        steps = max(1, int(np.ceil(distance / max_spacing_m - 1e-9)))
        for k in range(1, steps):
            lines.append(a + (b - a) * (k / steps))
            source.append(i)
        lines.append(goals[i])
        source.append(i)
    return np.array(lines), np.array(source)


def lines_to_world(frames: np.ndarray, line_ee: np.ndarray) -> np.ndarray:
    """frames (..., 4, 4), lines (..., 2, 3) in those frames -> world."""
    return np.einsum("...ij,...kj->...ki", frames[..., :3, :3], line_ee) + frames[..., None, :3, 3]


def tracking_cost(line_world: np.ndarray, probability: np.ndarray, goals: np.ndarray, cfg: CostConfig) -> np.ndarray:
    """line_world (K, T, 2, 3), probability (K, T), goals (T, 2, 3) -> (K,): the sum over steps of d (the mean
    endpoint distance, endpoints matched the cheaper way round, as geometry.line_distance) and the contact penalty.
    Computed component-major (T, 2, 3, K): a view of the array rollout_cost builds, and several times faster."""
    world = np.asarray(line_world, float).transpose(1, 2, 3, 0)
    g = np.asarray(goals, float)[:, :, :, None]
    direct = np.sqrt(np.square(world - g).sum(axis=2)).mean(axis=1)
    swapped = np.sqrt(np.square(world - g[:, ::-1]).sum(axis=2)).mean(axis=1)
    distance = np.minimum(direct, swapped).sum(axis=0)
    if cfg.length_weight > 0:
        length = np.sqrt(np.square(world[:, 1] - world[:, 0]).sum(axis=1))  # (T, K)
        goal_length = np.sqrt(np.square(g[:, 1] - g[:, 0]).sum(axis=1))  # (T, 1)
        distance = distance + cfg.length_weight * np.abs(length - goal_length).sum(axis=0)
    return distance + (cfg.phi * np.clip(cfg.psi - probability, 0.0, None)).sum(axis=1)


def normal_force(R: np.ndarray, wrench_ee: np.ndarray) -> np.ndarray:
    """The surface's push on the tool along base z, (K, T): the predicted EE-frame wrench (K, T, 6) (what the
    environment exerts on the tool) turned by the rollout's frames R (T, 3, 3, K), se3.Frames' layout."""
    force = np.asarray(wrench_ee, float)[..., :3].transpose(1, 2, 0)  # (T, 3, K)
    return (np.asarray(R, float)[:, 2] * force).sum(axis=1).T


def force_cost(normal_force_n: np.ndarray, goal_force_n: float, cfg: CostConfig) -> np.ndarray:
    """(K, T) predicted normal forces -> (K,): force_weight_m_per_n * sum over steps of |F - the goal's force|."""
    return cfg.force_weight_m_per_n * np.abs(np.asarray(normal_force_n, float) - goal_force_n).sum(axis=1)


def rollout_cost(model, state, T_world_ee: np.ndarray, actions: np.ndarray, goals: np.ndarray,
                 cfg: CostConfig, workspace: tuple[np.ndarray, np.ndarray] | None = None, *, full: bool = True,
                 max_step_m: float | None = None, goal_force_n: float | None = None):
    """Scores sampled sequences with a ContactModel: frames T_t = T_{t-1} exp(a_t) exp(delta a_t).
    Returns (costs (K,), rollout, world lines (K, T, 2, 3)). Non-finite predictions, and sequences whose commanded
    EE positions T_{t-1} exp(a_t) leave the bridge's workspace box, or whose steps move the EE further than max_step_m
    (the bridge would reject either), cost infinity. A goal's normal force (goal_force_n) adds force_cost on the
    predicted wrench, which needs full=True.
    full=False asks the model only for what the cost uses (its planner graph, if it has one: no wrench)."""
    roll = model.rollout(state, actions) if full else model.plan_rollout(state, actions)
    path = se3.propagate(T_world_ee, actions, roll.offset)
    line = np.asarray(roll.line_ee, float).transpose(1, 2, 3, 0)  # (T, 2, 3, K)
    world = (path.R[:, None] * line[:, :, None]).sum(axis=3) + path.p[:, None]  # (T, 2, 3, K)
    world = world.transpose(3, 0, 1, 2)  # (K, T, 2, 3), a view
    costs = tracking_cost(world, roll.probability, goals, cfg)
    if goal_force_n is not None:
        costs = costs + force_cost(normal_force(path.R, roll.wrench), goal_force_n, cfg)
    bad = ~(np.isfinite(world).all(axis=(1, 2, 3)) & np.isfinite(roll.probability).all(axis=1) & np.isfinite(costs))
    if workspace is not None:
        lo, hi = (np.asarray(b, float)[None, :, None] for b in workspace)
        bad |= ((path.commanded < lo) | (path.commanded > hi)).any(axis=(0, 1))
    if max_step_m is not None:
        bad |= np.sqrt(np.square(np.asarray(actions, float)[..., :3]).sum(axis=-1)).max(axis=1) > max_step_m
    return np.where(bad, np.inf, costs), roll, world


def planner_workspace(guard, margin_m: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """The box the planner keeps commanded positions in: the bridge guard's, a margin inside it, so the arm's
    compliance cannot carry a target over its edge."""
    return np.asarray(guard.workspace_min_m) + margin_m, np.asarray(guard.workspace_max_m) - margin_m


def planner_step_limit(guard, margin_m: float = 0.005) -> float:
    """The longest EE step the planner commands: the bridge guard's |target - measured| limit, less what the arm's
    compliance already leaves between them in contact."""
    return float(guard.max_step_translation_m) - margin_m


def wrench_compensation(wrench_now: np.ndarray, wrench_next: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
    """EE-frame pose correction (6,) for the impedance controller's steady-state error: it settles where
    stiffness * (target - pose) balances the contact wrench, so a predicted wrench change dw needs the target moved
    by -dw / stiffness (the wrench is what the environment exerts on the tool) to realize the planned pose."""
    return -(np.asarray(wrench_next, float) - np.asarray(wrench_now, float)) / np.asarray(stiffness, float)
