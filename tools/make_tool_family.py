#!/usr/bin/env python3
"""Writes the generated training tools, ecs_train/family/family_NN.json, from the config's
[collect.family] (committed; rerun only when those ranges change, then recollect their trajectories).

    .venv/bin/python tools/make_tool_family.py [--config FILE] [--set collect.family.count=32 ...]
    .venv/bin/python tools/make_tool_family.py --out DIR --set collect.family.seed=N --set collect.family.count=4

With --out: held-out tools for evaluation (the servoing study's --tools DIR/*.json), drawn from the same ranges
with another seed, named heldout_s<seed>_NN, written to DIR; the training family is left as it is.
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
    parser.add_argument("--out", type=Path, default=None, help="write held-out evaluation tools here instead")
    args = parser.parse_args(argv)
    config = config_from_args(args, EcsConfig, "make_tool_family")
    family = config.collect.family
    heldout = load_spatula(config.collect.heldout_spatula)
    tools = draw_family(family, heldout)
    folder = FAMILY_DIR if args.out is None else args.out
    if args.out is not None:
        if args.out.resolve() == FAMILY_DIR.resolve():
            print("make_tool_family: --out is the training family's folder; leave --out out to rewrite it",
                  file=sys.stderr)
            return 2
        trained = [{k: v for k, v in json.loads(f.read_text()).items() if k != "name"}
                   for f in FAMILY_DIR.glob("*.json")]
        if any({k: v for k, v in tool.items() if k != "name"} in trained for tool in tools):
            print(f"make_tool_family: collect.family.seed = {family.seed} draws tools of the training family "
                  f"({FAMILY_DIR}); give held-out tools another seed", file=sys.stderr)
            return 2
        for tool in tools:
            tool["name"] = tool["name"].replace("family_", f"heldout_s{family.seed}_")
    folder.mkdir(parents=True, exist_ok=True)
    if args.out is None:
        for old in FAMILY_DIR.glob("*.json"):
            old.unlink()
    for tool in tools:
        path = folder / f"{tool['name']}.json"
        path.write_text(json.dumps(tool, indent=2) + "\n")
        load_spatula(path)  # every file written must load
    nearest = min(tools, key=lambda t: shape_distance(t, heldout, family.exclude_scale))
    print(f"make_tool_family: {len(tools)} tools in {folder}; nearest to {heldout.name}: {nearest['name']} "
          f"(distance {shape_distance(nearest, heldout, family.exclude_scale):.2f}, "
          f"minimum {family.exclude_min_distance})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
