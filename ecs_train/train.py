"""Training loop (Eq. 2 of the paper), with checkpoints every few minutes and at every epoch so a stopped run
resumes where it was: `python tools/train.py --variant full`."""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ecs_runtime.model.metadata import Normalization
from ecs_train.config import TrainConfig
from ecs_train.data import Split, windows
from ecs_train.network import ContactDynamics


@dataclasses.dataclass
class Batch:
    cloud: torch.Tensor  # (B, T+1, P, 3) normalised
    wrench: torch.Tensor  # (B, T+1, 24)
    action: torch.Tensor  # (B, T, 6)
    offset: torch.Tensor  # (B, T, 6)
    contact: torch.Tensor  # (B, T+1)
    line: torch.Tensor  # (B, T+1, 6)
    label_wrench: torch.Tensor  # (B, T+1, 6)


def make_batch(split: Split, ids: np.ndarray, horizon: int, norm: Normalization, num_points: int = 0,
               rng: np.random.Generator | None = None, augment=None) -> Batch:
    w = windows(split, ids, horizon)
    cloud = w["cloud"]
    if augment is not None:
        cloud = augment(cloud, w["T_world_ee"], rng)
    if num_points and num_points < cloud.shape[2]:
        pick = np.argsort(rng.random((*cloud.shape[:2], cloud.shape[2])), axis=-1)[..., :num_points]
        cloud = np.take_along_axis(cloud, pick[..., None], axis=2)
    t = lambda x: torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
    return Batch(cloud=t(norm.cloud(cloud)), wrench=t(norm.wrench_history(w["wrench"])),
                 action=t(norm.action(w["action"])),
                 offset=t((w["offset"] - norm.offset_mean) / norm.offset_std),
                 contact=t(w["contact"]),
                 line=t((w["line"].reshape(*w["line"].shape[:2], 6) - norm.line_mean) / norm.line_std),
                 label_wrench=t((w["label_wrench"] - norm.label_wrench_mean) / norm.label_wrench_std))


def loss_terms(net: ContactDynamics, batch: Batch, cfg: TrainConfig) -> dict[str, torch.Tensor]:
    """Eq. 2, summed over t = 0..T (decoder terms) and t = 1..T (dynamics terms), averaged over the batch."""
    B, T1, P, _ = batch.cloud.shape
    z0 = net.encode(batch.cloud[:, 0], batch.wrench[:, 0])
    # The latent targets e(o_t), t >= 1, are held fixed (no gradient): they anchor the predicted latents without
    # letting the encoder chase its own predictions, and they cost a forward pass only.
    with torch.no_grad():
        z_target = net.encode(batch.cloud[:, 1:].reshape(-1, P, 3), batch.wrench[:, 1:].reshape(-1, 24))
        z_target = z_target.view(B, T1 - 1, -1)
    latents, offsets = net.rollout(z0, batch.action)
    f = net.decode(torch.stack([z0] + latents, dim=1))
    lc = cfg.loss
    binary = F.binary_cross_entropy_with_logits(f.logit, batch.contact, reduction="none").mean(0).sum()
    line = (batch.contact * (f.line - batch.line).square().mean(-1)).mean(0).sum()
    wrench = (f.wrench - batch.label_wrench).square().mean(-1).mean(0).sum()
    latent = (torch.stack(latents, 1) - z_target).square().mean(-1).mean(0).sum()
    terms = {"binary": binary, "line": line, "wrench": wrench, "latent": latent}
    total = binary + lc.alpha_line * line + lc.beta_wrench * wrench + lc.gamma_latent * latent
    if net.offset_head is not None:
        terms["offset"] = (torch.stack(offsets, 1) - batch.offset).square().mean(-1).mean(0).sum()
        total = total + lc.rho_offset * terms["offset"]
    terms["total"] = total
    return terms


def validation_loss(net: ContactDynamics, split: Split, cfg: TrainConfig, norm: Normalization,
                    batch_size: int = 256) -> float:
    net.eval()
    total, n = 0.0, 0
    with torch.no_grad():
        for start in range(0, split.num_examples, batch_size):
            ids = np.arange(start, min(start + batch_size, split.num_examples))
            terms = loss_terms(net, make_batch(split, ids, cfg.loss.horizon, norm), cfg)
            total += float(terms["total"]) * len(ids)
            n += len(ids)
    net.train()
    return total / n


class Trainer:
    """Owns the network, the optimiser and the checkpoint file; `run` trains until early stopping or max_epochs."""

    def __init__(self, cfg: TrainConfig, train: Split, val: Split, norm: Normalization, out_dir: Path,
                 augment=None, log=print, on_batch=None):
        """on_batch(epoch, batch, num_batches, mean losses of the epoch so far) after every batch (progress)."""
        self.cfg, self.train, self.val, self.norm, self.augment, self.log = cfg, train, val, norm, augment, log
        self.on_batch = on_batch
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.checkpoint_path = self.out_dir / "checkpoint.pt"
        torch.manual_seed(cfg.optim.seed)
        self.net = ContactDynamics(cfg.network)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.optim.learning_rate)
        self.sched = torch.optim.lr_scheduler.ExponentialLR(self.opt, cfg.optim.lr_decay_per_epoch)
        self.state = {"epoch": 0, "batch": 0, "best_val": float("inf"), "best_epoch": -1, "history": [],
                      "train_time_s": 0.0, "wall_time_s": 0.0, "done": False}
        self.best_weights = None
        if self.checkpoint_path.exists():
            ck = torch.load(self.checkpoint_path, weights_only=False)
            if ck["config"] != dataclasses.asdict(cfg):
                raise SystemExit(f"{self.checkpoint_path}: made with a different config; delete it to start over")
            self.net.load_state_dict(ck["net"])
            self.opt.load_state_dict(ck["opt"])
            self.sched.load_state_dict(ck["sched"])
            self.state = ck["state"]
            self.best_weights = ck["best"]
            log(f"resuming {cfg.name} at epoch {self.state['epoch']} batch {self.state['batch']}")

    def save(self) -> None:
        tmp = self.checkpoint_path.with_suffix(".part")
        torch.save({"config": dataclasses.asdict(self.cfg), "net": self.net.state_dict(), "opt": self.opt.state_dict(),
                    "sched": self.sched.state_dict(), "state": self.state, "best": self.best_weights}, tmp)
        tmp.replace(self.checkpoint_path)

    def epoch_order(self, epoch: int) -> np.ndarray:
        rng = np.random.default_rng([self.cfg.optim.seed, epoch])
        order = rng.permutation(self.train.num_examples)
        limit = self.cfg.optim.max_examples_per_epoch
        return order[:limit] if limit else order

    def best(self) -> ContactDynamics:
        """The best weights so far (a stopped or unfinished run), without training."""
        if self.best_weights is None:
            raise SystemExit(f"{self.checkpoint_path}: no finished epoch yet, nothing to export")
        self.net.load_state_dict(self.best_weights)
        return self.net.eval()

    def run(self) -> ContactDynamics:
        o = self.cfg.optim
        if o.threads:
            torch.set_num_threads(o.threads)
        last_save = time.monotonic()
        while not self.state["done"] and self.state["epoch"] < o.max_epochs:
            epoch = self.state["epoch"]
            order = self.epoch_order(epoch)
            num_batches = (len(order) + o.batch_size - 1) // o.batch_size
            rng = np.random.default_rng([o.seed, epoch, 1])
            sums, count, t_epoch = {}, 0, time.monotonic()
            for b in range(self.state["batch"], num_batches):
                t0 = time.monotonic()
                ids = order[b * o.batch_size:(b + 1) * o.batch_size]
                batch = make_batch(self.train, ids, self.cfg.loss.horizon, self.norm, o.train_points, rng, self.augment)
                terms = loss_terms(self.net, batch, self.cfg)
                self.opt.zero_grad()
                terms["total"].backward()
                self.opt.step()
                for k, v in terms.items():
                    sums[k] = sums.get(k, 0.0) + float(v.detach())
                count += 1
                self.state["batch"] = b + 1
                self.state["train_time_s"] += time.monotonic() - t0
                if self.on_batch is not None:
                    self.on_batch(epoch, b + 1, num_batches, {k: v / count for k, v in sums.items()})
                if b % 50 == 0 or b == num_batches - 1:
                    mean = {k: v / count for k, v in sums.items()}
                    self.log(f"{self.cfg.name} epoch {epoch} batch {b + 1}/{num_batches} "
                             + " ".join(f"{k} {v:.4f}" for k, v in mean.items())
                             + f" ({(time.monotonic() - t_epoch) / count:.2f} s/batch)")
                if time.monotonic() - last_save > o.checkpoint_every_s:
                    self.save()
                    last_save = time.monotonic()
            val = validation_loss(self.net, self.val, self.cfg, self.norm)
            self.state["wall_time_s"] = self.state.get("wall_time_s", 0.0) + time.monotonic() - t_epoch
            self.sched.step()
            improved = val < self.state["best_val"]
            if improved:
                self.state["best_val"], self.state["best_epoch"] = val, epoch
                self.best_weights = {k: v.clone() for k, v in self.net.state_dict().items()}
            self.state["history"].append({"epoch": epoch, "val_loss": val,
                                          "train_loss": sums.get("total", 0.0) / max(count, 1)})
            self.log(f"{self.cfg.name} epoch {epoch} done: val loss {val:.4f}"
                     f"{' (best)' if improved else ''}, train time {self.state['train_time_s'] / 60:.1f} min")
            self.state["epoch"], self.state["batch"] = epoch + 1, 0
            if epoch - self.state["best_epoch"] >= o.patience_epochs:
                self.log(f"{self.cfg.name}: early stop, best epoch {self.state['best_epoch']}")
                self.state["done"] = True
            self.save()
            last_save = time.monotonic()
        self.state["done"] = True
        self.save()
        if self.best_weights is not None:
            self.net.load_state_dict(self.best_weights)
        self.net.eval()
        (self.out_dir / "history.json").write_text(json.dumps(self.state["history"], indent=1))
        return self.net
