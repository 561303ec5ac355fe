"""Goal files (goals/*.json): desired contact lines on the table, robot base frame, in order.

  {"name": "straight", "frame": "world", "epsilon_m": 0.01, "scene": "empty",
   "lines": [[[x, y, z], [x, y, z]], ...]}

Optional, "normal_force_n": the force the surface pushes back on the tool with (base z, N) all along the goal: the
contact feature's wrench part. Scraping needs it: which contact line a compliant blade makes says little about how
hard it presses, and a blade that touches lightly cuts paste above the table and leaves it there.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from ecs_runtime.config import SCENES
from ecs_runtime.files import InputFileError, read_text
from ecs_runtime.planning.reachability import ReachLimits, UnreachableGoal, check_reachable

KEYS = {"name", "frame", "epsilon_m", "lines", "scene", "description", "normal_force_n"}


class GoalError(ValueError):
    """The goal file is unusable; the message names the file and the problem."""


@dataclasses.dataclass(frozen=True)
class Goal:
    name: str
    epsilon_m: float
    lines: np.ndarray  # (N, 2, 3), world frame
    scene: str  # the twin scene to load; ignored on hardware
    path: str
    normal_force_n: float | None = None  # held all along the goal; None: any (the paper's goals)


@dataclasses.dataclass(frozen=True)
class GoalLimits:
    workspace_min_m: tuple[float, float, float]  # where contact lines may be (base frame)
    workspace_max_m: tuple[float, float, float]
    table_height_m: float
    table_tolerance_m: float  # how far off the table plane an endpoint may be
    min_line_length_m: float
    max_normal_force_n: float  # bridge.guard.max_force_n: a goal may not ask for a force that trips it

    @classmethod
    def of(cls, config) -> "GoalLimits":
        """The limits an EcsConfig sets: [runtime] goal_* and the cell's table height."""
        rc = config.runtime
        return cls(rc.goal_workspace_min_m, rc.goal_workspace_max_m, config.cell.table_height_m,
                   rc.goal_table_tolerance_m, rc.goal_min_line_length_m, config.bridge.guard.max_force_n)


def load_goal(path: Path, limits: GoalLimits) -> Goal:
    path = Path(path)
    where = f"goal {path}"
    try:
        data = json.loads(read_text(path, "goal"))
    except InputFileError as exc:
        raise GoalError(str(exc)) from None
    except json.JSONDecodeError as exc:
        raise GoalError(f"{where}: not valid JSON: {exc}") from None
    except RecursionError:
        raise GoalError(f"{where}: not valid JSON: nested too deeply") from None
    if not isinstance(data, dict):
        raise GoalError(f"{where}: expected a JSON object")
    unknown = sorted(set(data) - KEYS)
    if unknown:
        raise GoalError(f"{where}: unknown key {unknown[0]!r}")
    for key in ("name", "frame", "epsilon_m", "lines"):
        if key not in data:
            raise GoalError(f"{where}: missing key {key!r}")
    if not isinstance(data["name"], str) or not data["name"]:
        raise GoalError(f"{where}: name must be a non-empty string")
    if data["frame"] != "world":
        raise GoalError(f"{where}: frame must be \"world\" (the robot base frame), got {data['frame']!r}")
    eps = data["epsilon_m"]
    if not isinstance(eps, (int, float)) or isinstance(eps, bool) or not math.isfinite(eps) or eps <= 0:
        raise GoalError(f"{where}: epsilon_m must be a number > 0, got {eps!r}")
    force = data.get("normal_force_n")
    if force is not None:
        if not isinstance(force, (int, float)) or isinstance(force, bool) or not math.isfinite(force) or force <= 0:
            raise GoalError(f"{where}: normal_force_n must be a number > 0 (N), got {force!r}")
        if force >= limits.max_normal_force_n:
            raise GoalError(f"{where}: normal_force_n {force} N is not below the bridge's max_force_n "
                            f"{limits.max_normal_force_n} N, which stops the arm")
        force = float(force)
    scene = data.get("scene", "empty")
    if scene not in SCENES:
        raise GoalError(f"{where}: scene {scene!r} is not one of {', '.join(SCENES)}")
    raw = data["lines"]
    if not isinstance(raw, list) or not raw:
        raise GoalError(f"{where}: lines must be a non-empty list of [[x, y, z], [x, y, z]]")
    try:
        lines = np.array(raw, dtype=float)
    except (TypeError, ValueError):
        raise GoalError(f"{where}: lines must be numbers, each line [[x, y, z], [x, y, z]]") from None
    if lines.ndim != 3 or lines.shape[1:] != (2, 3):
        raise GoalError(f"{where}: each line must be two 3-D endpoints [[x, y, z], [x, y, z]], got shape "
                        f"{list(lines.shape[1:]) if lines.ndim == 3 else 'ragged'}")
    for i, line in enumerate(lines):
        name = f"{where}: line {i}"
        if not np.all(np.isfinite(line)):
            raise GoalError(f"{name}: not finite")
        length = float(np.linalg.norm(line[1] - line[0]))
        if length < limits.min_line_length_m:
            raise GoalError(f"{name}: length {length * 1000:.1f} mm is below {limits.min_line_length_m * 1000:.1f} mm")
        off = np.abs(line[:, 2] - limits.table_height_m).max()
        if off > limits.table_tolerance_m:
            raise GoalError(f"{name}: {off * 1000:.1f} mm off the table plane z = {limits.table_height_m} m "
                            f"(tolerance {limits.table_tolerance_m * 1000:.1f} mm)")
        lo, hi = np.asarray(limits.workspace_min_m), np.asarray(limits.workspace_max_m)
        outside = (line[:, :2] < lo[:2]) | (line[:, :2] > hi[:2])
        if outside.any():
            raise GoalError(f"{name}: endpoint {line[np.nonzero(outside)[0][0]].round(4).tolist()} is outside the "
                            f"workspace x {lo[0]}..{hi[0]} m, y {lo[1]}..{hi[1]} m")
    return Goal(data["name"], float(eps), lines, scene, str(path), force)


def scene_obstacles(config, scene: str) -> tuple:
    """The obstacles a goal's scene puts on the table: the twin's layout for its obstacle scene; none on hardware,
    where nothing in the config knows them."""
    if config.sim is None or scene != "target_obstacles":
        return ()
    return config.sim.layout.obstacles(config.cell.table_height_m)


def check_goal_reachable(goal: Goal, edge_width_m: float, config) -> None:
    """GoalError naming the file and the line if the tool's straight edge cannot make one of the goal's lines."""
    try:
        check_reachable(goal.lines, edge_width_m, scene_obstacles(config, goal.scene), ReachLimits.of(config),
                        config.cell.table_height_m)
    except UnreachableGoal as exc:
        raise GoalError(f"goal {goal.path}: {exc}") from None
