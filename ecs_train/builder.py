"""LCM logs of collected trajectories -> training shards (pure functions + file I/O; tools/build_dataset.py runs it).

Per step k of a trajectory (k = 0..K-1, one action each) the shard stores:
  cloud      (P, 3)  camera cloud after step k settled, EE_k frame (prepare_cloud, with the camera calibration)
  wrench     (4, 6)  the last 4 filtered wrenches after step k's action completed (WrenchHistory.after), EE frame
  action     (6,)    the action commanded at step k, from the pose after step k-1 (EE frame, m and rotation vector)
  offset     (6,)    the action offset realized at step k: log(exp(a_k)^-1 T_{k-1}^-1 T_k) (zero at k = 0)
  contact    ()      label: binary contact (scanner + labeler + F/T)
  line       (2, 3)  label: contact line endpoints in the EE_k frame (zeros when no contact)
  label_wrench (6,)  label: the last filtered wrench
  T_world_ee (4, 4)  realized EE pose after step k (world = base)
  truth_contact, truth_line_world  the twin's ground truth, for evaluation only
An example is a window of T + 1 consecutive steps: o_t from step t, actions of steps t+1..t+T.
"""
from __future__ import annotations

import dataclasses
import hashlib
import io
import json
from pathlib import Path

import lcm
import numpy as np

from ecs_runtime import channels, ecs_lcm, se3
from ecs_runtime.config import DatasetConfig
from ecs_runtime.perception.cloud import EmptyCloudError, prepare_cloud
from ecs_runtime.perception.labeler import label_scan
from ecs_runtime.ft_filter import MODEL_WRENCH_HISTORY, WrenchHistory
from ecs_runtime.messages import cloud_points

STEP_CHANNELS = {channels.PLANNER_STATUS, channels.WRENCH_RAW, channels.WRENCH_FILTERED, channels.ROBOT_STATE,
                 channels.CAMERA_CLOUD, channels.SCANNER_CLOUD, channels.TWIN_CONTACT_TRUTH}


class TrajectoryError(ValueError):
    """This log cannot be used; the message is the reason recorded in the manifest."""


@dataclasses.dataclass
class RawStep:
    action: np.ndarray
    states: list = dataclasses.field(default_factory=list)  # robot_state_t: move end, then settled
    filtered: list = dataclasses.field(default_factory=list)  # (utime, wrench6)
    camera: np.ndarray | None = None
    scan: np.ndarray | None = None
    truth: ecs_lcm.contact_state_t | None = None


def read_trajectory(path: Path) -> list[RawStep]:
    steps: list[RawStep] = []
    try:
        log = lcm.EventLog(str(path), "r")
        for event in log:
            if event.channel not in STEP_CHANNELS:
                raise TrajectoryError(f"foreign channel {event.channel!r} in the log")
            try:
                msg = channels.decode(event.channel, event.data)
            except ValueError as exc:
                raise TrajectoryError(str(exc)) from None
            if event.channel == channels.PLANNER_STATUS:
                steps.append(RawStep(np.asarray(msg.action, float)))
                continue
            if not steps:
                raise TrajectoryError(f"{event.channel} before the first action")
            step = steps[-1]
            if event.channel == channels.ROBOT_STATE:
                step.states.append(msg)
            elif event.channel == channels.WRENCH_FILTERED:
                step.filtered.append((msg.utime, np.array(list(msg.force_n) + list(msg.torque_nm))))
            elif event.channel == channels.CAMERA_CLOUD:
                step.camera = cloud_points(msg)
            elif event.channel == channels.SCANNER_CLOUD:
                step.scan = cloud_points(msg)
            elif event.channel == channels.TWIN_CONTACT_TRUTH:
                step.truth = msg
        log.close()
    except (OSError, ValueError) as exc:
        if isinstance(exc, TrajectoryError):
            raise
        raise TrajectoryError(f"unreadable or truncated log: {exc}") from None
    incomplete = sum(1 for s in steps if len(s.states) != 2 or s.camera is None or s.scan is None
                     or s.truth is None or len(s.filtered) < MODEL_WRENCH_HISTORY)
    if incomplete:
        raise TrajectoryError(f"{incomplete} incomplete steps (truncated log?)")
    if not steps:
        raise TrajectoryError("no complete steps")
    return steps


def pose_of(state) -> np.ndarray:
    return se3.pose_from_pq(state.ee_position_m, state.ee_quaternion_wxyz)


def process_trajectory(steps: list[RawStep], T_base_camera: np.ndarray, cfg: DatasetConfig,
                       table_z_m: float) -> dict[str, np.ndarray]:
    n = len(steps)
    out = {k: [] for k in ("cloud", "wrench", "action", "offset", "contact", "line", "label_wrench", "T_world_ee",
                           "truth_contact", "truth_line_world")}
    T_prev = None
    for step in steps:
        move_end, settled = step.states
        T = pose_of(settled)
        history = WrenchHistory(len(step.filtered) + 1)
        for utime, w in step.filtered:
            history.append(utime, w)
        try:
            wrench = history.after(move_end.utime, MODEL_WRENCH_HISTORY)
        except LookupError as exc:
            raise TrajectoryError(f"step {len(out['cloud'])}: {exc}") from None
        try:
            cloud = prepare_cloud(step.camera, T_base_camera, T, cfg.cloud)
        except EmptyCloudError as exc:
            raise TrajectoryError(f"step {len(out['cloud'])}: {exc}") from None
        label = label_scan(step.scan, T[:3, 3], float(np.linalg.norm(wrench[-1, :3])), cfg.labeler, table_z_m)
        line_ee = (se3.transform_points(se3.inverse(T), label.line_world_m) if label.line_world_m is not None
                   else np.zeros((2, 3)))
        offset = np.zeros(6) if T_prev is None else se3.log6(se3.inverse(T_prev @ se3.exp6(step.action)) @ T)
        out["cloud"].append(cloud)
        out["wrench"].append(wrench)
        out["action"].append(step.action)
        out["offset"].append(offset)
        out["contact"].append(label.in_contact)
        out["line"].append(line_ee if label.in_contact else np.zeros((2, 3)))
        out["label_wrench"].append(wrench[-1])
        out["T_world_ee"].append(T)
        truth = step.truth
        out["truth_contact"].append(bool(truth and truth.contact_probability[0] > 0.5))
        out["truth_line_world"].append(np.asarray(truth.line_world_m[0]).reshape(2, 3) if truth else np.zeros((2, 3)))
        T_prev = T
    if not any(out["contact"]):
        raise TrajectoryError("the tool never touched the table")
    dtypes = {"cloud": np.float32, "contact": bool, "truth_contact": bool}
    return {k: np.asarray(v, dtypes.get(k, np.float64)) for k, v in out.items()} | {"num_steps": np.array(n)}


def split_of(name: str, split: tuple[float, float, float]) -> str:
    """Deterministic split by trajectory name (the same trajectory always lands in the same split)."""
    h = int(hashlib.sha256(name.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF
    return "train" if h < split[0] else "val" if h < split[0] + split[1] else "test"


def write_shard(path: Path, arrays: dict) -> str:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    data = buf.getvalue()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)
    return hashlib.sha256(data).hexdigest()


def examples_in(num_steps: int, horizon: int) -> int:
    return max(0, num_steps - horizon)


def write_manifest(path: Path, manifest: dict) -> str:
    text = json.dumps(manifest, indent=1, sort_keys=True)
    path.write_text(text)
    return hashlib.sha256(text.encode()).hexdigest()
