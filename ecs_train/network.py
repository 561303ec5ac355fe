"""The contact-feature dynamics model of the paper's appendix: encoder e, dynamics f, decoder d.

Everything here works in normalised units (ecs_train.data.Normalizer); the exported graphs do too, and the runtime
applies the normalisation recorded in the metadata.
"""
from __future__ import annotations

import dataclasses

import torch
from torch import nn

from ecs_train.config import NetworkConfig

WRENCH_INPUT = 24  # 4 most recent wrenches x 6
ACTION = 6
LINE = 6
WRENCH = 6


def mlp(sizes: list[int], final_relu: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or final_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class PointNet(nn.Module):
    """Shared per-point MLP, max pool, MLP head (Qi et al. 2017, without the T-nets: clouds arrive in the EE frame)."""

    def __init__(self, point_sizes: list[int], head_sizes: list[int]):
        super().__init__()
        self.point_mlp = mlp([3] + point_sizes, final_relu=True)
        self.head = mlp([point_sizes[-1]] + head_sizes)

    def forward(self, points: torch.Tensor) -> torch.Tensor:  # (B, P, 3) -> (B, out)
        return self.head(self.point_mlp(points).amax(dim=1))


@dataclasses.dataclass
class Features:
    logit: torch.Tensor  # (..., )
    line: torch.Tensor  # (..., 6)
    wrench: torch.Tensor  # (..., 6)


class ContactDynamics(nn.Module):
    def __init__(self, cfg: NetworkConfig):
        super().__init__()
        self.cfg = cfg
        z = cfg.latent_size
        if cfg.use_wrench:
            half = z // 2
            self.pointnet = PointNet(list(cfg.pointnet_point_sizes), list(cfg.pointnet_head_sizes) + [half])
            self.wrench_mlp = mlp([WRENCH_INPUT] + list(cfg.wrench_hidden_sizes) + [z - half])
        else:
            self.pointnet = PointNet(list(cfg.pointnet_point_sizes), list(cfg.pointnet_head_sizes) + [z])
            self.wrench_mlp = None
        self.action_mlp = mlp([ACTION, cfg.action_embedding_size], final_relu=True)
        q = z + cfg.action_embedding_size
        self.next_latent = mlp([q] + list(cfg.dynamics_hidden_sizes) + [z])
        self.offset_head = mlp([q] + list(cfg.offset_hidden_sizes) + [ACTION]) if cfg.predict_offset else None
        self.binary_head = mlp([z] + list(cfg.binary_hidden_sizes) + [1])
        self.line_head = mlp([z] + list(cfg.line_hidden_sizes) + [LINE])
        self.wrench_head = mlp([z] + list(cfg.wrench_head_hidden_sizes) + [WRENCH])

    def encode(self, cloud: torch.Tensor, wrench: torch.Tensor) -> torch.Tensor:
        """(B, P, 3), (B, 24) -> z (B, latent)."""
        visual = self.pointnet(cloud)
        if self.wrench_mlp is None:
            return visual
        return torch.cat([visual, self.wrench_mlp(wrench)], dim=-1)

    def step(self, z: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """z_t, a_t -> z_{t+1}, delta a_{t+1} (zeros for the No Offset variant)."""
        q = torch.cat([z, self.action_mlp(action)], dim=-1)
        offset = self.offset_head(q) if self.offset_head is not None else torch.zeros_like(action)
        step = self.next_latent(q)
        return (z + step if self.cfg.residual_dynamics else step), offset

    def decode(self, z: torch.Tensor) -> Features:
        return Features(self.binary_head(z)[..., 0], self.line_head(z), self.wrench_head(z))

    def rollout(self, z0: torch.Tensor, actions: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """z0 (B, latent), actions (B, T, 6) -> latents z_1..z_T and offsets delta a_1..delta a_T."""
        latents, offsets = [], []
        z = z0
        for t in range(actions.shape[1]):
            z, offset = self.step(z, actions[:, t])
            latents.append(z)
            offsets.append(offset)
        return latents, offsets


class EncoderGraph(nn.Module):
    """Exported: cloud, wrench -> z0 and the decoded features at t = 0."""

    def __init__(self, net: ContactDynamics):
        super().__init__()
        self.net = net

    def forward(self, cloud, wrench=None):
        z = self.net.encode(cloud, wrench)
        f = self.net.decode(z)
        return z, torch.sigmoid(f.logit), f.line, f.wrench


class RolloutGraph(nn.Module):
    """Exported: z0 (B, latent), actions (B, T, 6) -> per step t = 1..T the contact probability (B, T),
    line (B, T, 6), wrench (B, T, 6) and action offset (B, T, 6). One session.run scores a whole MPPI batch."""

    def __init__(self, net: ContactDynamics):
        super().__init__()
        self.net = net

    def forward(self, z0, actions):
        latents, offsets = self.net.rollout(z0, actions)
        z = torch.stack(latents, dim=1)
        f = self.net.decode(z)
        return torch.sigmoid(f.logit), f.line, f.wrench, torch.stack(offsets, dim=1)
