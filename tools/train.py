#!/usr/bin/env python3
"""Trains one model variant from scratch (or resumes it) and exports it for the runtime.

  .venv/bin/python tools/train.py --variant full            # -> data/training/full/{checkpoint.pt,model/}
  .venv/bin/python tools/train.py --variant full --ship     # and copy the exported model to ecs_runtime/models/full/
Variants: full, no_offset, vision_only, full_aug (ecs_train/configs). Needs the `[train]` extra (torch).
"""
from __future__ import annotations

import argparse
import hashlib
import shutil
import sys
import time
from pathlib import Path

from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ecs_runtime.config import ConfigError, load_config  # noqa: E402
from ecs_train.config import TrainConfig, variant_path  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", default="full")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--ship", action="store_true",
                        help="copy the exported model to ecs_runtime/models/<variant>/ (shipped)")
    parser.add_argument("--export-only", action="store_true",
                        help="export the best weights of the checkpoint so far without training further")
    args = parser.parse_args(argv)
    try:
        cfg = load_config(TrainConfig, variant_path(args.variant), args.overrides)
    except ConfigError as exc:
        print(f"train: config error: {exc}", file=sys.stderr)
        return 2

    from ecs_train.augment import OcclusionAugment
    from ecs_train.data import DatasetError, fit_normalization, load_split, read_manifest
    from ecs_train.export import export_model
    from ecs_train.train import Trainer

    dataset_dir = ROOT / cfg.dataset_dir
    try:
        manifest = read_manifest(dataset_dir)
        t0 = time.monotonic()
        train = load_split(dataset_dir, "train", cfg.loss.horizon)
        val = load_split(dataset_dir, "val", cfg.loss.horizon)
    except DatasetError as exc:
        print(f"train: {exc}", file=sys.stderr)
        return 1
    print(f"loaded {train.num_examples} training / {val.num_examples} validation examples "
          f"({train.cloud.nbytes / 1e6:.0f} MB of clouds) in {time.monotonic() - t0:.0f} s", flush=True)
    norm = fit_normalization(train)
    augment = OcclusionAugment.from_config(cfg) if cfg.augment.occlusion_probability > 0 else None
    out = ROOT / cfg.out_dir / cfg.name
    # A bar per epoch on a terminal (batch, loss, ETA); the trainer's lines otherwise (CI logs, nohup)
    bars = {}

    def on_batch(epoch, batch, num_batches, mean):
        bar = bars.get(epoch)
        if bar is None:
            for old in bars.values():
                old.close()
            bar = bars[epoch] = tqdm(total=num_batches, initial=batch - 1, unit="batch", desc=f"epoch {epoch}",
                                     disable=None, dynamic_ncols=True, leave=True)
        bar.update()
        bar.set_postfix_str(f"loss {mean.get('total', float('nan')):.4f}")

    say = lambda s: print(s, flush=True) if not sys.stderr.isatty() else tqdm.write(s)
    trainer = Trainer(cfg, train, val, norm, out, augment=augment, log=say, on_batch=on_batch)
    try:
        net = trainer.best() if args.export_only else trainer.run()
    finally:
        for bar in bars.values():
            bar.close()
    st = trainer.state
    training = {"wall_time_s": round(st.get("wall_time_s", st["train_time_s"]), 1),
                "batch_time_s": round(st["train_time_s"], 1), "epochs": st["epoch"], "best_epoch": st["best_epoch"],
                "best_val_loss": st["best_val"], "train_examples": train.num_examples,
                "val_examples": val.num_examples, "threads": cfg.optim.threads, "config": cfg.name}
    sha = hashlib.sha256((dataset_dir / "manifest.json").read_bytes()).hexdigest()
    export_model(net, out / "model", variant=cfg.name, num_points=train.cloud.shape[1],
                 trained_horizon=cfg.loss.horizon, horizons=cfg.export_horizons, normalization=norm,
                 cloud=manifest["cloud"], manifest_sha256=sha, training=training)
    print(f"exported {out / 'model'}")
    if args.ship:
        dest = ROOT / "ecs_runtime" / "models" / cfg.name
        shutil.rmtree(dest, ignore_errors=True)
        shutil.copytree(out / "model", dest)
        print(f"shipped {dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
