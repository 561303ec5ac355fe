"""Self-supervised data collection on the twin (paper Sec. 3.3), written as LCM logs of the robot's messages.

One trajectory = one log (lcm.EventLog, the lcm-logger format) + a JSON sidecar. Per action the log holds the
commanded action (planner_status_t.action, model "collection"), the settled robot state (realized and commanded
EE pose), the raw F/T stream, the filtered F/T stream (the ecs-ft pipeline), the camera cloud, the scanner cloud
(its 3-D ROI around the tool) and the twin's ground truth. Logs are written to *.part and renamed when complete,
so a killed run leaves no half log behind and a rerun skips what is done.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import time
from pathlib import Path

import numpy as np

from ecs_runtime import channels, ecs_lcm, se3
from ecs_runtime.calibration.ft import FtSolution, solve_ft
from ecs_runtime.config import CollectConfig, EcsConfig
from ecs_runtime.ft_filter import FtCalibration
from ecs_runtime.ft_node import make_pipeline
from ecs_runtime.messages import cloud_message
from ecs_runtime.model.rigid import RigidContactModel
from ecs_runtime.perception.labeler import scan_region
from ecs_runtime.recorder import Recorder

BASE_UTIME = 1_700_000_000_000_000  # logs are stamped with simulated time from this epoch


def heuristic_action(rng: np.random.Generator, cfg: CollectConfig, T_world_ee: np.ndarray,
                     T_world_start: np.ndarray, force_n: float) -> np.ndarray:
    """A random EE-frame pose delta, nudged to keep the tool near or in contact and near where it started."""
    bound = np.concatenate([cfg.max_translation_m, np.radians(cfg.max_rotation_deg)])
    a = rng.uniform(-1.0, 1.0, 6) * bound
    R = T_world_ee[:3, :3]
    nudge = np.zeros(3)
    if force_n < cfg.contact_force_n:
        nudge[2] -= cfg.press_step_m
    elif force_n > cfg.max_force_n:
        nudge[2] += cfg.press_step_m
    drift = T_world_start[:2, 3] - T_world_ee[:2, 3]
    if np.linalg.norm(drift) > cfg.max_drift_m:
        nudge[:2] += 0.5 * drift
    a[:3] += R.T @ nudge
    tilt = se3.matrix_to_rotvec(T_world_start[:3, :3] @ R.T)  # world frame
    if np.linalg.norm(tilt) > math.radians(cfg.max_tilt_deg):
        a[3:] += R.T @ (0.5 * tilt)
    limit = np.concatenate([np.array(cfg.max_translation_m) + cfg.press_step_m, 2 * bound[3:]])
    return np.clip(a, -limit, limit)


def keep_in_workspace(T_world_ee: np.ndarray, action: np.ndarray, box_min, box_max) -> np.ndarray:
    """The action, shortened so the target stays inside the bridge's workspace box (as it would on LCM)."""
    T = T_world_ee @ se3.exp6(action)
    clamped = np.clip(T[:3, 3], box_min, box_max)
    if np.allclose(clamped, T[:3, 3]):
        return action
    T[:3, 3] = clamped
    return se3.log6(se3.inverse(T_world_ee) @ T)


def calibrate_ft_in_process(twin, center_m, poses_deg) -> FtSolution:
    """What `ecs-calibrate ft` does, on the in-process twin with its tool (the mass differs per tool)."""
    start = twin.start_pose()
    rotations, means = [], []
    for rv in poses_deg:
        T = start.copy()
        T[:3, 3] = center_m
        T[:3, :3] = se3.rotvec_to_matrix(np.radians(rv)) @ start[:3, :3]
        twin.move_to(T)
        twin.physics_step(200)
        samples = np.array([twin.ft_reading() for _ in range(200)])
        rotations.append(twin.ee_pose()[:3, :3])
        means.append(samples.mean(axis=0))
    return solve_ft(np.array(rotations), np.array(means))


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                              cwd=Path(__file__).resolve().parents[2]).stdout.strip()
    except OSError:
        return "unknown"



def _state_msg(T_ee, T_target, twist, utime, seq):
    msg = ecs_lcm.robot_state_t()
    msg.utime, msg.session_id, msg.last_accepted_seq = utime, 1, seq
    msg.ee_position_m, msg.ee_quaternion_wxyz = [list(v) for v in se3.pose_to_pq(T_ee)]
    msg.target_position_m, msg.target_quaternion_wxyz = [list(v) for v in se3.pose_to_pq(T_target)]
    msg.setpoint_position_m, msg.setpoint_quaternion_wxyz = msg.target_position_m, msg.target_quaternion_wxyz
    msg.ee_twist, msg.setpoint_at_target = list(twist), True
    msg.robot_mode, msg.command_success_rate = msg.MODE_MOVE, 1.0
    msg.guard_state = msg.GUARD_ARMED
    return msg


def _wrench_msg(w, utime, kind, seq):
    msg = ecs_lcm.wrench_t()
    msg.utime, msg.kind = utime, kind
    msg.frame = "ft_sensor" if kind == ecs_lcm.wrench_t.KIND_RAW else "ee"
    msg.force_n, msg.torque_nm = list(w[:3]), list(w[3:])
    msg.rdt_sequence = msg.ft_sequence = seq
    return msg


def _truth_msg(truth, utime, index):
    msg = ecs_lcm.contact_state_t()
    msg.utime, msg.source, msg.producer, msg.action_index, msg.num_steps = utime, msg.SOURCE_GROUND_TRUTH, "twin", index, 1
    msg.contact_probability = [1.0 if truth.in_contact else 0.0]
    line = truth.line_world_m if truth.line_world_m is not None else np.zeros((2, 3))
    msg.line_world_m = [list(np.asarray(line).ravel())]
    msg.wrench = [list(truth.contact_force_world_n) + [0.0, 0.0, 0.0]]
    return msg


def _log(rec: Recorder, utime: int, channel: str, msg) -> None:
    """One message of the trajectory, at its twin-time stamp."""
    rec.write(channel, msg.encode(), utime)


def collect_trajectory(twin, config: EcsConfig, calib: FtCalibration, spatula: str | Path, seed: int,
                       out: Path) -> dict:
    """Runs one trajectory with the spatula (a shipped name or a file) and writes out (.lcmlog) and its sidecar
    (.json). Returns the sidecar."""
    cfg = config.collect
    rng = np.random.default_rng(seed)
    twin.reset(seed, spatula, "empty")
    tool = twin.spatula  # loaded once: a generated tool is a file, not a shipped name
    spatula = tool.name
    start = twin.start_pose()
    offset = rng.uniform(-1, 1, 3) * cfg.start_offset_m
    rot = np.radians(rng.uniform(-1, 1, 3) * cfg.start_rotation_deg)
    start = se3.make_pose(se3.rotvec_to_matrix(rot) @ start[:3, :3], start[:3, 3] + offset)
    twin.reset(seed, tool, "empty", start)
    pipeline = make_pipeline(config.ft_node, calib, config.cell.sensor_in_ee_m())
    # The scan region the runtime asks for: around the unbent blade's low edge
    rigid = RigidContactModel(twin.spatula, config.cell.flange_to_tool_m, config.cell.table_height_m, 0.01)
    part = out.with_suffix(".lcmlog.part")
    rec = Recorder(part)
    t0 = time.monotonic()
    raw_seq, in_contact = 0, 0
    ee_to_world = twin.ee_pose
    try:
        force = 0.0
        for index in range(cfg.actions_per_trajectory):
            T_before = ee_to_world()
            action = keep_in_workspace(T_before, heuristic_action(rng, cfg, T_before, start, force),
                                       config.bridge.guard.workspace_min_m, config.bridge.guard.workspace_max_m)
            obs = twin.step(action)
            utime_end = BASE_UTIME + int(obs.time_s * 1e6)
            status = ecs_lcm.planner_status_t()
            status.utime, status.action_index, status.action = utime_end, index, list(action)
            status.model, status.message = "collection", f"spatula {spatula} seed {seed}"
            _log(rec, utime_end, channels.PLANNER_STATUS, status)
            R = obs.T_world_ee[:3, :3]
            for row in obs.wrench_stream:
                raw_seq += 1
                u = BASE_UTIME + int(row[0] * 1e6)
                _log(rec, u, channels.WRENCH_RAW, _wrench_msg(row[1:], u, ecs_lcm.wrench_t.KIND_RAW, raw_seq))
                out_w = pipeline.push(u, row[1:], R)
                if out_w is not None:
                    _log(rec, u, channels.WRENCH_FILTERED, _wrench_msg(out_w, u, ecs_lcm.wrench_t.KIND_FILTERED, raw_seq))
            force = float(np.linalg.norm(pipeline.history.after(0, 1)[-1][:3])) if len(pipeline.history) else 0.0
            # The state when the move ended (the action completed), then the settled state: the model's wrench input
            # is the last 4 filtered readings after the first (WrenchHistory.after), as in the runtime.
            utime_move_end = BASE_UTIME + int(obs.move_end_time_s * 1e6)
            _log(rec, utime_move_end, channels.ROBOT_STATE,
                      _state_msg(obs.T_world_ee_at_move_end, obs.T_world_target, np.zeros(6), utime_move_end, index + 1))
            _log(rec, utime_end, channels.ROBOT_STATE,
                      _state_msg(obs.T_world_ee, obs.T_world_target, obs.ee_twist, utime_end, index + 1))
            _log(rec, utime_end, channels.CAMERA_CLOUD, cloud_message(twin.camera_cloud(), index + 1,
                                                                   ecs_lcm.point_cloud_t.SOURCE_CAMERA, "camera",
                                                                   utime_end))
            box = scan_region(se3.transform_points(obs.T_world_ee, rigid.points_ee), config.dataset.labeler,
                              config.cell.table_height_m)
            _log(rec, utime_end, channels.SCANNER_CLOUD, cloud_message(twin.scan(box), index + 1,
                                                                    ecs_lcm.point_cloud_t.SOURCE_SCANNER, "base",
                                                                    utime_end))
            _log(rec, utime_end, channels.TWIN_CONTACT_TRUTH, _truth_msg(obs.truth, utime_end, index))
            in_contact += int(obs.truth.in_contact)
    finally:
        rec.close()
    if rec.error is not None:  # an incomplete trajectory is not one: the .part file stays, the trajectory fails
        raise OSError(rec.error)
    os.replace(part, out)
    sidecar = {"seed": seed, "spatula": spatula, "scene": "empty", "actions": cfg.actions_per_trajectory,
               "in_contact_steps": in_contact, "wall_s": round(time.monotonic() - t0, 2),
               "config": {"collect": {k: getattr(cfg, k) for k in ("max_translation_m", "max_rotation_deg",
                                                                  "contact_force_n", "max_force_n")},
                          "sim_timestep_s": config.sim.timestep_s},
               "git_commit": git_commit(), "status": "complete"}
    out.with_suffix(".json").write_text(json.dumps(sidecar, indent=1))
    return sidecar


_worker: dict = {}  # this worker process's twin and each tool's F/T calibration, kept for its next trajectory


def collect_in_worker(config: EcsConfig, spatula: str, source: str | Path, seed: int, out: Path) -> dict:
    """One trajectory in a worker process (tools/collect.py's pool, or a Ray task): the twin is made once per worker
    and config, the F/T calibration once per tool, as a robot is calibrated once per tool. A trajectory that fails
    is reported in its result, not raised: one bad trajectory must not end the run."""
    from ecs_twin.twin import Twin

    if _worker.get("config") != config:
        _worker.clear()
        _worker.update(config=config, twin=Twin(config), calib={})
    twin, calib = _worker["twin"], _worker["calib"]
    try:
        if spatula not in calib:
            twin.reset(0, source, "empty")
            calib[spatula] = calibrate_ft_in_process(twin, config.calibrate.ft_center_m,
                                                     config.calibrate.ft_poses_deg).calibration
        return collect_trajectory(twin, config, calib[spatula], source, seed, Path(out))
    except Exception as exc:  # noqa: BLE001 - reported with the trajectory
        return {"spatula": spatula, "seed": seed, "status": f"failed: {exc}"}
