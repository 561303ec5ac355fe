#!/usr/bin/env python3
"""Builds the training data set from collected logs: one shard per trajectory, and a manifest.

    .venv/bin/python tools/build_dataset.py [--config FILE] [--set dataset.workers=2 ...]

Clouds are moved to the EE frame with the camera calibration (calibration.camera_file), cropped and resampled
(dataset.cloud); labels come from the scanner cloud (ecs_runtime/perception/labeler.py). Split 80/10/10 by
trajectory for the training spatulas; the held-out spatula goes to its own split, "unseen". A log that cannot be
used (truncated, foreign channel, never touches the table...) is skipped with its reason in the manifest.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ecs_runtime.calibration.files import load_camera  # noqa: E402
from ecs_runtime.config import EcsConfig, add_config_args, config_from_args  # noqa: E402
from ecs_train import builder  # noqa: E402


def _rooted(path: str) -> Path:
    p = Path(path)
    return p if p.is_absolute() else REPO / p


def _one(task):
    log_path, out_path, T_base_camera, cfg, table_z_m = task
    try:
        steps = builder.read_trajectory(Path(log_path))
        arrays = builder.process_trajectory(steps, T_base_camera, cfg, table_z_m)
        digest = builder.write_shard(Path(out_path), arrays)
        return {"log": log_path, "shard": out_path, "sha256": digest, "steps": int(arrays["num_steps"]),
                "contact_steps": int(arrays["contact"].sum())}
    except builder.TrajectoryError as exc:
        return {"log": log_path, "skipped": str(exc)}


def main(argv=None) -> int:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(parser)
    args = parser.parse_args(argv)
    config = config_from_args(args, EcsConfig, "build_dataset")
    cfg = config.dataset
    camera_file = Path(config.calibration.camera_file)
    T_base_camera = load_camera(camera_file)
    raw, out = _rooted(cfg.raw_dir), _rooted(cfg.out_dir)
    tasks = []
    for log in sorted(raw.glob("*/traj_*.lcmlog")):
        spatula = log.parent.name
        split = "unseen" if spatula == config.collect.heldout_spatula else builder.split_of(log.stem, cfg.split)
        tasks.append((str(log), str(out / split / f"{spatula}_{log.stem}.npz"), T_base_camera, cfg,
                      config.cell.table_height_m))
    print(f"build_dataset: {len(tasks)} logs from {raw}", flush=True)
    t0, results = time.monotonic(), []
    bar = tqdm(total=len(tasks), unit="log", desc="build_dataset", disable=None, dynamic_ncols=True)
    with bar, mp.get_context("spawn").Pool(cfg.workers) as pool:
        for k, result in enumerate(pool.imap_unordered(_one, tasks), 1):
            results.append(result)
            bar.update()
            if bar.disable and (k % 20 == 0 or k == len(tasks)):
                print(f"build_dataset: {k}/{len(tasks)} logs, {time.monotonic() - t0:.0f} s", flush=True)
    shards = sorted((r for r in results if "shard" in r), key=lambda r: r["shard"])
    skipped = sorted((r for r in results if "skipped" in r), key=lambda r: r["log"])
    counts = {}
    for r in shards:
        split = Path(r["shard"]).parent.name
        c = counts.setdefault(split, {"trajectories": 0, "steps": 0, "examples": 0, "contact_steps": 0})
        c["trajectories"] += 1
        c["steps"] += r["steps"]
        c["contact_steps"] += r["contact_steps"]
        c["examples"] += builder.examples_in(r["steps"], cfg.horizon)
    manifest = {
        "counts": counts,
        "horizon": cfg.horizon,
        "cloud": {"box_min_m": cfg.cloud.box_min_m, "box_max_m": cfg.cloud.box_max_m, "voxel_m": cfg.cloud.voxel_m,
                  "num_points": cfg.cloud.num_points, "sampling": "voxel, then farthest point"},
        "camera_calibration": str(camera_file),
        "shards": [{"path": str(Path(r["shard"]).relative_to(out)), "sha256": r["sha256"], "steps": r["steps"],
                    "source": str(Path(r["log"]).relative_to(raw))} for r in shards],
        "skipped": [{"source": str(Path(r["log"]).relative_to(raw)), "reason": r["skipped"]} for r in skipped],
        "split": cfg.split,
    }
    digest = builder.write_manifest(out / "manifest.json", manifest)
    print(json.dumps(counts, indent=1))
    print(f"build_dataset: {len(shards)} shards, {len(skipped)} skipped, manifest {digest[:12]} "
          f"in {time.monotonic() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
