"""ecs-runtime: extrinsic contact servoing on LCM, one quasi-static action at a time (paper Sec. 3.3).

  ecs-runtime --goal goals/straight.json [--config FILE] [--set key=value ...]

Per action: wait until the last target is reached and settled; take a fresh cloud and the last 4 filtered wrenches;
encode; MPPI over K x T pose deltas with the Eq. 3 cost; send the first action as an EE target through the bridge;
publish predictions and planner status. The realized contact line is measured after every action (scanner +
labeler), never taken from the model. Every run writes runs/<stamp>-<goal>/{run.lcmlog,summary.json,swept.png}.

Exit status: 0 goals done; 1 stopped (fault, stale input, contact lost, max steps; one line says why);
2 bad input (goal file, config, model, calibration), before anything moves.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import random
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from ecs_runtime import channels, ecs_lcm, se3, view
from ecs_runtime.arm_client import ArmClient, ArmClientError, tare_records
from ecs_runtime.clock import ClockStalled, handle_pending
from ecs_runtime.calibration.files import CalibrationFileError, load_camera, load_ft
from ecs_runtime.config import EcsConfig, add_config_args, config_from_args, default_config_path
from ecs_runtime.geometry import line_distance
from ecs_runtime.perception import import_early
from ecs_runtime.perception.cloud import EmptyCloudError, prepare_cloud
from ecs_runtime.perception.labeler import label_scan, scan_region
from ecs_runtime.files import slug
from ecs_runtime.ft_filter import MODEL_WRENCH_HISTORY, WrenchHistory
from ecs_runtime.launcher import Cell, CellError
from ecs_runtime.messages import cloud_points
from ecs_runtime.mirror import BusMirror
from ecs_runtime.model.anchor import AnchoredModel, AnchorRefused, line_offset
from ecs_runtime.model.base import ModelInput
from ecs_runtime.model.metadata import ModelMetadataError
from ecs_runtime.model.onnx_model import OnnxContactModel
from ecs_runtime.model.rigid import RigidContactModel
from ecs_runtime.planning import cost as eq3
from ecs_runtime.planning.goals import Goal, GoalError, GoalLimits, check_goal_reachable, load_goal, scene_obstacles
from ecs_runtime.planning.mppi import CostNotFinite, Mppi
from ecs_runtime.planning.report import RunRecord, write_report
from ecs_runtime.recorder import Recorder
from ecs_runtime.spatula import SpatulaError, ee_pose_for_tip, load_spatula

log = logging.getLogger("ecs-runtime")
PROCESS = "ecs-runtime"
FAULT = ecs_lcm.fault_t


class Stop(Exception):
    """Ends the run: code is a fault_t code (or FAULT_CLEARED for a normal end), message the one-line reason."""

    def __init__(self, code: int, message: str, reason: str):
        super().__init__(message)
        self.code, self.message, self.reason = code, message, reason


def build_model(config: EcsConfig, config_path: Path, spatula_name: str):
    mc, rc = config.runtime.model, config.runtime
    if mc.kind == "rigid":
        return RigidContactModel(load_spatula(spatula_name), config.cell.flange_to_tool_m, config.cell.table_height_m,
                                 mc.rigid_point_spacing_m)
    cloud = dataclasses.asdict(config.dataset.cloud)
    return OnnxContactModel(Path(mc.onnx_dir), rc.mppi.horizon, config.dataset.cloud.num_points,
                            cloud_settings=cloud, threads=mc.threads, planner_graph=mc.planner_graph)


class Inputs:
    """What the loop reads beyond what ArmClient follows (robot state, faults, camera clouds): filtered wrenches,
    scans and the twin's scene, on the process's one mirror of the bus; and every message on the bus goes to the
    run's log on the way."""

    def __init__(self, mirror: BusMirror, recorder):
        self.mirror, self.recorder = mirror, recorder
        self.wrenches = WrenchHistory(512)
        self.scans: dict[int, ecs_lcm.point_cloud_t] = {}
        mirror.follow(channels.WRENCH_FILTERED, keep=self._keep_wrench, queue_capacity=20000)
        # Scans answer requests of this run's, by id: any stamped in the present is an answer.
        mirror.follow(channels.SCANNER_CLOUD, keep=lambda r: self.scans.update({r.msg.seq: r.msg}),
                      stamps="present", queue_capacity=100)
        mirror.follow(channels.TWIN_SCENE)
        mirror.bus.subscribe(".*", lambda channel, data: recorder.write(channel, data)).set_queue_capacity(20000)

    def _keep_wrench(self, r) -> None:
        self.wrenches.append(r.msg.utime, np.concatenate([r.msg.force_n, r.msg.torque_nm]))

    @property
    def wrench_time(self) -> float | None:
        return self.mirror.arrived_s(channels.WRENCH_FILTERED)

    @property
    def scene(self) -> ecs_lcm.twin_scene_t | None:
        return self.mirror.latest(channels.TWIN_SCENE)


# Room kept in every run folder while the run lasts, given back for the summary if the log fills the disk.
SUMMARY_RESERVE_BYTES = 1 << 20


@dataclasses.dataclass(frozen=True)
class Planned:
    """Runtime.plan's result, published and recorded only by Runtime.commit (a run that ends first executes it
    not)."""
    action: np.ndarray
    plan: object  # planning.mppi.Plan
    roll: object  # the chosen sequence's full rollout
    world: np.ndarray  # its predicted lines in the world (1, T, 2, 3)
    now: object  # the encoded features at t = 0
    now_world: np.ndarray
    planning_ms: float
    inputs: tuple  # what the planner saw (RunRecord.add_planner_input)
    stalled: bool  # planned with the stalled goal's search (runtime.mppi.stall_actions)


class Phases:
    """Wall time of each part of one action, in ms (summary.json: plans[i].phases_ms and the medians): where an
    action's time goes beyond the arm's move and settle; and the process's CPU time over the action (plans[i].cpu_ms),
    which another process on the host does not lengthen by waiting for a core."""

    def __init__(self):
        self.ms: dict[str, float] = {}
        self._last = time.perf_counter()
        self._cpu_start = time.process_time()

    def cpu_ms(self) -> float:
        return round(1e3 * (time.process_time() - self._cpu_start), 2)

    def mark(self, name: str) -> None:
        now = time.perf_counter()
        self.ms[name] = round(self.ms.get(name, 0.0) + 1e3 * (now - self._last), 2)
        self._last = now


def reserve_room(run_dir: Path) -> Path | None:
    """A file holding SUMMARY_RESERVE_BYTES of real blocks (not a sparse file), or None if the disk has no room."""
    path = run_dir / ".summary-reserve"
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.posix_fallocate(fd, 0, SUMMARY_RESERVE_BYTES)
        finally:
            os.close(fd)
        return path
    except OSError:
        path.unlink(missing_ok=True)
        return None


def make_run_dir(out_dir: Path, goal_name: str, model_name: str) -> Path:
    """runs/<stamp>-<goal>-<model>[-n], made exclusively (two runs started in the same second get folders of their
    own); the names come from files, so they are reduced to safe slugs and the folder stays inside out_dir."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = f"{stamp}-{slug(goal_name)}-{slug(model_name)}"
    out_dir.mkdir(parents=True, exist_ok=True)
    for n in range(1, 10000):
        run_dir = out_dir / (base if n == 1 else f"{base}-{n}")
        try:
            run_dir.mkdir()
            return run_dir
        except FileExistsError:
            continue
    raise FileExistsError(f"{out_dir}: 9999 run folders named {base}")


class Runtime:
    def __init__(self, config: EcsConfig, goal: Goal, model, cell, camera_T: np.ndarray, spatula_name: str,
                 record: RunRecord, recorder: Recorder):
        self.cfg, self.rc, self.goal, self.model = config, config.runtime, goal, model
        self.cell, self.bus, self.clock = cell, cell.bus, cell.clock
        self.T_base_camera = camera_T
        self.record = record
        recorder.clock = self.clock
        self.mirror = BusMirror(self.bus, self.clock, channels.MalformedReport(log))
        self.inputs = Inputs(self.mirror, recorder)
        g = config.bridge.guard
        self.arm = ArmClient(self.bus, g.max_step_translation_m, g.max_step_rotation_rad, clock=self.clock,
                             check=self.check_faults, key=cell.auth_key, mirror=self.mirror,
                             tare_records=tare_records(config.bridge))
        self.spatula = load_spatula(spatula_name)
        self.rigid = RigidContactModel(self.spatula, config.cell.flange_to_tool_m, config.cell.table_height_m, 0.01)
        self.geometry = RigidContactModel(self.spatula, config.cell.flange_to_tool_m, config.cell.table_height_m,
                                          self.rc.model.rigid_point_spacing_m)
        self.line_offset: np.ndarray | None = None  # the model's line anchor (anchor_line), set at the first plan
        # The model as loaded; self.model is it held to the blade (runtime.model.line_within_blade, anchor_line).
        self.learned = model
        self.half_width_m = 0.5 * self.spatula.width_m if self.rc.model.line_within_blade else None
        if self.half_width_m is not None:
            self.model = AnchoredModel(model, np.zeros(3), self.half_width_m)
        self.labeler, self.table_z_m = config.dataset.labeler, config.cell.table_height_m
        self.mppi = Mppi(self.rc.mppi)
        self.workspace = eq3.planner_workspace(g)
        self.max_step_m = eq3.planner_step_limit(g)
        self.pivot = np.zeros(3)  # where MPPI's samples turn (move_pivot); the EE origin until contact is seen
        # What the planner tracks: the goal's lines, resampled (runtime.goal_spacing_m); source maps each back to
        # the goal's own line at or after it, the index published and recorded.
        self.track, self.track_source = (eq3.resample_goals(goal.lines, self.rc.goal_spacing_m)
                                         if self.rc.goal_spacing_m > 0 else (goal.lines, np.arange(len(goal.lines))))
        self.goal_index = 1  # into track: its line 0 is where the approach puts the blade; the planner tracks 1 first
        self.actions_on_goal = 0  # actions since the tracked goal line last advanced
        self.without_contact = 0
        self.scan_id = random.randint(1, 2**62)  # scan ids of this run, not the first ones of an earlier run
        self.camera_request_id = 0
        self._stop_requested = False

    # ---------------------------------------------------------------------------------------------------------
    # I/O helpers

    def spin_until(self, predicate, timeout_s: float):
        return self.mirror.wait_for(predicate, timeout_s, check=self.check_faults)

    def check_faults(self) -> None:
        if self._stop_requested:
            raise Stop(FAULT.FAULT_CLEARED, "interrupted", "interrupted")
        try:
            self.cell.check()
        except CellError as exc:
            raise Stop(FAULT.FAULT_PROCESS_DIED, str(exc), "process died") from None
        errors = [f for f in self.arm.faults if f.source != PROCESS and f.severity == FAULT.SEVERITY_ERROR
                  and f.code != FAULT.FAULT_CLEARED]
        if errors:
            f = errors[0]
            raise Stop(f.code, f"{f.source} fault: {f.message}", "bridge fault" if f.source == "firmware_bridge"
                       else f"{f.source} fault")
        s = self.arm.state
        if s is not None and s.guard_state == ecs_lcm.robot_state_t.GUARD_FAULT:
            bridge_log = self.cell.logs().get("firmware_bridge")
            why = self.arm.latched_fault() or ("latched before this job heard why" +
                                               (f"; the bridge's log says: {bridge_log}" if bridge_log else ""))
            raise Stop(FAULT.FAULT_ARM_REFLEX, f"the bridge's guard is in FAULT ({why})", "bridge fault")

    def publish_fault(self, code: int, message: str) -> None:
        msg = ecs_lcm.fault_t()
        msg.utime, msg.source, msg.code = self.clock.now_utime(), PROCESS, code
        msg.severity, msg.latched, msg.message = FAULT.SEVERITY_ERROR, False, message
        self.bus.publish(channels.FAULT, msg.encode())

    def execute(self, T_target: np.ndarray, what: str, phases: Phases, accepted=None) -> float:
        """Sends one target, calls accepted() once the bridge has taken it, waits until it is reached and the arm
        has settled; returns the move-end utime."""
        try:
            self.arm.send_and_confirm(T_target)
        except ArmClientError as exc:
            raise Stop(FAULT.FAULT_COMMAND_REJECTED, f"{what}: {exc}", "bridge fault") from None
        phases.mark("send")
        if accepted is not None:
            accepted()
            phases.mark("publish")
        if not self.arm.reached(self.rc.step_timeout_s):
            raise Stop(FAULT.FAULT_COMMAND_EXPIRED, f"{what}: target not reached in {self.rc.step_timeout_s} s",
                       "bridge fault")
        move_end = self.clock.now_utime()
        phases.mark("move")
        if not self.arm.stopped(self.rc.settle_speed_m_per_s, self.rc.step_timeout_s):
            raise Stop(FAULT.FAULT_COMMAND_EXPIRED, f"{what}: the arm did not settle in {self.rc.step_timeout_s} s",
                       "bridge fault")
        stopped_utime = self.clock.now_utime()
        phases.mark("settle")
        if self.rc.settle_force_band_n > 0 and self.spin_until(lambda: self.force_settled(stopped_utime),
                                                               self.rc.step_timeout_s) is None:
            raise Stop(FAULT.FAULT_COMMAND_EXPIRED, f"{what}: the contact force did not settle within "
                       f"{self.rc.settle_force_band_n} N in {self.rc.step_timeout_s} s", "bridge fault")
        left_s = self.rc.settle_s - (self.clock.now_utime() - stopped_utime) * 1e-6
        if left_s > 0:
            self.spin_until(lambda: False, left_s)
        phases.mark("dwell")
        return move_end

    def force_settled(self, since_utime: int) -> bool:
        """The model's wrench input has stopped changing: its last readings since since_utime lie within
        settle_force_band_n of each other on every force axis."""
        try:
            recent = self.inputs.wrenches.after(since_utime, MODEL_WRENCH_HISTORY)
        except LookupError:
            return False
        return float(np.ptp(recent[:, :3], axis=0).max()) <= self.rc.settle_force_band_n

    def stale_check(self) -> None:
        now = self.clock.now_s()
        rc = self.rc
        state_age = now - self.arm.state_time if self.arm.state_time else float("inf")
        if state_age > rc.max_state_age_s:
            raise Stop(FAULT.FAULT_STALE_INPUT, f"robot state is {state_age:.2f} s old (max_state_age_s = "
                       f"{rc.max_state_age_s})", "stale input")
        wrench_age = now - self.inputs.wrench_time if self.inputs.wrench_time else float("inf")
        if wrench_age > rc.max_wrench_age_s:
            raise Stop(FAULT.FAULT_STALE_INPUT, f"filtered wrench is {wrench_age:.2f} s old (max_wrench_age_s = "
                       f"{rc.max_wrench_age_s})", "stale input")

    def wrench_history(self, move_end_utime: int) -> np.ndarray:
        """The model's wrench input: the last 4 filtered wrenches, all stamped after the move ended."""
        def ready():
            try:
                return self.inputs.wrenches.after(move_end_utime, MODEL_WRENCH_HISTORY)
            except LookupError:
                return None
        history = self.spin_until(lambda: ready() is not None, self.rc.max_wrench_age_s * MODEL_WRENCH_HISTORY)
        if history is None:
            raise Stop(FAULT.FAULT_STALE_INPUT, f"fewer than {MODEL_WRENCH_HISTORY} filtered wrenches within "
                       f"{self.rc.max_wrench_age_s * MODEL_WRENCH_HISTORY:.2f} s of the move's end", "stale input")
        return ready()

    def fresh_cloud(self, settled_utime: int) -> np.ndarray:
        """The first camera cloud captured (by its own stamp) after the arm settled. The camera is asked for a frame
        now; one that does not answer requests still streams, and its next frame serves."""
        self.camera_request_id += 1
        req = ecs_lcm.camera_request_t()
        req.utime, req.request_id = self.clock.now_utime(), self.camera_request_id
        self.bus.publish(channels.CAMERA_REQUEST, req.encode())
        if not self.spin_until(lambda: self.arm.cloud is not None and self.arm.cloud.utime > settled_utime,
                               self.rc.max_cloud_age_s):
            cloud = self.arm.cloud
            age = (self.clock.now_utime() - cloud.utime) * 1e-6 if cloud is not None else float("inf")
            raise Stop(FAULT.FAULT_STALE_INPUT, f"no camera cloud since the arm settled; the latest is {age:.2f} s "
                       f"old (max_cloud_age_s = {self.rc.max_cloud_age_s})", "stale input")
        return cloud_points(self.arm.cloud)

    def request_scan(self, T_world_ee: np.ndarray) -> tuple[int, int] | None:
        """Asks the scanner for the realized contact (evaluation only); (id, utime) of the request, or None when
        the run does not measure with the scanner. The answer is collected by measure() after planning: the
        scanner works while this process plans."""
        if not self.rc.measure_with_scanner:
            return None
        # Scan only around the blade's low edge, where contact can be (the twin's scanner shares a loop with its arm).
        lo, hi = scan_region(se3.transform_points(T_world_ee, self.rigid.points_ee), self.labeler, self.table_z_m)
        self.scan_id += 1
        req = ecs_lcm.scan_request_t()
        req.utime, req.request_id, req.use_roi = self.clock.now_utime(), self.scan_id, True
        req.roi_min_m, req.roi_max_m = [float(v) for v in lo], [float(v) for v in hi]
        self.bus.publish(channels.SCANNER_REQUEST, req.encode())
        return self.scan_id, req.utime

    def measure(self, request: tuple[int, int] | None, T_world_ee: np.ndarray,
                force_n: float) -> tuple[bool, np.ndarray | None]:
        """The realized contact: the scan asked for by request_scan + the labeler (as when labelling the data set),
        else the F/T threshold."""
        if request is None:
            return force_n > self.rc.contact_force_n, None
        sid, requested_utime = request
        # The answer to this request: its id (this run's, not counted from 1 as an earlier run's were) and taken
        # after it was asked for.
        answer = lambda: (scan := self.inputs.scans.get(sid)) is not None and scan.utime >= requested_utime
        if not self.spin_until(answer, self.rc.scanner_timeout_s):
            raise Stop(FAULT.FAULT_STALE_INPUT, f"no scan within {self.rc.scanner_timeout_s} s", "stale input")
        scan = self.inputs.scans.pop(sid)
        points = cloud_points(scan)
        label = label_scan(points, T_world_ee[:3, 3], force_n, self.labeler, self.table_z_m)
        return label.in_contact, label.line_world_m

    def publish_contact(self, channel, source, producer, index, prob, lines_world, wrenches) -> None:
        msg = ecs_lcm.contact_state_t()
        msg.utime, msg.source, msg.producer, msg.action_index = self.clock.now_utime(), source, producer, index
        msg.num_steps = len(prob)
        msg.contact_probability = [float(p) for p in prob]
        msg.line_world_m = [list(np.asarray(line, float).ravel()) for line in lines_world]
        msg.wrench = [list(np.nan_to_num(np.asarray(w, float))) for w in wrenches]
        self.bus.publish(channel, msg.encode())

    def publish_status(self, index, plan_cost, planning_ms, action, safety, message) -> None:
        msg = ecs_lcm.planner_status_t()
        msg.utime, msg.action_index = self.clock.now_utime(), index
        msg.goal_index = self.goal_line_index()
        msg.num_goals, msg.cost, msg.planning_time_ms = len(self.goal.lines), plan_cost, planning_ms
        msg.num_samples, msg.horizon = self.rc.mppi.num_samples, self.rc.mppi.horizon
        msg.action = [float(a) for a in action]
        msg.safety_state, msg.model, msg.message = safety, self.model.name, message
        self.bus.publish(channels.PLANNER_STATUS, msg.encode())

    # ---------------------------------------------------------------------------------------------------------
    # The job

    def approach(self) -> float:
        """Blade edge above the first goal line, then pressed onto it; returns the move-end utime."""
        first, second = self.goal.lines[0], self.goal.lines[min(1, len(self.goal.lines) - 1)]
        center = first.mean(axis=0)
        forward = second.mean(axis=0) - center
        if np.linalg.norm(forward[:2]) < 1e-6:
            forward = np.array([1.0, 0.0, 0.0])
        # The blade's width lies along the line: its forward direction is the line's normal towards the next goal.
        along = first[1] - first[0]
        normal = np.array([along[1], -along[0], 0.0])
        forward = normal if normal @ forward >= 0 else -normal
        table = self.cfg.cell.table_height_m
        pose = lambda z: ee_pose_for_tip(self.spatula, self.cfg.cell.flange_to_tool_m,
                                         [center[0], center[1], table + z], forward, self.rc.approach_pitch_deg)
        try:
            self.arm.move_to(pose(self.rc.approach_height_m), settle_s=self.rc.settle_s)
            self.arm.move_to(pose(-self.rc.approach_depth_m), settle_s=self.rc.settle_s)
        except ArmClientError as exc:
            raise Stop(FAULT.FAULT_COMMAND_REJECTED, f"approach: {exc}", "bridge fault") from None
        self.check_faults()
        return self.clock.now_utime()

    def run(self) -> Stop:
        rc, record = self.rc, self.record
        started_s = self.clock.now_s()
        try:
            self.arm.arm()  # waits for the bridge's first state
        except ArmClientError as exc:
            return Stop(FAULT.FAULT_DEVICE_MISSING, str(exc), "bridge fault")
        except (ClockStalled, CellError) as exc:
            return Stop(FAULT.FAULT_PROCESS_DIED, str(exc), "process died")
        except Stop as stop:
            return stop
        armed_s = self.clock.now_s()
        record.startup_s["arm_s"] = round(armed_s - started_s, 3)
        try:
            move_end = self.approach()
            record.startup_s["approach_s"] = round(self.clock.now_s() - armed_s, 3)
            log.info("armed in %.2f s, approach %.2f s", record.startup_s["arm_s"], record.startup_s["approach_s"])
            for index in range(rc.max_steps + 1):
                phases = Phases()
                cloud_camera = self.fresh_cloud(self.clock.now_utime())
                phases.mark("cloud")
                self.stale_check()
                T_world_ee = self.arm.pose()
                history = self.wrench_history(move_end)
                phases.mark("wrench")
                force = float(np.linalg.norm(history[-1, :3]))
                scan = self.request_scan(T_world_ee)
                # Planning need not wait for the scan (it only scores the run and ends one that lost contact); a
                # run at its last goal line or step plans nothing. A plan that cannot be made ends the run once
                # this state's measurement is recorded, as when the measurement came first.
                planned = refused = None
                if self.goal_index < len(self.track) and index < rc.max_steps:
                    try:
                        planned = self.plan(cloud_camera, history, T_world_ee)
                    except Stop as stop:
                        refused = stop
                phases.mark("plan")
                in_contact, line = self.measure(scan, T_world_ee, force)
                phases.mark("measure")
                record.add_measurement(index, T_world_ee, in_contact, line, force, self.inputs.scene)
                self.publish_contact(channels.CONTACT_MEASURED, ecs_lcm.contact_state_t.SOURCE_MEASURED, "labeler",
                                     index, [1.0 if in_contact else 0.0],
                                     [line if line is not None else np.zeros((2, 3))], [history[-1]])
                self.without_contact = 0 if in_contact else self.without_contact + 1
                press_m = self.recovery_press(T_world_ee) if self.without_contact >= rc.max_steps_without_contact \
                    else None
                if self.goal_index >= len(self.track):
                    return Stop(FAULT.FAULT_CLEARED, f"all {len(self.goal.lines)} goal lines reached", "goal reached")
                if index == rc.max_steps:
                    raise Stop(FAULT.FAULT_CLEARED, f"max_steps = {rc.max_steps} actions without reaching the last "
                               f"goal line (at {self.goal_line_index()}/{len(self.goal.lines)})", "max steps")
                if refused is not None:
                    raise refused
                if press_m is not None:  # what was planned without contact is not sent: the press is, then a new plan
                    move_end = self.recover_contact(index, T_world_ee, press_m, phases)
                    continue
                action, planning_ms, plan_cost = self.commit(index, planned)
                self.mppi.shift()
                T_target = T_world_ee @ se3.exp6(action)
                # The status says the action is planned and the bridge has it, when it is so (not once it is done):
                # what a view shows and what the start-up figure times
                move_end = self.execute(T_target, f"action {index}", phases, accepted=lambda: self.publish_status(
                    index, plan_cost, planning_ms, action, ecs_lcm.planner_status_t.SAFETY_OK, ""))
                record.plans[-1]["phases_ms"] = phases.ms
                record.plans[-1]["cpu_ms"] = phases.cpu_ms()
        except Stop as stop:
            return stop
        except ArmClientError as exc:  # the bridge stopped answering (no state, no arm): it holds the arm
            return Stop(FAULT.FAULT_COMMAND_REJECTED, str(exc), "bridge fault")
        except (ClockStalled, CellError) as exc:  # a process of the stack is gone; the arm holds its last setpoint
            return Stop(FAULT.FAULT_PROCESS_DIED, str(exc), "process died")

    def recovery_press(self, T_world_ee: np.ndarray) -> float:
        """How far to press the blade straight down to get the contact back: as far as the approach presses it (the
        unbent blade's lowest point approach_depth_m below the plane). A Stop ("contact lost") when the run has no
        press left (contact_recoveries) or this one would move further than contact_recovery_max_m."""
        rc = self.rc
        lost = (f"no measured contact for {self.without_contact} actions (max_steps_without_contact = "
                f"{rc.max_steps_without_contact})")
        if len(self.record.recoveries) >= rc.contact_recoveries:
            raise Stop(FAULT.FAULT_CONTACT_LOST, lost + (f"; the run's {rc.contact_recoveries} contact recoveries "
                       "are spent" if rc.contact_recoveries else ""), "contact lost")
        lowest_m = float(se3.transform_points(T_world_ee, self.geometry.points_ee)[:, 2].min())
        press_m = max(lowest_m - self.cfg.cell.table_height_m + rc.approach_depth_m, 0.0)
        if press_m > rc.contact_recovery_max_m:
            raise Stop(FAULT.FAULT_CONTACT_LOST, f"{lost}; the blade is {1e3 * (press_m - rc.approach_depth_m):.1f} mm "
                       f"above the table, further than a recovery presses (contact_recovery_max_m = "
                       f"{rc.contact_recovery_max_m})", "contact lost")
        return press_m

    def recover_contact(self, index: int, T_world_ee: np.ndarray, press_m: float, phases: Phases) -> float:
        """Presses the blade press_m straight down; returns the move-end utime. A press that finds no contact counts
        as one more action without it."""
        log.warning("no measured contact for %d actions: pressing the blade %.1f mm down (contact recovery %d of %d)",
                    self.without_contact, 1e3 * press_m, len(self.record.recoveries) + 1, self.rc.contact_recoveries)
        T_target = T_world_ee.copy()
        T_target[2, 3] -= press_m
        move_end = self.execute(T_target, f"contact recovery before action {index}", phases)
        self.record.recoveries.append({"index": index, "press_mm": round(1e3 * press_m, 2)})
        self.without_contact = self.rc.max_steps_without_contact - 1
        return move_end

    def plan(self, cloud_camera: np.ndarray, history: np.ndarray, T_world_ee: np.ndarray) -> Planned:
        """The next action from this state; nothing is published or recorded until commit()."""
        rc = self.rc
        t0 = time.perf_counter()
        try:
            cloud_ee = prepare_cloud(cloud_camera, self.T_base_camera, T_world_ee, self.cfg.dataset.cloud)
        except EmptyCloudError as exc:
            raise Stop(FAULT.FAULT_STALE_INPUT, f"camera cloud: {exc}", "stale input") from None
        state = self.model.encode(ModelInput(cloud_ee, history, T_world_ee))
        now = self.model.current(state)
        if not (np.all(np.isfinite(now.line_ee)) and np.isfinite(now.probability)):
            raise Stop(FAULT.FAULT_MODEL_NOT_FINITE, f"{self.model.name} encoded a non-finite contact state",
                       "model not finite")
        if self.line_offset is None:
            self.anchor_line(self.learned.current(state), T_world_ee)
            now = self.model.current(state)
        now_world = eq3.lines_to_world(T_world_ee, now.line_ee)
        if rc.goal_advance == "current":
            self.advance_goal(now_world, len(self.track) - 1)
        goals = eq3.goal_window(self.track, self.goal_index, rc.mppi.horizon)
        stalled = 0 < rc.mppi.stall_actions <= self.actions_on_goal
        self.mppi.explore(rc.mppi.stall_sigma_scale if stalled else 1.0, rc.mppi.stall_temperature if stalled else 0.0)
        pivot = self.move_pivot(now)
        to_ee = lambda A: se3.action_about_point(A, pivot)  # noqa: E731 - MPPI samples about the pivot
        warm_start = to_ee(self.mppi.mean)  # recorded in the model's EE frame, whatever the pivot
        # A goal's force is scored on the predicted wrench: the full rollout (the planner graph has no wrench head)
        force_n = self.goal.normal_force_n
        try:
            plan = self.mppi.plan(lambda A: eq3.rollout_cost(self.model, state, T_world_ee, to_ee(A), goals, rc.cost,
                                                             self.workspace, full=force_n is not None,
                                                             max_step_m=self.max_step_m, goal_force_n=force_n)[0])
        except CostNotFinite:
            raise Stop(FAULT.FAULT_MODEL_NOT_FINITE, f"{self.model.name}: no usable action sequence (every sample's "
                       "predictions are non-finite or its targets leave the workspace)", "model not finite") from None
        sequence = to_ee(plan.sequence)
        costs, roll, world = eq3.rollout_cost(self.model, state, T_world_ee, sequence[None], goals, rc.cost,
                                              goal_force_n=force_n)
        if not np.isfinite(costs[0]):
            raise Stop(FAULT.FAULT_MODEL_NOT_FINITE, f"{self.model.name} predicted non-finite features for the "
                       "chosen actions", "model not finite")
        action = sequence[0]
        if rc.wrench_compensation and np.all(np.isfinite(roll.wrench[0, 0])):
            action = action + eq3.wrench_compensation(history[-1], roll.wrench[0, 0], self.cfg.cell.arm.stiffness())
            bound = np.asarray(rc.mppi.action_max)
            action = to_ee(np.clip(se3.action_at_point(action, pivot), -bound, bound))
        return Planned(action, plan, roll, world, now, now_world,
                       1000.0 * (time.perf_counter() - t0),
                       (cloud_ee, history, T_world_ee, goals, warm_start, pivot, self.line_offset, sequence[0]),
                       stalled)

    def anchor_line(self, now, T_world_ee: np.ndarray) -> None:
        """runtime.model.line_anchor = approach: at the first plan, right after the approach pressed the blade flat on
        the first goal line, every line the model gives from here on is moved by the offset between its contact and
        the tool geometry's there (ecs_runtime/model/anchor.py). Without contact in either, nothing is moved."""
        self.line_offset = np.zeros(3)
        if self.rc.model.line_anchor != "approach":  # (the rigid model is the geometry: its offset is zero)
            return
        geometry = self.geometry.current(T_world_ee)
        if not (now.probability >= self.rc.cost.psi and geometry.probability > 0):
            log.warning("line anchor: no contact at the approach (p(contact) %.2f, geometry %s); the model's lines "
                        "stay as they are", now.probability, "touching" if geometry.probability else "clear")
            return
        try:
            self.line_offset = line_offset(now.line_ee, geometry.line_ee, self.rc.model.line_anchor_max_m)
        except AnchorRefused as exc:
            raise Stop(FAULT.FAULT_MODEL_NOT_FINITE, f"line anchor: {exc}", "model refused") from None
        self.model = AnchoredModel(self.learned, self.line_offset, self.half_width_m)
        log.info("line anchor: the model's lines move by %s mm (EE frame)", np.round(1e3 * self.line_offset, 1))

    def move_pivot(self, now) -> np.ndarray:
        """The point MPPI's samples turn about this action (runtime.mppi.pivot), EE coordinates; the warm start is
        re-expressed about it, so the sequence it holds stays the same motion. Below p(contact) = psi the pivot stays."""
        pivot = self.pivot
        if self.rc.mppi.pivot == "contact" and now.probability >= self.rc.cost.psi:
            pivot = np.asarray(now.line_ee, float).mean(axis=0)
        self.mppi.mean = se3.action_at_point(se3.action_about_point(self.mppi.mean, self.pivot), pivot)
        self.pivot = pivot
        return pivot

    def commit(self, index: int, planned: Planned):
        """Publishes, records and follows the plan about to be executed; -> (action, planning ms, cost)."""
        p = planned
        self.publish_contact(channels.CONTACT_PREDICTED, ecs_lcm.contact_state_t.SOURCE_PREDICTED, self.model.name,
                             index, [float(p.now.probability)] + list(p.roll.probability[0]),
                             [p.now_world] + list(p.world[0]), [p.now.wrench] + list(p.roll.wrench[0]))
        tracked = self.goal_line_index()
        last = len(self.track) - 1
        if self.rc.goal_advance == "predicted" or (
                self.goal_index == last and line_distance(p.now_world, self.track[last]) < self.goal.epsilon_m):
            self.advance_goal(p.world[0, 0], len(self.track))
        self.record.add_plan(index, p.action, p.plan.cost, p.planning_ms, tracked, p.world[0, 0],
                             float(p.roll.probability[0, 0]), p.stalled)
        self.record.add_planner_input(*p.inputs)
        log.info("action %d: goal %d/%d, cost %.4f, p(contact) %.2f, planned in %.0f ms", index, tracked,
                 len(self.goal.lines) - 1, p.plan.cost, p.roll.probability[0, 0], p.planning_ms)
        return p.action, p.planning_ms, p.plan.cost

    def goal_line_index(self) -> int:
        """The goal file's line the planner is on its way to (len(goal.lines) once the last is reached)."""
        return int(self.track_source[self.goal_index]) if self.goal_index < len(self.track) else len(self.goal.lines)

    def advance_goal(self, line_world: np.ndarray, at_most: int) -> None:
        """The tracked goal index past every goal line_world has reached, up to at_most. runtime.goal_advance says
        which line: the one predicted after the action (the paper's rule), or the current one, which paces the
        horizon by the progress made; with the current one the last line is passed by the prediction once the
        current line is within epsilon of it too (commit), so the run ends on an action aimed at it from close by,
        not on a prediction that may over-state the motion."""
        tracked = self.goal_index
        self.goal_index = min(at_most, eq3.advance_goal(line_world, self.track, self.goal_index, self.goal.epsilon_m))
        self.actions_on_goal = 0 if self.goal_index > tracked else self.actions_on_goal + 1

    def request_stop(self, *_):
        self._stop_requested = True


def main(argv: list[str] | None = None) -> int:
    imports: list[threading.Thread] = []  # what serve() imports beside its wait for the stack
    try:
        return serve(argv, imports)
    finally:
        for thread in imports:
            thread.join()  # exiting while open3d loads would abort the process (ecs_runtime.perception)


def serve(argv: list[str] | None, imports: list[threading.Thread]) -> int:
    parser = argparse.ArgumentParser(prog=PROCESS, description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--goal", type=Path, required=True, help="goal file (goals/*.json)")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of MPPI's sampling and of the twin's noise (runtime.mppi.seed, sim.seed); on a "
                             "twin this run starts, the same goal, config and seed give the same actions")
    parser.add_argument("--attach", action="store_true",
                        help="use the ecs-sim / firmware_bridge / ecs-ft already running on the bus (they must run "
                             "this job's config: the fingerprint in their heartbeats is checked); without it a job "
                             "never adopts processes it did not start, it starts a stack of its own")
    parser.add_argument("--record-view", action="store_true",
                        help="write the run's Rerun recording, view.rrd, into its folder (the [view] extra; "
                             "made from run.lcmlog once the run has ended, so it costs the loop nothing)")
    add_config_args(parser)
    args = parser.parse_args(argv)
    if args.seed is not None:
        args.overrides = list(args.overrides) + [f"runtime.mppi.seed={args.seed}"]
    config = config_from_args(args, EcsConfig, PROCESS)
    if args.seed is not None and config.sim is not None:  # the twin's noise too, so a seeded run repeats
        args.overrides.append(f"sim.seed={args.seed}")
        config = config_from_args(args, EcsConfig, PROCESS)
    config_path = args.config or default_config_path()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    rc = config.runtime

    def refuse(message: str) -> int:
        print(f"{PROCESS}: {message}", file=sys.stderr)
        return 2

    # Everything that can be checked without moving is checked before anything starts.
    if args.record_view:
        try:
            view.import_rerun()
        except view.ViewError as exc:
            return refuse(f"--record-view: {exc}")
    try:
        goal = load_goal(args.goal, GoalLimits.of(config))
        spatula_name = config.cell.tool
        spatula = load_spatula(spatula_name)
        check_goal_reachable(goal, spatula.width_m, config)
        if goal.normal_force_n is not None and rc.model.kind == "rigid":
            raise GoalError(f"goal {goal.path}: normal_force_n needs a model that predicts the wrench; the rigid "
                            "baseline (runtime.model.kind = \"rigid\") predicts none")
        model = build_model(config, config_path, spatula_name)
        camera_T = load_camera(Path(config.calibration.camera_file))
        load_ft(Path(config.calibration.ft_file), spatula.name)  # ecs-ft uses it; a wrong or missing one is caught here
    except (GoalError, ModelMetadataError, CalibrationFileError, SpatulaError) as exc:
        return refuse(str(exc))
    # open3d for the cloud and the labeler: imported while the stack is awaited and the arm moves, not beside the
    # goal's and the model's loading
    imports.append(import_early("open3d"))
    try:
        run_dir = make_run_dir(Path(rc.out_dir), goal.name, model.name)
    except OSError as exc:
        return refuse(f"cannot make a run folder in {rc.out_dir}: {exc.strerror or exc}")
    record = RunRecord(goal=goal, model=model.name, config_path=str(config_path), overrides=list(args.overrides),
                       seed=rc.mppi.seed if args.seed is None else args.seed,
                       obstacles=scene_obstacles(config, goal.scene))
    reserve = reserve_room(run_dir)
    recorder = Recorder(run_dir / "run.lcmlog")
    stop: Stop
    t0 = time.monotonic()
    twin_start = twin_end = None
    try:
        with Cell(config, config_path, args.overrides, need=("sim", "bridge", "ft"),
                  extra_overrides=[f"sim.scene={goal.scene}"] if config.sim and goal.scene != config.sim.scene else [],
                  process=PROCESS, follow=("ecs-ft",),
                  attach=args.attach, log_dir=run_dir) as cell:
            log.info("LCM bus %s; run folder %s", cell.url, run_dir)
            twin_start = cell.clock.now_s()
            runtime = Runtime(config, goal, model, cell, camera_T, spatula_name, record, recorder)
            signal.signal(signal.SIGINT, runtime.request_stop)
            signal.signal(signal.SIGTERM, runtime.request_stop)
            stop = runtime.run()
            if stop.code != FAULT.FAULT_CLEARED:
                log.warning("stopping: %s", stop.message)
            twin_end = cell.clock.now_s()
            if stop.code != FAULT.FAULT_CLEARED:
                runtime.publish_fault(stop.code, stop.message)
            runtime.publish_status(len(record.plans), float("nan"), 0.0, np.zeros(6),
                                   ecs_lcm.planner_status_t.SAFETY_OK if stop.code == FAULT.FAULT_CLEARED
                                   else ecs_lcm.planner_status_t.SAFETY_FAULT, f"{stop.reason}: {stop.message}")
            try:  # with a process of the stack gone, time may not run: say it, do not wait for it
                runtime.arm.disarm(wait=stop.reason != "process died")
            except Exception:  # the bridge may be gone; the hold at the last target is the bridge's job
                pass
            # Let time run on without us, and give our own last messages (and what is queued) a moment to reach
            # the log.
            cell.clock.release(cell.bus)
            deadline = time.monotonic() + 0.3
            while time.monotonic() < deadline:
                handle_pending(cell.bus, 0.02)
    except CellError as exc:
        stop = Stop(FAULT.FAULT_PROCESS_DIED, str(exc), "cell")
    except ClockStalled as exc:
        stop = Stop(FAULT.FAULT_PROCESS_DIED, str(exc), "process died")
    finally:
        recorder.close()
    if recorder.error is not None:  # a run whose log is incomplete did not end well, whatever else it did
        stop = (Stop(FAULT.FAULT_PROCESS_DIED, f"the run log could not be written: {recorder.error}", "disk")
                if stop.reason == "goal reached" else
                Stop(stop.code, f"{stop.message}; the run log stopped: {recorder.error}", stop.reason))
    twin_s = None if twin_start is None or twin_end is None else twin_end - twin_start
    if reserve is not None:
        reserve.unlink(missing_ok=True)
    try:
        summary_path, picture_path = write_report(record, run_dir, stop.reason, stop.message,
                                                  time.monotonic() - t0, recorder.count, twin_s)
    except OSError as exc:
        print(f"{PROCESS}: {goal.name}: {stop.reason}; cannot write the summary in {run_dir}: "
              f"{exc.strerror or exc} (kept: what is already in {run_dir})", file=sys.stderr)
        return 1
    summary = json.loads(summary_path.read_text())
    view_text = ""
    if args.record_view:
        try:
            view.record_log(run_dir / "run.lcmlog", run_dir / "view.rrd", config, args.goal)
            view_text = f"; view {run_dir / 'view.rrd'}"
        except (view.ViewError, OSError) as exc:
            view_text = f"; view not written: {exc}"
    iou = summary.get("iou")
    iou_text = f"IoU {iou:.3f}" if iou is not None else "IoU n/a"
    ok = stop.reason == "goal reached"
    line = (f"{PROCESS}: {goal.name}: {'done' if ok else 'stopped: ' + stop.message}; {len(record.plans)} actions, "
            f"{iou_text}; summary {summary_path}; picture {picture_path or 'not written'}{view_text}")
    print(line, file=sys.stdout if ok else sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
