"""ecs-sim: the twin as a real-time process that speaks what the hardware speaks.

  - F/T: an emulated ATI NetFT box (RDT over UDP on 127.0.0.1, sim.ft.rdt_port), one record per sensor sample.
  - Camera: point_cloud_t on ECS_CAMERA_CLOUD at sim.camera.rate_hz, optical frame, capture time in utime.
  - Scanner: one world-frame cloud on ECS_SCANNER_CLOUD per scan_request_t on ECS_SCANNER_REQUEST (its ROI only,
    when it names one).
  - Scene: twin_scene_t on ECS_TWIN_SCENE with each camera frame (scrape scores, obstacle contact; evaluation only).
  - Arm: the bridge sends arm_setpoint_t on ECS_TWIN_ARM_SETPOINT; ecs-sim answers arm_state_t on
    ECS_TWIN_ARM_STATE every control tick. Without setpoints the arm holds its last one.
  - Ground truth (evaluation only): contact_state_t on ECS_TWIN_CONTACT_TRUTH with each camera cloud.

Malformed messages are counted, logged once per channel and dropped; the process keeps running.
"""
from __future__ import annotations

import argparse
import logging
import os
import select
import signal
import sys
import time

import numpy as np

from ecs_runtime import channels, ecs_lcm
from ecs_runtime.bus import BusError, now_utime, open_bus
from ecs_runtime.config import EcsConfig, add_config_args, config_from_args
from ecs_runtime.sim.netft import NetFtEmulator
from ecs_runtime.spatula import SpatulaError
from ecs_runtime.sim.twin import Twin, TwinError
from ecs_runtime.messages import cloud_message

log = logging.getLogger("ecs-sim")
CONTROL_PERIOD_S = 0.001  # the Panda's 1 kHz control tick
LINK_TIMEOUT_S = 0.1



class SimProcess:
    def __init__(self, config: EcsConfig, bus, netft_port: int | None = None):
        self.cfg = config.sim
        self.bus = bus
        self.twin = Twin(self.cfg)
        self.netft = NetFtEmulator(self.cfg.ft.rdt_port if netft_port is None else netft_port,
                                   self.cfg.ft.counts_per_force, self.cfg.ft.counts_per_torque)
        self.rejected: dict[str, int] = {}
        self.setpoint_seq = -1
        self.setpoint_gaps = 0
        self.last_setpoint_wall = None
        self.scan_requests: list[ecs_lcm.scan_request_t] = []
        self.obstacle_touched = False
        self.camera_seq = 0
        self.heartbeat_seq = 0
        self.bus.subscribe(channels.TWIN_ARM_SETPOINT, self._on_setpoint)
        self.bus.subscribe(channels.SCANNER_REQUEST, self._on_scan_request)

    def _reject(self, channel: str, why: str) -> None:
        count = self.rejected.get(channel, 0) + 1
        self.rejected[channel] = count
        if count == 1:
            log.warning("rejected a message on %s: %s (further rejections are counted, not logged)", channel, why)

    def _on_setpoint(self, channel: str, data: bytes) -> None:
        try:
            msg = ecs_lcm.arm_setpoint_t.decode(data)
            q = np.asarray(msg.quaternion_wxyz, float)
            p = np.asarray(msg.position_m, float)
            if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-3):
                raise ValueError("non-finite position or non-unit quaternion")
            # The Panda's link is not LCM, so nothing replayed from a log can reach it; here it could, so the
            # twin drops setpoints that are not fresh.
            age_s = (now_utime() - msg.utime) * 1e-6
            if abs(age_s) > LINK_TIMEOUT_S:
                raise ValueError(f"stale setpoint ({age_s * 1e3:.0f} ms old)")
        except ValueError as exc:
            self._reject(channel, str(exc))
            return
        if self.setpoint_seq >= 0 and msg.seq != self.setpoint_seq + 1:
            self.setpoint_gaps += 1
        self.setpoint_seq = msg.seq
        self.twin._set_setpoint_pq(p, q / np.linalg.norm(q))
        self.last_setpoint_wall = time.monotonic()

    def _on_scan_request(self, channel: str, data: bytes) -> None:
        try:
            self.scan_requests.append(ecs_lcm.scan_request_t.decode(data))
        except ValueError as exc:
            self._reject(channel, str(exc))

    def _arm_state(self) -> ecs_lcm.arm_state_t:
        tw = self.twin
        msg = ecs_lcm.arm_state_t()
        msg.utime, msg.sim_time_s, msg.last_setpoint_seq = now_utime(), tw.data.time, self.setpoint_seq
        msg.ee_position_m = list(tw.data.xpos[tw.ee_body])
        msg.ee_quaternion_wxyz = list(tw.data.xquat[tw.ee_body])
        msg.ee_twist = list(tw.ee_twist())
        live = self.last_setpoint_wall is not None and time.monotonic() - self.last_setpoint_wall < LINK_TIMEOUT_S
        msg.robot_mode = ecs_lcm.robot_state_t.MODE_MOVE if live else ecs_lcm.robot_state_t.MODE_IDLE
        return msg

    def _publish_camera(self) -> None:
        utime = now_utime()
        points = self.twin.camera_cloud()
        self.camera_seq += 1
        self.bus.publish(channels.CAMERA_CLOUD, cloud_message(
            points, self.camera_seq, ecs_lcm.point_cloud_t.SOURCE_CAMERA, "camera", utime).encode())
        truth = self.twin.ground_truth()
        msg = ecs_lcm.contact_state_t()
        msg.utime, msg.source, msg.producer, msg.action_index = utime, msg.SOURCE_GROUND_TRUTH, "twin", -1
        msg.num_steps = 1
        msg.contact_probability = [1.0 if truth.in_contact else 0.0]
        line = truth.line_world_m if truth.line_world_m is not None else np.zeros((2, 3))
        msg.line_world_m = [list(np.asarray(line).ravel())]
        msg.wrench = [list(np.concatenate([truth.contact_force_world_n, np.zeros(3)]))]
        self.bus.publish(channels.TWIN_CONTACT_TRUTH, msg.encode())
        self.obstacle_touched |= truth.obstacle_contacts > 0
        self._publish_scene(truth.obstacle_contacts)

    def _publish_scene(self, obstacle_contacts: int) -> None:
        tw = self.twin
        msg = ecs_lcm.twin_scene_t()
        msg.utime, msg.scene, msg.spatula = now_utime(), tw.scene, tw.spatula.name
        msg.has_target = tw.scene != "empty"
        if msg.has_target:
            removed = tw.material_removed()
            msg.mass_removed_pct, msg.footprint_removed_pct = removed["mass_removed_pct"], removed["footprint_removed_pct"]
        msg.obstacle_contacts, msg.obstacle_touched = obstacle_contacts, self.obstacle_touched
        self.bus.publish(channels.TWIN_SCENE, msg.encode())

    def _publish_heartbeat(self) -> None:
        self.heartbeat_seq += 1
        msg = ecs_lcm.heartbeat_t()
        msg.utime, msg.process, msg.pid, msg.seq = now_utime(), "ecs-sim", os.getpid(), self.heartbeat_seq
        msg.state = msg.STATE_RUNNING
        msg.detail = f"sim {self.twin.data.time:.1f} s; rejected {sum(self.rejected.values())}"
        self.bus.publish(channels.HEARTBEAT, msg.encode())

    def run(self, duration_s: float | None = None, clock=time.monotonic, paced: bool = True,
            sim_duration_s: float | None = None) -> dict:
        """Steps physics in 1 ms control ticks, paced to wall time x realtime_factor (unless paced=False).

        Stops after duration_s of wall time or sim_duration_s of simulated time, whichever comes first.
        """
        tw, cfg = self.twin, self.cfg
        steps_per_tick = max(1, int(round(CONTROL_PERIOD_S / cfg.timestep_s)))
        ft_every = max(1, int(round(1.0 / (cfg.ft.rdt_rate_hz * CONTROL_PERIOD_S))))
        cam_every = max(1, int(round(1.0 / (cfg.camera.rate_hz * CONTROL_PERIOD_S))))
        hb_every = int(round(1.0 / CONTROL_PERIOD_S))
        start_wall, start_sim, tick = clock(), tw.data.time, 0
        # The bridge faults when arm state stops for bridge.arm_link_timeout_s: the longest wait is the margin.
        last_arm_state, longest_gap, gaps_over_20ms = None, 0.0, 0
        self._stop = False
        while not self._stop:
            wall = clock() - start_wall
            sim_elapsed = tw.data.time - start_sim
            if (duration_s is not None and wall >= duration_s) or \
                    (sim_duration_s is not None and sim_elapsed >= sim_duration_s - 1e-9):
                break
            if paced and sim_elapsed > wall * cfg.realtime_factor:
                # Ahead of wall time: wait for messages instead of spinning.
                ready = select.select([self.bus.fileno()], [], [], min(0.0005, sim_elapsed / cfg.realtime_factor - wall))
                if ready[0]:
                    self.bus.handle_timeout(0)
                continue
            while select.select([self.bus.fileno()], [], [], 0)[0]:
                self.bus.handle_timeout(0)
            self.netft.poll()
            tw.physics_step(steps_per_tick)
            tick += 1
            if tick % ft_every == 0:
                self.netft.publish(tw.ft_reading())
            self.bus.publish(channels.TWIN_ARM_STATE, self._arm_state().encode())
            now = clock()
            if last_arm_state is not None:
                longest_gap = max(longest_gap, now - last_arm_state)
                gaps_over_20ms += now - last_arm_state > 0.02
            last_arm_state = now
            if tick % cam_every == 0:
                self._publish_camera()
            while self.scan_requests:
                request = self.scan_requests.pop(0)
                box = (np.array(request.roi_min_m), np.array(request.roi_max_m)) if request.use_roi else None
                self.bus.publish(channels.SCANNER_CLOUD, cloud_message(
                    tw.scan(box), request.request_id, ecs_lcm.point_cloud_t.SOURCE_SCANNER, "base",
                    now_utime()).encode())
            if tick % hb_every == 1:
                self._publish_heartbeat()
        wall = clock() - start_wall
        return {"wall_s": wall, "sim_s": tw.data.time - start_sim,
                "realtime_factor": (tw.data.time - start_sim) / wall if wall > 0 else 0.0,
                "rdt_records": self.netft.rdt_sequence, "camera_clouds": self.camera_seq,
                "rejected": dict(self.rejected), "setpoint_gaps": self.setpoint_gaps,
                "longest_arm_state_gap_ms": round(longest_gap * 1e3, 1), "arm_state_gaps_over_20ms": gaps_over_20ms}

    def stop(self, *_):
        self._stop = True

    def close(self):
        self.netft.close()


def use_realtime_priority(priority: int) -> str:
    """Puts this process under SCHED_FIFO at `priority` (0: leaves it as is); says what it got.

    ecs-sim stands in for the arm's controller and the F/T box: under the default scheduler a loaded host holds
    its loop back long enough to trip the bridge's link and F/T-silence limits."""
    if priority <= 0:
        return "default scheduler (sim.realtime_priority = 0)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return (f"default scheduler: SCHED_FIFO {priority} needs root or CAP_SYS_NICE; the bridge may fault on a "
                "loaded host")
    return f"SCHED_FIFO {priority}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ecs-sim", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(parser)
    parser.add_argument("--duration-s", type=float, default=None, help="stop after this long (default: run until signalled)")
    args = parser.parse_args(argv)
    config = config_from_args(args, EcsConfig, "ecs-sim")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        bus = open_bus(config.lcm.url)
        sim = SimProcess(config, bus)
    except (BusError, SpatulaError, TwinError, OSError) as exc:
        print(f"ecs-sim: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGINT, sim.stop)
    signal.signal(signal.SIGTERM, sim.stop)
    scheduling = use_realtime_priority(config.sim.realtime_priority)
    log.info("running: spatula %s, scene %s, NetFT on 127.0.0.1:%d, %s", sim.twin.spatula.name, sim.twin.scene,
             sim.netft.port, scheduling)
    stats = sim.run(args.duration_s)
    sim.close()
    log.info("stopped: %s", stats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
