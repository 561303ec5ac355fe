#!/usr/bin/env python3
"""Planning time per action for K in {256, 1024, 4096} and T in {3, 5}, with the breakdown: encode (ONNX encoder,
once per action), rollout (one batched run of the planner graph, or the rollout graph without one, per MPPI
iteration), SE(3) propagation + Eq. 3 cost + the workspace box (as the runtime scores samples), and the MPPI update
(sampling, weights, mean). Medians over repeats, shipped model, onnxruntime threads as configured.

  .venv/bin/python tools/bench/planning_bench.py [--repeats 15]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import numpy as np  # noqa: E402

from bench.report import median_ms  # noqa: E402
from ecs_runtime.config import EcsConfig, MppiConfig, load_config  # noqa: E402
from ecs_runtime.model.base import ModelInput  # noqa: E402
from ecs_runtime.model.onnx_model import OnnxContactModel  # noqa: E402
from ecs_runtime.planning import cost as eq3  # noqa: E402
from ecs_runtime.planning.mppi import Mppi  # noqa: E402


def sample_input(cfg: EcsConfig) -> ModelInput:
    shards = sorted((ROOT / "data/dataset/test").glob("*.npz"))
    if shards:
        with np.load(shards[0]) as d:
            return ModelInput(d["cloud"][10].astype(float), d["wrench"][10], d["T_world_ee"][10])
    rng = np.random.default_rng(0)
    return ModelInput(rng.normal(0, 0.1, (cfg.dataset.cloud.num_points, 3)), rng.normal(0, 1, (4, 6)), np.eye(4))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--threads", type=int, default=None, help="onnxruntime threads (default: the config's)")
    args = parser.parse_args(argv)
    cfg = load_config(EcsConfig)
    rc = cfg.runtime
    threads = rc.model.threads if args.threads is None else args.threads
    obs = sample_input(cfg)
    goals = np.array([[[0.55 + 0.01 * i, -0.04, 0.0], [0.55 + 0.01 * i, 0.04, 0.0]] for i in range(8)])
    print(f"# planning time (ms, median of {args.repeats}); onnxruntime threads {threads}; "
          f"MPPI iterations per action {rc.mppi.iterations}")
    print(f"{'K':>5} {'T':>2} {'encode':>8} {'rollout':>8} {'se3+cost':>9} {'update':>8} {'per iter':>9} "
          f"{'per action':>11}")
    rows = []
    for T in (3, 5):
        model = OnnxContactModel(ROOT / "ecs_runtime/models/full", T, cfg.dataset.cloud.num_points, threads=threads)
        encode = median_ms(lambda: model.encode(obs), args.repeats)
        state = model.encode(obs)
        window = eq3.goal_window(goals, 1, T)
        for K in (256, 1024, 4096):
            mcfg = MppiConfig(**{**rc.mppi.__dict__, "num_samples": K, "horizon": T})
            rng = np.random.default_rng(0)
            sigma, bound = np.asarray(mcfg.noise_sigma), np.asarray(mcfg.action_max)
            mean = np.zeros((T, 6))
            actions = np.clip(mean + rng.normal(size=(K, T, 6)) * sigma, -bound, bound)
            roll = model.plan_rollout(state, actions)
            rollout = median_ms(lambda: model.plan_rollout(state, actions), args.repeats)

            class Replayed:  # the rollout already computed: what is left is the runtime's SE(3) + Eq. 3 + box
                def plan_rollout(self, _state, _actions):
                    return roll
            workspace = eq3.planner_workspace(cfg.bridge.guard)

            def se3_cost():
                return eq3.rollout_cost(Replayed(), state, obs.T_world_ee, actions, window, rc.cost, workspace,
                                        full=False)[0]
            costs = se3_cost()
            se3_ms = median_ms(se3_cost, args.repeats)

            # The update is Mppi.plan itself (sampling, bounds, control cost, weights, mean) for one iteration,
            # with the cost function replaced by the costs already computed.
            one_iteration = Mppi(MppiConfig(**{**mcfg.__dict__, "iterations": 1}))
            update_ms = median_ms(lambda: one_iteration.plan(lambda _samples: costs), args.repeats)
            per_iter = rollout + se3_ms + update_ms
            per_action = encode + rc.mppi.iterations * per_iter
            rows.append((K, T, per_iter))
            print(f"{K:>5} {T:>2} {encode:>8.2f} {rollout:>8.2f} {se3_ms:>9.2f} {update_ms:>8.2f} {per_iter:>9.2f} "
                  f"{per_action:>11.2f}")
    ref = next(p for K, T, p in rows if K == 1024 and T == 5)
    print(f"one MPPI iteration at K=1024, T=5: {ref:.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
