"""Generated training tools: ranges, the held-out tool kept out, the committed files match the config."""
import dataclasses
import json

import pytest

from ecs_runtime.config import ConfigError, EcsConfig, load_config
from ecs_runtime.spatula import load_spatula
from ecs_train.tool_family import FAMILY_DIR, ToolFamilyError, draw_family, family_spatulas, shape_distance


@pytest.fixture(scope="module")
def family_cfg():
    return load_config(EcsConfig).collect.family


def test_draws_stay_in_range_and_load(family_cfg, tmp_path):
    tools = draw_family(family_cfg, load_spatula("unseen"))
    assert len(tools) == family_cfg.count
    for tool in tools:
        for key in ("width_m", "length_m", "bend_deg", "handle_length_m", "thickness_m"):
            low, high = getattr(family_cfg, key)
            assert low - 1e-4 <= tool[key] <= high + 1e-4, (tool["name"], key)
        rigidity = tool["youngs_modulus_pa"] * tool["thickness_m"] ** 3
        assert family_cfg.bend_rigidity_n_m[0] * 0.99 <= rigidity <= family_cfg.bend_rigidity_n_m[1] * 1.01
        path = tmp_path / f"{tool['name']}.json"
        path.write_text(json.dumps(tool))
        assert load_spatula(path).handle_mass_kg >= family_cfg.handle_mass_kg[0] - 1e-3


def test_no_draw_is_near_the_heldout_tool(family_cfg):
    unseen = load_spatula("unseen")
    tools = draw_family(family_cfg, unseen)
    assert min(shape_distance(t, unseen, family_cfg.exclude_scale) for t in tools) >= family_cfg.exclude_min_distance
    # The ranges do cover the held-out tool's shape: it is excluded by distance, not by the ranges.
    assert family_cfg.width_m[0] <= unseen.width_m <= family_cfg.width_m[1]
    assert family_cfg.length_m[0] <= unseen.length_m <= family_cfg.length_m[1]


def test_same_config_same_family_and_seed_changes_it(family_cfg):
    unseen = load_spatula("unseen")
    assert draw_family(family_cfg, unseen) == draw_family(family_cfg, unseen)
    assert draw_family(dataclasses.replace(family_cfg, seed=family_cfg.seed + 1), unseen) != \
        draw_family(family_cfg, unseen)


def test_an_impossible_exclusion_is_named(family_cfg):
    cfg = dataclasses.replace(family_cfg, exclude_min_distance=1e6)
    with pytest.raises(ToolFamilyError, match="no draw"):
        draw_family(cfg, load_spatula("unseen"))


def test_committed_family_matches_the_config(family_cfg):
    """tools/make_tool_family.py wrote ecs_train/family/ from this config; a changed range must be
    regenerated (and recollected), not silently disagree with the data."""
    expected = draw_family(family_cfg, load_spatula("unseen"))
    assert [p.stem for p in family_spatulas()] == [t["name"] for t in expected]
    for tool in expected:
        assert json.loads((FAMILY_DIR / f"{tool['name']}.json").read_text()) == tool
        assert load_spatula(FAMILY_DIR / f"{tool['name']}.json").name == tool["name"]


def test_a_reversed_range_is_a_config_error():
    with pytest.raises(ConfigError, match="collect.family.width_m"):
        load_config(EcsConfig, overrides=["collect.family.width_m=[0.1, 0.05]"])


def test_make_tool_family_writes_a_family_that_loads(tmp_path, monkeypatch, family_cfg):
    """The command that writes ecs_train/family/, run into a scratch folder: every tool of the config, each file one
    load_spatula reads (the command once looked each new tool up by name among the shipped spatulas and failed)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("make_tool_family", FAMILY_DIR.parents[1] / "tools" /
                                                  "make_tool_family.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    (tmp_path / "family_99.json").write_text("{}")  # a tool of an earlier family: replaced, not kept
    monkeypatch.setattr(tool, "FAMILY_DIR", tmp_path)
    assert tool.main(["--set", "collect.family.count=3"]) == 0
    expected = draw_family(dataclasses.replace(family_cfg, count=3), load_spatula("unseen"))
    assert sorted(p.stem for p in tmp_path.glob("*.json")) == [t["name"] for t in expected]
    for t in expected:
        assert load_spatula(tmp_path / f"{t['name']}.json").width_m == t["width_m"]


def test_the_family_is_listed_in_draw_order_past_a_hundred_tools(tmp_path, monkeypatch):
    """A family of more than 100 tools names family_100 after family_99; sorted by name it came after family_10,
    and the committed family no longer matched the config's draws."""
    import ecs_train.tool_family as tool_family
    for k in (0, 9, 10, 99, 100, 101):
        (tmp_path / f"family_{k:02d}.json").write_text("{}")
    monkeypatch.setattr(tool_family, "FAMILY_DIR", tmp_path)
    assert [p.stem for p in tool_family.family_spatulas()] == \
        ["family_00", "family_09", "family_10", "family_99", "family_100", "family_101"]
