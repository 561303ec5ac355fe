"""Data-set shards (ecs_train.builder) -> in-memory arrays and training windows.

An example starting at step k of a trajectory holds o_k .. o_{k+T} (clouds, wrenches, labels) and the actions and
realized offsets of steps k+1 .. k+T. Everything for a split fits in memory (~300 MB for the training split).
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from ecs_runtime.model.metadata import Normalization


class DatasetError(ValueError):
    pass


@dataclasses.dataclass
class Split:
    name: str
    cloud: np.ndarray  # (N, P, 3) float32, EE frame
    wrench: np.ndarray  # (N, 4, 6) float32
    action: np.ndarray  # (N, 6)
    offset: np.ndarray  # (N, 6)
    contact: np.ndarray  # (N,) bool
    line: np.ndarray  # (N, 2, 3) EE frame
    label_wrench: np.ndarray  # (N, 6)
    T_world_ee: np.ndarray  # (N, 4, 4)
    starts: np.ndarray  # (E,) index of step k of every example window
    example_trajectory: np.ndarray  # (E,) index into trajectories
    trajectories: list[str]
    spatulas: list[str]

    @property
    def num_examples(self) -> int:
        return len(self.starts)


def read_manifest(dataset_dir: Path) -> dict:
    path = Path(dataset_dir) / "manifest.json"
    if not path.exists():
        raise DatasetError(f"no data set at {dataset_dir} (manifest.json missing): build it with tools/build_dataset.py")
    return json.loads(path.read_text())


def load_split(dataset_dir: Path, split: str, horizon: int, max_trajectories: int = 0) -> Split:
    dataset_dir = Path(dataset_dir)
    files = sorted((dataset_dir / split).glob("*.npz"))
    if max_trajectories:
        files = files[:max_trajectories]
    if not files:
        raise DatasetError(f"data set {dataset_dir}: split {split!r} has no shards")
    parts = {k: [] for k in ("cloud", "wrench", "action", "offset", "contact", "line", "label_wrench", "T_world_ee")}
    starts, example_trajectory, names, spatulas = [], [], [], []
    offset = 0
    for path in files:
        with np.load(path) as shard:
            n = int(shard["num_steps"])
            for key in parts:
                parts[key].append(shard[key])
        starts.extend(offset + k for k in range(n - horizon))
        example_trajectory.extend([len(names)] * max(n - horizon, 0))
        offset += n
        names.append(path.stem)
        spatulas.append(path.stem.split("_traj_")[0])
    arrays = {k: np.concatenate(v) for k, v in parts.items()}
    arrays["line"] = canonical_order(arrays["line"])
    for key in ("cloud", "wrench"):
        arrays[key] = arrays[key].astype(np.float32)
    return Split(split, **arrays, starts=np.asarray(starts, np.int64),
                 example_trajectory=np.asarray(example_trajectory, np.int64), trajectories=names, spatulas=spatulas)


def canonical_order(lines: np.ndarray) -> np.ndarray:
    """(..., 2, 3) EE-frame lines with the endpoint of lower y (across the blade) first. The labeler's endpoints
    come in no particular order; regressing them as they come would average the two orders into the middle."""
    swap = lines[..., 0, 1] > lines[..., 1, 1]
    return np.where(swap[..., None, None], lines[..., ::-1, :], lines)


def fit_normalization(train: Split) -> Normalization:
    """Statistics of the training split only; lines from in-contact steps, offsets from steps with a previous pose."""
    def stats(x):
        x = np.asarray(x, np.float64).reshape(len(x), -1)
        return x.mean(axis=0), np.maximum(x.std(axis=0), 1e-6)

    points = train.cloud.reshape(-1, 3)[:: 97]
    wrench_mean, wrench_std = stats(train.wrench.reshape(-1, 6))
    action_mean, action_std = stats(train.action[train.starts + 1])
    has_prev = np.zeros(len(train.action), bool)
    has_prev[train.starts + 1] = True
    offset_mean, offset_std = stats(train.offset[has_prev])
    line_mean, line_std = stats(train.line[train.contact].reshape(-1, 6))
    label_mean, label_std = stats(train.label_wrench)
    return Normalization(
        cloud_center_m=points.mean(axis=0), cloud_scale_m=float(points.std()),
        wrench_mean=np.tile(wrench_mean, 4), wrench_std=np.tile(wrench_std, 4),
        action_mean=action_mean, action_std=action_std,
        offset_mean=offset_mean, offset_std=offset_std,
        line_mean=line_mean, line_std=line_std,
        label_wrench_mean=label_mean, label_wrench_std=label_std)


def windows(split: Split, example_ids: np.ndarray, horizon: int) -> dict[str, np.ndarray]:
    """Gathers examples: arrays with a leading (B, T + 1) (observations, labels) or (B, T) (actions, offsets)."""
    steps = split.starts[example_ids][:, None] + np.arange(horizon + 1)[None, :]
    future = steps[:, 1:]
    return {
        "cloud": split.cloud[steps], "wrench": split.wrench[steps], "contact": split.contact[steps],
        "line": split.line[steps], "label_wrench": split.label_wrench[steps], "T_world_ee": split.T_world_ee[steps],
        "action": split.action[future], "offset": split.offset[future],
    }
