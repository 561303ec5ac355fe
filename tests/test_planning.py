"""Pure planning math: MPPI on a toy system, SE(3) propagation vs scipy, the Eq. 3 cost, goal files, IoU."""
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from shapely.geometry import box

from ecs_runtime import se3
from ecs_runtime.config import CostConfig, MppiConfig
from ecs_runtime.geometry import line_distance
from ecs_runtime.planning import cost as eq3
from ecs_runtime.planning.goals import GoalError, GoalLimits, load_goal
from ecs_runtime.planning.iou import iou, swept_area
from ecs_runtime.planning.mppi import CostNotFinite, Mppi

TOY = MppiConfig(num_samples=512, horizon=5, iterations=3, temperature=0.01, noise_sigma=(0.02,) * 6,
                 action_max=(0.1,) * 6, control_cost_weight=0.0, noise_correlation=0.0, stall_actions=0,
                 stall_sigma_scale=2.0, stall_temperature=0.0, pivot="ee", seed=3)


def toy_cost(x0, goal):
    """x_{t+1} = x_t + a_t in R^6; cost = sum over the horizon of |x_t - goal|."""
    def f(actions):
        x = x0 + np.cumsum(actions, axis=1)
        return np.linalg.norm(x - goal, axis=-1).sum(axis=1)
    return f


def test_mppi_drives_a_linear_system_to_its_goal():
    mppi, x, goal = Mppi(TOY), np.zeros(6), np.array([0.3, -0.2, 0.1, 0.0, 0.25, -0.15])
    errors = []
    for _ in range(25):
        plan = mppi.plan(toy_cost(x, goal))
        x = x + plan.action
        mppi.shift()
        errors.append(np.linalg.norm(x - goal))
    # From 0.37 away to within the sampling noise (sigma 0.02 per component).
    assert errors[-1] < 0.03 and errors[-1] < 0.1 * np.linalg.norm(goal)


def test_mppi_iterations_lower_the_cost():
    mppi = Mppi(MppiConfig(**{**TOY.__dict__, "iterations": 6}))
    plan = mppi.plan(toy_cost(np.zeros(6), np.full(6, 0.2)))
    assert plan.costs_per_iteration[-1] < plan.costs_per_iteration[0]


def test_mppi_with_a_seed_repeats_exactly():
    a = Mppi(TOY).plan(toy_cost(np.zeros(6), np.full(6, 0.2)))
    b = Mppi(TOY).plan(toy_cost(np.zeros(6), np.full(6, 0.2)))
    assert np.array_equal(a.sequence, b.sequence)
    c = Mppi(MppiConfig(**{**TOY.__dict__, "seed": 4})).plan(toy_cost(np.zeros(6), np.full(6, 0.2)))
    assert not np.array_equal(a.sequence, c.sequence)


def test_mppi_samples_and_plans_stay_in_bounds():
    seen = []

    def far(actions):
        seen.append(actions.copy())
        return toy_cost(np.zeros(6), np.full(6, 10.0))(actions)  # pulls every action to its bound
    plan = Mppi(TOY).plan(far)
    assert max(np.abs(s).max() for s in seen) <= 0.1 + 1e-12
    assert np.abs(plan.sequence).max() <= 0.1 + 1e-12


def test_control_cost_keeps_components_the_task_ignores_near_zero():
    def only_x(actions):  # the task sees component 0 only
        return np.abs(0.05 - actions[:, :, 0].sum(axis=1))
    free = Mppi(MppiConfig(**{**TOY.__dict__, "iterations": 8})).plan(only_x)
    held = Mppi(MppiConfig(**{**TOY.__dict__, "iterations": 8, "control_cost_weight": 0.01})).plan(only_x)
    assert np.abs(held.sequence[:, 1:]).mean() < 0.5 * np.abs(free.sequence[:, 1:]).mean()


def test_sequences_leaving_the_workspace_cost_infinity():
    from ecs_runtime.model.rigid import RigidContactModel
    from ecs_runtime.spatula import load_spatula
    model = RigidContactModel(load_spatula("train_a"), 0.035)
    T0 = se3.make_pose(np.eye(3), [0.5, 0.0, 0.3])
    actions = np.zeros((2, 3, 6))
    actions[1, :, 0] = 0.02  # 6 cm along x: past the box's edge at 0.55
    goals = np.zeros((3, 2, 3))
    costs, _, _ = eq3.rollout_cost(model, T0, T0, actions, goals, CostConfig(0.45, 0.05, 0.0, 0.0),
                                   (np.array([0.2, -0.4, 0.03]), np.array([0.55, 0.4, 0.6])))
    assert np.isfinite(costs[0]) and costs[1] == np.inf


def test_mppi_ignores_infinite_samples_without_warnings():
    import warnings

    def half_infinite(actions):
        c = toy_cost(np.zeros(6), np.full(6, 0.2))(actions)
        c[1::2] = np.inf
        return c
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plan = Mppi(TOY).plan(half_infinite)
    assert all(np.isfinite(plan.costs_per_iteration))


def test_mppi_refuses_when_every_cost_is_nan():
    with pytest.raises(CostNotFinite):
        Mppi(TOY).plan(lambda a: np.full(len(a), np.nan))


def test_se3_propagation_matches_scipy():
    rng = np.random.default_rng(0)
    K, T = 16, 5
    T0 = se3.make_pose(Rotation.random(random_state=1).as_matrix(), rng.normal(size=3))
    actions = np.concatenate([rng.normal(0, 0.02, (K, T, 3)), rng.normal(0, 0.3, (K, T, 3))], axis=-1)
    offsets = np.concatenate([rng.normal(0, 0.005, (K, T, 3)), rng.normal(0, 0.1, (K, T, 3))], axis=-1)
    frames = se3.propagate_frames(T0, actions, offsets)
    path = se3.propagate(T0, actions, offsets)
    for k in range(K):
        R, p = Rotation.from_matrix(T0[:3, :3]), T0[:3, 3].copy()
        for t in range(T):
            commanded = p + R.apply(actions[k, t, :3])  # T_{t-1} exp(a_t): where the arm is sent
            for step in (actions[k, t], offsets[k, t]):
                p = p + R.apply(step[:3])
                R = R * Rotation.from_rotvec(step[3:])
            np.testing.assert_allclose(frames[k, t, :3, :3], R.as_matrix(), atol=1e-12)
            np.testing.assert_allclose(frames[k, t, :3, 3], p, atol=1e-12)
            np.testing.assert_allclose(path.commanded[t, :, k], commanded, atol=1e-12)
            np.testing.assert_allclose(path.R[t, :, :, k], R.as_matrix(), atol=1e-12)


def test_se3_propagation_from_one_start_per_sample_and_tiny_rotations():
    rng = np.random.default_rng(2)
    starts = np.stack([se3.make_pose(Rotation.random(random_state=s).as_matrix(), rng.normal(size=3))
                       for s in range(4)])
    actions = np.concatenate([rng.normal(0, 0.02, (4, 3, 3)), rng.normal(0, 1e-9, (4, 3, 3))], axis=-1)
    frames = se3.propagate_frames(starts, actions)
    for k in range(4):
        np.testing.assert_allclose(frames[k], se3.propagate_frames(starts[k], actions[k:k + 1])[0], atol=1e-15)
        expected = starts[k]
        for t in range(3):
            expected = expected @ se3.make_pose(Rotation.from_rotvec(actions[k, t, 3:]).as_matrix(),
                                                actions[k, t, :3])
        np.testing.assert_allclose(frames[k, -1], expected, atol=1e-12)


def test_the_workspace_check_judges_where_the_arm_is_sent_after_the_predicted_offset():
    """The commanded target of step t is the predicted frame of step t - 1 moved by a_t, as the runtime sends it
    relative to the measured pose: an offset that carries the tool towards the box's edge makes the next action's
    target leave it."""
    class Drifting:  # predicts a 3 cm drift along x at every step, no contact change
        def rollout(self, state, actions):
            from ecs_runtime.model.base import Rollout
            K, T = actions.shape[:2]
            offset = np.zeros((K, T, 6))
            offset[..., 0] = 0.03
            return Rollout(np.ones((K, T)), np.zeros((K, T, 2, 3)), np.zeros((K, T, 6)), offset)
    T0 = se3.make_pose(np.eye(3), [0.5, 0.0, 0.3])
    box = (np.array([0.2, -0.4, 0.03]), np.array([0.55, 0.4, 0.6]))
    actions = np.zeros((1, 3, 6))
    cfg = CostConfig(0.45, 0.05, 0.0, 0.0)
    costs, _, _ = eq3.rollout_cost(Drifting(), None, T0, actions, np.zeros((3, 2, 3)), cfg, box)
    assert costs[0] == np.inf  # step 2's target: 0.5 + 0.03 + 0.03 > 0.55
    costs, _, _ = eq3.rollout_cost(Drifting(), None, T0, actions[:, :2], np.zeros((2, 2, 3)), cfg,
                                   box)
    assert np.isfinite(costs[0])  # two steps: the last target sent is at 0.53


def test_a_sequence_with_a_step_longer_than_the_bridge_allows_costs_infinity():
    class Still:
        def rollout(self, state, actions):
            from ecs_runtime.model.base import Rollout
            K, T = actions.shape[:2]
            return Rollout(np.ones((K, T)), np.zeros((K, T, 2, 3)), np.zeros((K, T, 6)), np.zeros((K, T, 6)))
    T0 = se3.make_pose(np.eye(3), [0.5, 0.0, 0.3])
    actions = np.zeros((3, 2, 6))
    actions[1, 1, :3] = [0.02, 0.0, 0.0]  # within 0.025 m
    actions[2, 1, :3] = [0.02, 0.02, 0.0]  # 0.028 m: over
    costs, _, _ = eq3.rollout_cost(Still(), None, T0, actions, np.zeros((2, 2, 3)), CostConfig(0.45, 0.05, 0.0, 0.0),
                                   max_step_m=0.025)
    assert np.isfinite(costs[:2]).all() and costs[2] == np.inf


def test_tracking_cost_known_numbers():
    goals = np.array([[[0.0, -0.04, 0], [0.0, 0.04, 0]], [[0.01, -0.04, 0], [0.01, 0.04, 0]]])
    lines = goals[None] + np.array([0.0, 0.0, 0.003])  # 3 mm above both goals
    cfg = CostConfig(psi=0.45, phi=0.05, length_weight=0.0, force_weight_m_per_n=0.0)
    prob = np.array([[0.9, 0.35]])
    # 3 mm + 3 mm of distance, and 0.05 * (0.45 - 0.35) for the second step's low contact probability.
    assert eq3.tracking_cost(lines, prob, goals, cfg)[0] == pytest.approx(0.006 + 0.005)
    flipped = lines[:, :, ::-1]  # endpoint order does not matter
    assert eq3.tracking_cost(flipped, prob, goals, cfg)[0] == pytest.approx(0.011)


def test_length_term_known_numbers():
    goals = np.array([[[0.0, -0.04, 0], [0.0, 0.02, 0]]])  # a 6 cm goal
    line = np.array([[[[0.0, -0.04, 0], [0.0, 0.04, 0]]]])  # the full 8 cm edge: endpoints 0 and 2 cm off
    prob = np.array([[1.0]])
    assert eq3.tracking_cost(line, prob, goals, CostConfig(0.45, 0.05, 0.0, 0.0))[0] == pytest.approx(0.01)
    assert eq3.tracking_cost(line, prob, goals, CostConfig(0.45, 0.05, 0.5, 0.0))[0] == pytest.approx(0.01 + 0.5 * 0.02)


def test_normal_force_is_the_predicted_force_along_base_z():
    """The wrench is predicted in each step's EE frame; the goal's force is along the base's z: a frame rolled 90
    degrees about x turns the EE's y into base z."""
    R = np.repeat(np.repeat(np.eye(3)[None, :, :, None], 2, axis=0), 1, axis=3)  # (T=2, 3, 3, K=1)
    R[1, :, :, 0] = se3.rotvec_to_matrix([np.pi / 2, 0.0, 0.0])
    wrench = np.zeros((1, 2, 6))
    wrench[0, 0, :3] = [0.5, 0.2, 3.0]  # step 0: EE = base
    wrench[0, 1, :3] = [0.0, 2.0, 0.1]  # step 1: EE y is base z
    np.testing.assert_allclose(eq3.normal_force(R, wrench), [[3.0, 2.0]], atol=1e-12)


def test_force_cost_known_numbers():
    cfg = CostConfig(0.45, 0.05, 0.0, force_weight_m_per_n=0.002)
    forces = np.array([[3.0, 2.0, 2.5], [2.5, 2.5, 2.5]])
    np.testing.assert_allclose(eq3.force_cost(forces, 2.5, cfg), [0.002 * 1.0, 0.0])


def test_a_goals_force_is_scored_on_the_rollouts_wrench_and_a_missing_wrench_costs_infinity():
    class Pressing:  # predicts the same line at every step, and a normal force that rises with the pressing action
        wrench_head = True

        def rollout(self, state, actions):
            from ecs_runtime.model.base import Rollout
            K, T = actions.shape[:2]
            wrench = np.zeros((K, T, 6))
            wrench[..., 2] = 2.0 - 500.0 * actions[..., 2] if self.wrench_head else np.nan
            return Rollout(np.ones((K, T)), np.zeros((K, T, 2, 3)), wrench, np.zeros((K, T, 6)))
    T0 = se3.make_pose(np.eye(3), [0.5, 0.0, 0.3])
    actions = np.zeros((2, 1, 6))
    actions[1, 0, 2] = -0.002  # presses 2 mm: 3 N predicted
    cfg = CostConfig(0.45, 0.05, 0.0, force_weight_m_per_n=0.01)
    goals = np.zeros((1, 2, 3))
    without, _, _ = eq3.rollout_cost(Pressing(), None, T0, actions, goals, cfg)  # the paper's goals: no force term
    with_force, _, _ = eq3.rollout_cost(Pressing(), None, T0, actions, goals, cfg, goal_force_n=3.0)
    assert with_force - without == pytest.approx([0.01 * 1.0, 0.0])
    blind = Pressing()
    blind.wrench_head = False
    costs, _, _ = eq3.rollout_cost(blind, None, T0, actions, goals, cfg, goal_force_n=3.0)
    assert np.all(costs == np.inf)


def test_correlated_noise_keeps_its_std_and_correlates_steps():
    cfg = MppiConfig(**{**TOY.__dict__, "num_samples": 20000, "iterations": 1, "noise_correlation": 0.8})
    seen = []
    Mppi(cfg).plan(lambda A: seen.append(A.copy()) or np.zeros(len(A)))
    noise = seen[0][1:, :, 0] / 0.02  # sample 0 is the mean itself
    np.testing.assert_allclose(noise.std(axis=0), 1.0, atol=0.03)
    assert np.corrcoef(noise[:, 0], noise[:, 1])[0, 1] == pytest.approx(0.8, abs=0.02)
    assert np.corrcoef(noise[:, 0], noise[:, 2])[0, 1] == pytest.approx(0.64, abs=0.02)
    white = []
    Mppi(MppiConfig(**{**cfg.__dict__, "noise_correlation": 0.0})).plan(lambda A: white.append(A.copy()) or
                                                                         np.zeros(len(A)))
    assert abs(np.corrcoef(white[0][1:, 0, 0], white[0][1:, 1, 0])[0, 1]) < 0.03


def test_goal_window_repeats_the_last_goal():
    goals = np.arange(3)[:, None, None] * np.ones((3, 2, 3))
    assert eq3.goal_window(goals, 1, 4)[:, 0, 0].tolist() == [1, 2, 2, 2]


def test_goal_advance():
    goals = np.array([[[x, -0.04, 0], [x, 0.04, 0]] for x in (0.50, 0.51, 0.52, 0.53)])
    at = lambda x: np.array([[x, -0.04, 0], [x, 0.04, 0]])
    assert eq3.advance_goal(at(0.500), goals, 1, 0.005) == 1  # 1 cm short of g_1: keep tracking it
    assert eq3.advance_goal(at(0.507), goals, 1, 0.005) == 2  # within epsilon
    assert eq3.advance_goal(at(0.523), goals, 1, 0.005) == 3  # carried past g_1 and g_2: on to g_3
    assert eq3.advance_goal(at(0.531), goals, 3, 0.005) == 4  # the last one reached: done


def test_wrench_compensation_divides_the_change_by_the_stiffness():
    corr = eq3.wrench_compensation(np.zeros(6), [0, 0, 6.0, 0, 0.3, 0], [600, 600, 600, 30, 30, 30])
    np.testing.assert_allclose(corr, [0, 0, -0.01, 0, -0.01, 0])


def test_iou_of_known_areas():
    # Lines sweeping a 10 cm x 8 cm rectangle; the realized one is shifted 2 cm along x.
    goal = np.array([[[x, -0.04, 0], [x, 0.04, 0]] for x in (0.5, 0.55, 0.6)])
    area = swept_area(goal)
    assert area.area == pytest.approx(0.1 * 0.08)
    assert iou(area, swept_area(goal + [0.02, 0, 0])) == pytest.approx(0.08 / 0.12)
    # A pair counts only when both of its lines are in contact.
    assert swept_area(goal, np.array([True, True, False])).area == pytest.approx(0.05 * 0.08)
    assert iou(area, box(0, 0, 0.01, 0.01)) == 0.0


LIMITS = GoalLimits((0.35, -0.3, -0.01), (0.8, 0.3, 0.01), 0.0, 0.005, 0.005, 20.0)


def write_goal(tmp_path, **changes):
    data = {"name": "g", "frame": "world", "epsilon_m": 0.01,
            "lines": [[[0.55, -0.04, 0.0], [0.55, 0.04, 0.0]], [[0.56, -0.04, 0.0], [0.56, 0.04, 0.0]]]}
    data.update(changes)
    path = tmp_path / "goal.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("changes, message", [
    ({"lines": []}, "lines must be a non-empty list"),
    ({"lines": [[[0.55, -0.04, 0.0], [0.55, float("nan"), 0.0]]]}, "line 0: not finite"),
    ({"lines": [[[0.55, 0.0, 0.0], [0.55, 0.0, 0.0]]]}, "line 0: length 0.0 mm"),
    ({"lines": [[[1.5, 0.0, 0.0], [1.5, 0.08, 0.0]]]}, "outside the workspace"),
    ({"lines": [[[0.55, 0.0, 0.05], [0.55, 0.08, 0.05]]]}, "off the table plane"),
    ({"lines": [[0.55, 0.0, 0.0]]}, "two 3-D endpoints"),
    ({"lines": [[["a", 0.0, 0.0], [0.55, 0.08, 0.0]]]}, "must be numbers"),
    ({"frame": "camera"}, "frame must be"),
    ({"epsilon_m": -1}, "epsilon_m must be a number > 0"),
    ({"scene": "kitchen"}, "scene 'kitchen'"),
    ({"speed": 3}, "unknown key 'speed'"),
    ({"normal_force_n": 0}, "normal_force_n must be a number > 0"),
    ({"normal_force_n": "3"}, "normal_force_n must be a number > 0"),
    ({"normal_force_n": float("inf")}, "normal_force_n must be a number > 0"),
    ({"normal_force_n": True}, "normal_force_n must be a number > 0"),
    ({"normal_force_n": 25.0}, "normal_force_n 25.0 N is not below the bridge's max_force_n 20.0 N"),
])
def test_malformed_goals_are_named(tmp_path, changes, message):
    with pytest.raises(GoalError, match=message):
        load_goal(write_goal(tmp_path, **changes), LIMITS)


def test_a_goals_normal_force_is_read_and_the_papers_goals_have_none(tmp_path):
    assert load_goal(write_goal(tmp_path, normal_force_n=3), LIMITS).normal_force_n == 3.0
    assert load_goal(write_goal(tmp_path), LIMITS).normal_force_n is None


def test_goal_file_that_is_not_json(tmp_path):
    (tmp_path / "g.json").write_text("{lines: oops")
    with pytest.raises(GoalError, match="not valid JSON"):
        load_goal(tmp_path / "g.json", LIMITS)


def test_every_shipped_goal_is_valid(repo):
    from ecs_runtime.config import EcsConfig, load_config
    limits = GoalLimits.of(load_config(EcsConfig))
    names = {load_goal(p, limits).name for p in (repo / "goals").glob("*.json")}
    assert names == {"straight", "v_shape", "tilt", "tilt_back", "scrape_target", "scrape_obstacles"}


def test_explore_widens_the_search_from_a_cold_start_and_keeps_the_control_cost():
    mppi = Mppi(TOY)
    mppi.mean[:] = 0.05
    before = mppi.control_cost(np.full((1, 5, 6), 0.04))
    mppi.explore(1.5)
    np.testing.assert_array_equal(mppi.mean, 0.0)  # the warm start it was stuck near is dropped
    np.testing.assert_allclose(mppi.sigma, 0.03)
    np.testing.assert_allclose(mppi.control_cost(np.full((1, 5, 6), 0.04)), before)
    seen = []
    mppi.plan(lambda A: seen.append(A.copy()) or np.zeros(len(A)))
    assert seen[0][1:].std() == pytest.approx(0.03, rel=0.02)  # within the +-0.1 bound: barely clipped
    mppi.mean[:] = 0.01
    mppi.explore(1.5)  # still stalled: the search it has started is kept
    np.testing.assert_array_equal(mppi.mean, 0.01)
    mppi.explore(1.0)
    np.testing.assert_allclose(mppi.sigma, 0.02)


def test_explore_at_another_temperature_weighs_the_samples_at_it_until_told_otherwise():
    # One iteration from the same samples: the update is the softmax(-cost / lambda)-weighted mean of them.
    one = MppiConfig(**{**TOY.__dict__, "iterations": 1})
    cost = toy_cost(np.zeros(6), np.full(6, 0.05))
    seen, plans = [], {}
    for lam in (0.0, 1e-6, 0.5):
        mppi = Mppi(one)
        mppi.explore(1.0, lam)
        plans[lam] = mppi.plan(lambda A: seen.append(A.copy()) or cost(A)).sequence
    samples, costs = seen[0], cost(seen[0])
    np.testing.assert_array_equal(seen[1], samples)  # the same seed: the same samples each time
    np.testing.assert_allclose(plans[1e-6], samples[np.argmin(costs)])  # cold: the best sample alone
    np.testing.assert_allclose(plans[0.5], samples.mean(axis=0), atol=2e-3)  # hot: nearly their plain mean
    w = np.exp(-(costs - costs.min()) / TOY.temperature)
    np.testing.assert_allclose(plans[0.0], np.einsum("k,ktd->td", w / w.sum(), samples))  # 0: the configured
    mppi = Mppi(one)
    mppi.explore(1.0, 1e-6)
    mppi.explore(1.0)
    assert mppi.temperature == TOY.temperature


def test_goals_resampled_keep_the_given_lines_and_space_the_rest_evenly():
    lines = np.array([[[0.50, -0.04, 0.0], [0.50, 0.04, 0.0]],
                      [[0.51, 0.04, 0.0], [0.51, -0.04, 0.0]],  # the other way round: matched, not crossed
                      [[0.512, -0.04, 0.0], [0.512, 0.04, 0.0]]])
    dense, source = eq3.resample_goals(lines, 0.004)
    # 10 mm in 3 steps of 3.3 mm, then 2 mm in one
    assert len(dense) == 5 and source.tolist() == [0, 1, 1, 1, 2]
    np.testing.assert_allclose(dense[[0, 3, 4]], lines)
    np.testing.assert_allclose(dense[1], [[0.50 + 0.01 / 3, -0.04, 0.0], [0.50 + 0.01 / 3, 0.04, 0.0]])
    steps = [line_distance(a, b) for a, b in zip(dense[:-1], dense[1:])]
    assert max(steps) <= 0.004 + 1e-12
    np.testing.assert_allclose(np.linalg.norm(dense[:, 1] - dense[:, 0], axis=1), 0.08)  # no line shrinks
