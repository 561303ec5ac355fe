#!/usr/bin/env python3
"""Writes the generated training tools, ecs_train/family/family_NN.json, from the config's
[collect.family] (committed; rerun only when those ranges change, then recollect their trajectories).

    .venv/bin/python tools/make_tool_family.py [--config FILE] [--set collect.family.count=32 ...]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ecs_runtime.config import EcsConfig, add_config_args, config_from_args  # noqa: E402
from ecs_runtime.spatula import load_spatula  # noqa: E402
from ecs_train.tool_family import FAMILY_DIR, draw_family, shape_distance  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(parser)
    config = config_from_args(parser.parse_args(argv), EcsConfig, "make_tool_family")
    family = config.collect.family
    heldout = load_spatula(config.collect.heldout_spatula)
    tools = draw_family(family, heldout)
    FAMILY_DIR.mkdir(parents=True, exist_ok=True)
    for old in FAMILY_DIR.glob("*.json"):
        old.unlink()
    for tool in tools:
        (FAMILY_DIR / f"{tool['name']}.json").write_text(json.dumps(tool, indent=2) + "\n")
        load_spatula(tool["name"])  # every file written must load
    nearest = min(tools, key=lambda t: shape_distance(t, heldout, family.exclude_scale))
    print(f"make_tool_family: {len(tools)} tools in {FAMILY_DIR}; nearest to {heldout.name}: {nearest['name']} "
          f"(distance {shape_distance(nearest, heldout, family.exclude_scale):.2f}, "
          f"minimum {family.exclude_min_distance})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
