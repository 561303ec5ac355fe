"""Training config: frozen dataclasses read from TOML by the runtime's loader (unknown keys are errors).
Variants (Full, No Offset, Vision-Only, Full + Aug) are small files in ecs_train/configs that `extends` full.toml."""
from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path

from ecs_runtime.config import ConfigError, ConfigPath, _positive


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    latent_size: int  # z, paper: 128 (64 vision + 64 wrench; Vision-Only: 128 from the PointNet)
    pointnet_point_sizes: tuple[int, ...]  # shared per-point layers before the max pool
    pointnet_head_sizes: tuple[int, ...]  # after the pool, before the 64 (or 128) output
    wrench_hidden_sizes: tuple[int, ...]  # paper: 24 -> 64 -> 64 -> 64
    action_embedding_size: int  # paper: 6 -> 64
    dynamics_hidden_sizes: tuple[int, ...]  # paper: 192 -> 256 -> 128 -> z
    offset_hidden_sizes: tuple[int, ...]  # paper: 192 -> 128 -> 64 -> 6
    binary_hidden_sizes: tuple[int, ...]  # paper: 128 -> 64 -> 1
    line_hidden_sizes: tuple[int, ...]  # paper: 128 -> 128 -> 64 -> 6
    wrench_head_hidden_sizes: tuple[int, ...]  # paper: 128 -> 128 -> 64 -> 6
    use_wrench: bool  # false: Vision-Only
    predict_offset: bool  # false: No Offset
    # z_{t+1} = z_t + f(z_t, a_t) instead of f(z_t, a_t): the tool's shape, constant over a rollout, then stays in
    # the latent unless the dynamics change it (a plain f lost it on an unseen tool: 8 mm at t=0, 15 mm at t=1).
    residual_dynamics: bool = False

    def __post_init__(self):
        _positive("train.network", self, "latent_size", "action_embedding_size")
        if self.use_wrench and self.latent_size % 2:
            raise ConfigError("train.network.latent_size: must be even when the wrench MLP gives half of it")


@dataclasses.dataclass(frozen=True)
class LossConfig:
    horizon: int  # T, paper: 3
    alpha_line: float  # paper: 100
    beta_wrench: float  # paper: 0.1
    gamma_latent: float  # paper: 0.1
    rho_offset: float  # paper: 0.1

    def __post_init__(self):
        _positive("train.loss", self, "horizon")


@dataclasses.dataclass(frozen=True)
class OptimConfig:
    learning_rate: float
    batch_size: int
    max_epochs: int
    patience_epochs: int  # early stopping on the validation loss
    lr_decay_per_epoch: float
    seed: int
    threads: int  # torch intra-op threads; 0 = torch's default
    train_points: int  # points per cloud seen in training (a random subset of P, fresh every batch); 0 = all P
    max_examples_per_epoch: int  # 0 = the whole training split
    checkpoint_every_s: float

    def __post_init__(self):
        _positive("train.optim", self, "learning_rate", "batch_size", "max_epochs", "patience_epochs",
                  "lr_decay_per_epoch", "checkpoint_every_s")


@dataclasses.dataclass(frozen=True)
class AugmentConfig:
    occlusion_probability: float  # per cloud; 0 = off. Full + Aug: the paper's random ellipsoid occlusion
    num_ellipsoids: int
    radius_range_m: tuple[float, float]


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    name: str  # variant: full, no_offset, vision_only, full_aug
    dataset_dir: str  # relative to the repository root, or absolute
    out_dir: str  # checkpoints and the exported model: <out_dir>/<name>/
    camera_file: ConfigPath  # camera calibration, for the occlusion's viewpoint
    export_horizons: tuple[int, ...]  # one rollout graph per horizon the runtime may plan with
    network: NetworkConfig
    loss: LossConfig
    optim: OptimConfig
    augment: AugmentConfig


def config_dir() -> Path:
    return Path(str(resources.files("ecs_train") / "configs"))


def variant_path(name: str) -> Path:
    path = config_dir() / f"{name}.toml"
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in config_dir().glob("*.toml")))
        raise ConfigError(f"no training variant {name!r} (known: {known})")
    return path
