"""Trained network -> the ONNX graphs and metadata file the runtime loads (ecs_runtime.model.onnx_model)."""
from __future__ import annotations

import dataclasses
import subprocess
import warnings
from pathlib import Path

import torch

from ecs_runtime.config import EcsConfig, load_config
from ecs_runtime.model import metadata as md
from ecs_train.network import ContactDynamics, EncoderGraph, RolloutGraph
from ecs_train.planner import make_planner

OPSET = 17


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _export(module: torch.nn.Module, args: tuple, path: Path, inputs, outputs, dynamic: dict) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
        torch.onnx.export(module, args, str(path), input_names=list(inputs), output_names=list(outputs),
                          dynamic_axes=dynamic, opset_version=OPSET, dynamo=False)


def export_model(net: ContactDynamics, out_dir: Path, *, variant: str, num_points: int, trained_horizon: int,
                 horizons: tuple[int, ...], normalization: md.Normalization, cloud: dict, manifest_sha256: str,
                 evaluation: dict | None = None, training: dict | None = None) -> md.ModelMetadata:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    net = net.eval()
    z = net.cfg.latent_size
    batch = {0: "batch"}
    uses_wrench = net.wrench_mlp is not None
    inputs = md.ENCODER_INPUTS if uses_wrench else md.VISION_ONLY_ENCODER_INPUTS
    args = (torch.zeros(2, num_points, 3), torch.zeros(2, 24)) if uses_wrench else (torch.zeros(2, num_points, 3),)
    _export(EncoderGraph(net), args, out_dir / "encoder.onnx", inputs, md.ENCODER_OUTPUTS,
            {name: batch for name in inputs + md.ENCODER_OUTPUTS})
    shapes = {"cloud": [-1, num_points, 3], "wrench_history": [-1, 24]}
    encoder = md.GraphSpec("encoder.onnx", {name: shapes[name] for name in inputs},
                           dict(zip(md.ENCODER_OUTPUTS, ([-1, z], [-1], [-1, 6], [-1, 6]))))
    rollouts = {}
    for T in horizons:
        name = f"rollout_T{T}.onnx"
        _export(RolloutGraph(net), (torch.zeros(2, z), torch.zeros(2, T, 6)), out_dir / name,
                md.ROLLOUT_INPUTS, md.ROLLOUT_OUTPUTS, {n: batch for n in md.ROLLOUT_INPUTS + md.ROLLOUT_OUTPUTS})
        rollouts[T] = md.GraphSpec(name, {"z0": [-1, z], "actions": [-1, T, 6]},
                                   dict(zip(md.ROLLOUT_OUTPUTS, ([-1, T], [-1, T, 6], [-1, T, 6], [-1, T, 6]))))
    meta = md.ModelMetadata(variant=variant, latent_size=z, num_points=num_points, trained_horizon=trained_horizon,
                            predicts_offset=net.offset_head is not None, encoder=encoder, rollouts=rollouts,
                            normalization=normalization, cloud=cloud, dataset_manifest_sha256=manifest_sha256,
                            git_commit=git_commit(), evaluation=evaluation or {}, training=training or {})
    meta.write(out_dir / "metadata.json")
    # Planner graphs in fp32 (exact); tools/make_planner.py checks reduced precisions on states the robot recorded.
    planner = make_planner(out_dir, load_config(EcsConfig), precision="fp32", repeats=3, log=lambda _: None)
    return dataclasses.replace(meta, planner=planner)
