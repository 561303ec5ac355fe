"""The line anchor: a learned model's contact line moved onto the tool's geometry where the approach pressed it."""
import numpy as np
import pytest

from ecs_runtime import se3
from ecs_runtime.config import EcsConfig, load_config
from ecs_runtime.model.base import ModelInput
from ecs_runtime.model.anchor import AnchoredModel, AnchorRefused, line_offset
from ecs_runtime.model.rigid import RigidContactModel
from ecs_runtime.spatula import load_spatula


def test_the_offset_moves_the_learned_midpoint_onto_the_geometry():
    learned = np.array([[0.0, -0.03, 0.20], [0.0, 0.03, 0.20]])
    geometry = np.array([[0.012, 0.04, 0.21], [0.012, -0.04, 0.21]])  # endpoints the other way round, longer
    np.testing.assert_allclose(line_offset(learned, geometry, 0.03), [0.012, 0.0, 0.01], atol=1e-12)


def test_a_disagreement_beyond_the_limit_is_refused_with_the_distance_and_the_key():
    learned = np.array([[0.0, -0.03, 0.20], [0.0, 0.03, 0.20]])
    with pytest.raises(AnchorRefused, match=r"40\.0 mm .*line_anchor_max_m = 0\.03.*--spatula"):
        line_offset(learned, learned + [0.04, 0.0, 0.0], 0.03)
    with pytest.raises(AnchorRefused):
        line_offset(learned, np.full((2, 3), np.nan), 0.03)  # a NaN is no agreement


def test_every_line_the_anchored_model_gives_moves_and_nothing_else():
    config = load_config(EcsConfig, None, [])
    base = RigidContactModel(load_spatula("train_a"), config.cell.flange_to_tool_m, 0.0, 0.004)
    offset = np.array([0.01, -0.002, 0.005])
    model = AnchoredModel(base, offset)
    assert model.name == base.name
    T = se3.make_pose(se3.rotvec_to_matrix([np.pi, 0.0, 0.0]), [0.5, 0.0, 0.25])
    state = model.encode(ModelInput(None, None, T))
    now, now_base = model.current(state), base.current(state)
    np.testing.assert_allclose(now.line_ee, now_base.line_ee + offset)
    np.testing.assert_array_equal(now.probability, now_base.probability)
    actions = np.random.default_rng(0).normal(0.0, 0.003, (5, 3, 6))
    for name in ("rollout", "plan_rollout"):
        got, want = getattr(model, name)(state, actions), getattr(base, name)(state, actions)
        np.testing.assert_allclose(got.line_ee, want.line_ee + offset)
        np.testing.assert_array_equal(got.probability, want.probability)
        np.testing.assert_array_equal(got.offset, want.offset)


def test_given_the_blades_half_width_every_endpoint_is_clipped_across_it_and_only_across_it():
    config = load_config(EcsConfig, None, [])
    base = RigidContactModel(load_spatula("train_a"), config.cell.flange_to_tool_m, 0.0, 0.004)
    offset = np.array([0.002, 0.03, 0.001])  # across: one endpoint 3 cm past the 4 cm half-width, the other inside
    model = AnchoredModel(base, offset, half_width_m=0.04)
    T = se3.make_pose(se3.rotvec_to_matrix([np.pi, 0.0, 0.0]), [0.5, 0.0, 0.25])
    state = model.encode(ModelInput(None, None, T))
    want = base.current(state).line_ee + offset
    got = model.current(state).line_ee
    assert want[:, 1].max() > 0.06
    np.testing.assert_allclose(got[:, [0, 2]], want[:, [0, 2]])
    np.testing.assert_allclose(got[:, 1], np.clip(want[:, 1], -0.04, 0.04))
    roll = model.rollout(state, np.zeros((2, 3, 6)))
    assert np.abs(roll.line_ee[..., 1]).max() == pytest.approx(0.04)
