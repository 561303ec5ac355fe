"""A goal's lines must be ones the tool's straight edge can make: the full edge or a corner, clear of obstacles."""
import dataclasses
import json

import numpy as np
import pytest

from ecs_runtime.config import EcsConfig, Obstacle, load_config
from ecs_runtime.planning.goals import GoalError, GoalLimits, check_goal_reachable, load_goal, scene_obstacles
from ecs_runtime.planning.reachability import ReachLimits, UnreachableGoal, check_reachable
from ecs_runtime.spatula import load_spatula

LIMITS = ReachLimits(edge_tolerance_m=0.005, corner_max_tilt_deg=10.0, obstacle_clearance_m=0.0005)
W = 0.08


def line(x, y0, y1):
    return [[x, y0, 0.0], [x, y1, 0.0]]


def pair(gap_m, height_m, x=0.55):
    """Two boxes 3 cm wide (y) either side of y = 0 with gap_m between them, 4 cm along x."""
    return [Obstacle(f"obstacle_{i}", (x, s * (gap_m / 2 + 0.015), height_m / 2), (0.04, 0.03, height_m))
            for i, s in enumerate((1, -1))]


def test_the_full_edge_and_a_corner_of_it_are_reachable_on_an_empty_table():
    check_reachable(np.array([line(0.5, -0.04, 0.04), line(0.51, -0.04, 0.0), line(0.52, 0.03, 0.04)]), W, (),
                    LIMITS)


def test_a_line_longer_than_the_edge_is_refused():
    with pytest.raises(UnreachableGoal, match=r"line 1: 9\.0 cm long, more than the tool's 8\.0 cm edge"):
        check_reachable(np.array([line(0.5, -0.04, 0.04), line(0.51, -0.045, 0.045)]), W, (), LIMITS)


def test_a_centred_contact_narrower_than_the_edge_between_tall_obstacles_is_refused():
    """4 cm centred between two 4 cm tall boxes 5 cm apart: either corner leaves 4 cm of edge raised over a box."""
    lines = np.array([line(0.50, -0.04, 0.04), line(0.55, -0.02, 0.02)])
    with pytest.raises(UnreachableGoal) as err:
        check_reachable(lines, W, pair(0.05, 0.04), LIMITS)
    message = str(err.value)
    assert message.startswith("line 1: a 4.0 cm contact on the 8.0 cm edge is a corner contact")
    assert "obstacle_0" in message and "obstacle_1" in message and "stands 40.0 mm" in message


def test_the_raised_side_passes_over_an_obstacle_low_enough():
    # The raised side enters the boxes' footprint 14.5 mm past the contact: at 10 deg it is up to 2.6 mm high there.
    check_reachable(np.array([line(0.55, -0.02, 0.02)]), W, pair(0.07, 0.001), LIMITS)
    with pytest.raises(UnreachableGoal, match="line 0"):
        check_reachable(np.array([line(0.55, -0.02, 0.02)]), W, pair(0.07, 0.003), LIMITS)


def test_a_corner_contact_needs_only_one_clear_side():
    one = [pair(0.05, 0.04)[0]]  # a tall box on the +y side only: the corner at +y, raised side towards -y
    check_reachable(np.array([line(0.55, -0.02, 0.02)]), W, one, LIMITS)


def test_a_contact_over_an_obstacle_is_refused():
    with pytest.raises(UnreachableGoal, match="line 0: the contact runs over obstacle_0"):
        check_reachable(np.array([line(0.55, -0.04, 0.04)]), W, pair(0.05, 0.001), LIMITS)


def test_every_shipped_goal_is_reachable_with_the_default_tool_in_its_scene(repo):
    config = load_config(EcsConfig)
    width = load_spatula(config.cell.tool).width_m
    paths = sorted((repo / "goals").glob("*.json")) + sorted((repo / "goals" / "families").glob("*.json"))
    for path in paths:
        check_goal_reachable(load_goal(path, GoalLimits.of(config)), width, config)


def test_the_old_centred_obstacle_goal_is_refused_naming_the_file_and_line(tmp_path):
    """The twin's obstacle scene with boxes standing where a centred narrowing would raise the blade over them."""
    config = load_config(EcsConfig, overrides=["sim.layout.obstacle_centers_m=[[0.55, 0.04], [0.55, -0.04]]",
                                               "sim.layout.obstacle_size_m=[0.04, 0.03, 0.04]"])
    xs = np.round(np.arange(0.50, 0.625, 0.01), 2)
    half = [0.04, 0.035, 0.03, 0.025, 0.02, 0.02, 0.02, 0.02, 0.02, 0.025, 0.03, 0.035, 0.04]
    path = tmp_path / "centred.json"
    path.write_text(json.dumps({"name": "centred", "frame": "world", "epsilon_m": 0.005, "scene": "target_obstacles",
                                "lines": [line(float(x), -h, h) for x, h in zip(xs, half)]}))
    goal = load_goal(path, GoalLimits.of(config))
    with pytest.raises(GoalError, match=rf"goal {path}: line 3: the contact runs over obstacle_0"):
        check_goal_reachable(goal, W, config)
    check_goal_reachable(dataclasses.replace(goal, scene="empty"), W, config)  # no obstacles: a corner will do


def test_no_full_edge_pass_over_the_twins_target_clears_its_obstacles():
    """The obstacle scene asks for a corner contact (the paper's Fig. 1): every placement of the full edge across the
    target, at each station along it, runs over or raises onto an obstacle (the shipped corner goal is reachable:
    test_every_shipped_goal_is_reachable_with_the_default_tool_in_its_scene)."""
    config = load_config(EcsConfig)
    layout, width = config.sim.layout, load_spatula(config.cell.tool).width_m
    obstacles = scene_obstacles(config, "target_obstacles")
    (cx, cy), (sx, sy) = layout.target_center_m, layout.target_size_m
    for x in np.linspace(cx - sx / 2, cx + sx / 2, 5):
        for y0 in np.arange(cy + sy / 2 - width, cy - sy / 2 + 1e-9, 0.001):  # every full edge that covers it
            with pytest.raises(UnreachableGoal, match="obstacle"):
                check_reachable(np.array([line(x, y0, y0 + width)]), width, obstacles, ReachLimits.of(config),
                                config.cell.table_height_m)
