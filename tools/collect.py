#!/usr/bin/env python3
"""Collects the training data set on the twin, in parallel worker processes, resumably.

    .venv/bin/python tools/collect.py [--config FILE] [--set collect.workers=2 ...] [--heldout-only] [--ray auto|ADDR]

Collects collect.spatulas, then every generated tool of ecs_train/family/
(collect.family_trajectories_per_spatula each), then the held-out spatula. Writes
data/raw/<spatula>/traj_<seed>.lcmlog (+ .json sidecar). Re-running skips finished trajectories; a killed
run loses at most the trajectories in flight. Prints progress, transitions per second and wall time. With --ray the
trajectories are Ray tasks on a cluster (ecs_twin.scale; the [scale] extra), written here as the local workers write
them.
"""
from __future__ import annotations

import argparse
import contextlib
import multiprocessing as mp
import os
import sys
import zlib
import time
from pathlib import Path

from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ecs_runtime.config import EcsConfig, add_config_args, config_from_args  # noqa: E402
from ecs_train.tool_family import family_spatulas  # noqa: E402
from ecs_twin import scale  # noqa: E402

_config = {}


def _init(config):
    _config["config"] = config


def _run(task):
    from ecs_twin.collection import collect_in_worker

    return collect_in_worker(_config["config"], *task)


def _on_ray(ray, config, todo):
    """(collect_task's result, where it goes) per trajectory, as the cluster finishes them."""
    def run(spatula, source, seed, out):
        return scale.collect_task(config, spatula, source, seed), out

    def lost(item, message):
        return {"spatula": item[0], "seed": item[2], "status": f"failed: lost on Ray ({message})"}, item[3]

    return scale.imap_unordered(ray, run, todo, lost)


def tasks(config: EcsConfig, out_dir: Path, heldout_only: bool):
    c = config.collect
    plan = [] if heldout_only else [(s, s, c.trajectories_per_spatula, 0) for s in c.spatulas]
    if not heldout_only and c.family_trajectories_per_spatula:
        plan += [(p.stem, str(p), c.family_trajectories_per_spatula, 0) for p in family_spatulas()]
    plan.append((c.heldout_spatula, c.heldout_spatula, c.heldout_trajectories, 100_000))
    for spatula, source, count, seed0 in plan:
        folder = out_dir / spatula
        folder.mkdir(parents=True, exist_ok=True)
        for k in range(count):
            seed = seed0 + zlib.crc32(spatula.encode()) % 1000 * 1000 + k  # stable across runs, unlike hash()
            out = folder / f"traj_{seed}.lcmlog"
            if not (out.exists() and out.with_suffix(".json").exists()):
                yield spatula, source, seed, str(out)


def main(argv=None) -> int:
    # One thread per worker: BLAS or OpenMP threads in each of N workers on N cores only fight each other.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(parser)
    parser.add_argument("--heldout-only", action="store_true", help="only the held-out spatula")
    parser.add_argument("--ray", metavar="auto|local|ADDRESS", help="collect on a Ray cluster (the [scale] extra; "
                        "auto: the one `ray start` made on this host, local: a Ray for this job alone); "
                        "collect.workers is then the cluster's CPUs")
    args = parser.parse_args(argv)
    config = config_from_args(args, EcsConfig, "collect")
    out_dir = Path(config.collect.out_dir)
    out_dir = out_dir if out_dir.is_absolute() else REPO / out_dir
    todo = list(tasks(config, out_dir, args.heldout_only))
    try:
        ray = scale.connect(args.ray) if args.ray else None
    except scale.ScaleError as exc:
        print(f"collect: {exc}", file=sys.stderr)
        return 2
    where = scale.describe(ray) if ray else f"with {config.collect.workers} workers"
    print(f"collect: {len(todo)} trajectories to do in {out_dir} {where}", flush=True)
    t0, done, transitions, failed = time.monotonic(), 0, 0, 0
    # A bar on a terminal; a line per trajectory otherwise (CI logs, nohup)
    bar = tqdm(total=len(todo), unit="traj", desc="collect", disable=None, dynamic_ncols=True)
    with bar, contextlib.ExitStack() as stack:
        if ray is not None:
            results = (scale.write_collected(r, out) for r, out in _on_ray(ray, config, todo))
        else:
            pool = stack.enter_context(mp.get_context("spawn").Pool(config.collect.workers, _init, (config,)))
            results = pool.imap_unordered(_run, todo)
        for result in results:
            done += 1
            bar.update()
            if result.get("status") != "complete":
                failed += 1
                bar.write(f"collect: {result['spatula']} seed {result['seed']}: {result['status']}")
                continue
            transitions += result["actions"]
            elapsed = time.monotonic() - t0
            rate = transitions / elapsed
            bar.set_postfix_str(f"{transitions} transitions, {rate:.1f}/s")
            if bar.disable:
                eta = (len(todo) - done) * config.collect.actions_per_trajectory / rate if rate else 0
                print(f"collect: {done}/{len(todo)} trajectories, {transitions} transitions, {rate:.1f}/s, "
                      f"elapsed {elapsed / 60:.1f} min, eta {eta / 60:.1f} min", flush=True)
    elapsed = time.monotonic() - t0
    print(f"collect: finished {done - failed} trajectories ({transitions} transitions) in {elapsed / 60:.1f} min, "
          f"{transitions / max(elapsed, 1e-9):.1f} transitions/s; {failed} failed", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
