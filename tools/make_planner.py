#!/usr/bin/env python3
"""Builds a model's planner graphs (its rollout graphs less the wrench head), checks each precision against fp32 on
recorded states, and records the choice in the model's metadata.json (ecs_train.planner).

  .venv/bin/python tools/make_planner.py --model ecs_runtime/models/full --inputs runs/*/planner_inputs.npz
  .venv/bin/python tools/make_planner.py --model DIR --precision fp32      # no states needed
Every ecs-runtime run writes planner_inputs.npz into its run folder. Needs the `[train]` extra (onnx).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ecs_runtime.config import ConfigError, EcsConfig, load_config  # noqa: E402
from ecs_runtime.model.metadata import PRECISIONS, ModelMetadataError  # noqa: E402
from ecs_train.planner import Limits, PlannerCheckError, make_planner  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True, help="exported model folder (metadata.json)")
    parser.add_argument("--inputs", type=Path, nargs="*", default=[], help="planner_inputs.npz of recorded runs")
    parser.add_argument("--precision", default="auto", choices=("auto",) + PRECISIONS)
    parser.add_argument("--max-states", type=int, default=24, help="states used, spread over the recorded runs")
    parser.add_argument("--max-first-action-mm", type=float, default=Limits.first_action_mm)
    parser.add_argument("--max-first-action-mrad", type=float, default=Limits.first_action_mrad)
    parser.add_argument("--repeats", type=int, default=15, help="timed runs of each candidate (interleaved)")
    parser.add_argument("--config", type=Path, default=None, help="the runtime's config (K, T, threads, costs)")
    args = parser.parse_args(argv)
    try:
        config = load_config(EcsConfig, args.config)
        planner = make_planner(args.model, config, args.inputs, precision=args.precision,
                               limits=Limits(args.max_first_action_mm, args.max_first_action_mrad),
                               max_states=args.max_states, repeats=args.repeats)
    except (ConfigError, ModelMetadataError, PlannerCheckError) as exc:
        print(f"make_planner: {exc}", file=sys.stderr)
        return 2
    print(f"make_planner: {args.model}: planner graphs {planner.precision} "
          f"({', '.join(g.file for g in planner.graphs.values())}), checked on {planner.check['states']} states")
    return 0


if __name__ == "__main__":
    sys.exit(main())
