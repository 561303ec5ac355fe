"""ecs-sim: the twin as a process that speaks what the hardware speaks, and owns time.

  - Time: twin time is simulated time, from the wall clock at start on (utime of every message it sends). The twin
    steps in 1 ms control ticks in lockstep with the bridge (each arm state is answered by one setpoint before the
    next tick, as libfranka's FCI), never past a holder's twin_hold_t, and at most sim.realtime_factor x wall time
    (0: as fast as that allows). twin_clock_t on ECS_TWIN_CLOCK every 1/sim.clock_rate_hz. A slow host pauses the
    world; a bridge that stops answering and shows no sign of running for sim.liveness_timeout_s of wall time (or
    runs silent for sim.busy_timeout_s: ecs_runtime/liveness.py) is named in a fault.

  - F/T: an emulated ATI NetFT box (RDT over UDP on 127.0.0.1, sim.ft.rdt_port), one record per sensor sample, and
    its configuration page with the calibration (HTTP, sim.ft.http_port).
  - Camera: point_cloud_t on ECS_CAMERA_CLOUD at sim.camera.rate_hz, optical frame, capture time in utime; and one
    frame at the next tick for each camera_request_t on ECS_CAMERA_REQUEST.
  - Scanner: one world-frame cloud on ECS_SCANNER_CLOUD per scan_request_t on ECS_SCANNER_REQUEST (its ROI only,
    when it names one).
  - Scene: twin_scene_t on ECS_TWIN_SCENE with each camera frame (scrape scores, obstacle contact; evaluation only).
  - Arm: arm_state_t on ECS_TWIN_ARM_STATE every control tick; the bridge answers with arm_setpoint_t on
    ECS_TWIN_ARM_SETPOINT. Without setpoints the arm holds its last one.
  - Ground truth (evaluation only): contact_state_t on ECS_TWIN_CONTACT_TRUTH with each camera cloud.

Malformed or foreign messages are dropped and counted; the first on a channel, then at most one a second, is a
fault_t (FAULT_BAD_MESSAGE, warning) naming the channel. The process keeps running.
"""
from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import time

import numpy as np

from ecs_runtime import channels, ecs_lcm
from ecs_runtime.bus import BusError, open_bus
from ecs_runtime.clock import SilenceTimer, handle_pending
from ecs_runtime.liveness import ProcessWatch
from ecs_runtime.config import EcsConfig, add_config_args, config_fingerprint, config_from_args
from ecs_twin.netft import NetFtEmulator
from ecs_runtime.spatula import SpatulaError
from ecs_twin.twin import Twin, TwinError
from ecs_runtime.messages import cloud_message

log = logging.getLogger("ecs-sim")
CONTROL_PERIOD_S = 0.001  # the Panda's 1 kHz control tick
CONTROL_PERIOD_US = 1000
# A setpoint stamped further than this from the tick it answers is not the bridge's answer (a replayed log, say).
LINK_TIMEOUT_S = 0.1
# While the world is paused, the tick's state, the clock and (each second) the heartbeat are repeated this often
# (wall time), so the others can tell a paused twin from a gone one.
KEEPALIVE_S = 0.05
# A holder of the clock that says nothing for this long (wall) and shows no sign of running is gone: a planner
# computing is silent meanwhile. One that runs on silent has sim.busy_timeout_s.
HOLD_LAPSE_S = 10.0


class Holder:
    def __init__(self, name: str, pid: int, until_utime: int, owner: bool, now_wall: float):
        self.name, self.until_utime, self.owner = name, until_utime, owner
        self.silence = SilenceTimer()
        self.silence.heard(now_wall)
        self.watch = ProcessWatch(name)
        self.watch.set_pid(pid)

    def heard(self, now_wall: float) -> None:
        self.silence.heard(now_wall)
        self.watch.quiet()


class SimProcess:
    """The twin on the bus. Twin time is the simulated time from `epoch_utime` (the wall clock at start) on."""

    def __init__(self, config: EcsConfig, bus, netft_port: int | None = None, wall=time.monotonic,
                 fingerprint: str = ""):
        self.cfg = config.sim
        self.heartbeat_period_s = 1.0 / config.heartbeat.rate_hz
        self.fingerprint = fingerprint  # config_fingerprint of what it was started with, in its heartbeat
        self.bus = bus
        self.wall = wall
        # The box first: the bridge reads its configuration page while the twin still loads. A test's netft_port
        # (0: any free one) takes any free port for the page too.
        self.netft = NetFtEmulator(self.cfg.ft.rdt_port if netft_port is None else netft_port,
                                   self.cfg.ft.counts_per_force, self.cfg.ft.counts_per_torque,
                                   http_port=self.cfg.ft.http_port if netft_port is None else 0,
                                   product_name=self.cfg.ft.product_name)
        try:
            self.twin = Twin(config)
        except BaseException:
            self.netft.close()
            raise
        self.epoch_utime = time.time_ns() // 1000
        self.tick = 0
        self.clock_every = int(round(1.0 / (self.cfg.clock_rate_hz * CONTROL_PERIOD_S)))
        self.malformed = channels.MalformedReport(log, lambda message: self._publish_fault(
            ecs_lcm.fault_t.FAULT_BAD_MESSAGE, ecs_lcm.fault_t.SEVERITY_WARNING, message), wall=wall)
        self.rejected = self.malformed.counts
        self.setpoint_seq = -1
        self.setpoint_gaps = 0
        self.answered_tick = -1
        self.bridge_coupled = False
        self.bridge_faults = 0
        self.holders: dict[tuple[str, int], Holder] = {}
        self.lapsed_holds = 0
        self.claimed = not self.cfg.start_held
        self.waited_s = {"firmware_bridge": 0.0, "holders": 0.0}
        self.scan_requests: list[ecs_lcm.scan_request_t] = []
        self.camera_requested = False
        self.obstacle_touched = False
        self.camera_seq = 0
        self.heartbeat_seq = 0
        self.last_heartbeat_wall = -1e9
        self._stop = False
        self._deadline = None  # run()'s end in wall time, if it has one
        self.bus.subscribe(channels.TWIN_ARM_SETPOINT, self._on_setpoint)
        self.bus.subscribe(channels.SCANNER_REQUEST, self._on_scan_request)
        self.bus.subscribe(channels.CAMERA_REQUEST, self._on_camera_request)
        self.bus.subscribe(channels.TWIN_HOLD, self._on_hold).set_queue_capacity(1000)
        self.bridge_watch = ProcessWatch("firmware_bridge")
        self.bus.subscribe(channels.HEARTBEAT, self._on_heartbeat)

    def utime(self, tick: int | None = None) -> int:
        return self.epoch_utime + (self.tick if tick is None else tick) * CONTROL_PERIOD_US

    def _reject(self, channel: str, why: str) -> None:
        self.malformed(channel, why)

    def _on_setpoint(self, channel: str, data: bytes) -> None:
        try:
            msg = channels.decode_as(ecs_lcm.arm_setpoint_t, data, channel)
            q = np.asarray(msg.quaternion_wxyz, float)
            p = np.asarray(msg.position_m, float)
            if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-3):
                raise ValueError("non-finite position or non-unit quaternion")
            # The Panda's link is not LCM, so nothing replayed from a log can reach it; here it could, so the
            # twin drops setpoints that do not answer a tick of this twin.
            age_s = (self.utime() - msg.utime) * 1e-6
            if msg.utime != self.utime(msg.tick) or abs(age_s) > LINK_TIMEOUT_S or msg.tick > self.tick:
                raise ValueError(f"not an answer to this twin's tick (tick {msg.tick} stamped {msg.utime}, "
                                 f"{age_s * 1e3:.0f} ms from tick {self.tick})")
        except ValueError as exc:
            self._reject(channel, str(exc))
            return
        if self.bridge_coupled and msg.tick != self.tick:
            return  # a repeated answer to an earlier tick
        if self.bridge_coupled and self.answered_tick == self.tick:
            return  # the same answer again (the bridge re-answers a repeated state)
        if self.setpoint_seq >= 0 and msg.seq != self.setpoint_seq + 1:
            self.setpoint_gaps += 1
        self.setpoint_seq = msg.seq
        self.twin._set_setpoint_pq(p, q / np.linalg.norm(q))
        self.answered_tick = self.tick
        if not self.bridge_coupled:
            log.info("firmware_bridge answers: lockstep from tick %d", self.tick)
        self.bridge_coupled = True

    def _on_scan_request(self, channel: str, data: bytes) -> None:
        try:
            msg = channels.decode_as(ecs_lcm.scan_request_t, data, channel)
            # A scan costs a quarter second of CPU: one asked for in another twin's time (a replayed log) is not.
            if abs(msg.utime - self.utime()) > 1_000_000:
                raise ValueError(f"scan request stamped {msg.utime}, not a recent instant of this twin "
                                 f"({self.utime()})")
        except ValueError as exc:
            self._reject(channel, str(exc))
            return
        self.scan_requests.append(msg)

    def _on_camera_request(self, channel: str, data: bytes) -> None:
        try:
            msg = channels.decode_as(ecs_lcm.camera_request_t, data, channel)
            if abs(msg.utime - self.utime()) > 1_000_000:  # a render is not free either: as for scans
                raise ValueError(f"camera request stamped {msg.utime}, not a recent instant of this twin "
                                 f"({self.utime()})")
        except ValueError as exc:
            self._reject(channel, str(exc))
            return
        self.camera_requested = self.cfg.camera.answers_requests

    def _on_heartbeat(self, channel: str, data: bytes) -> None:
        try:
            msg = channels.decode_as(ecs_lcm.heartbeat_t, data, channel)
        except ValueError as exc:
            self._reject(channel, str(exc))
            return
        # The bridge stamps its heartbeat in this twin's time; a replayed log's heartbeats are not of it.
        if msg.process == "firmware_bridge" and abs(msg.utime - self.utime()) <= 1_000_000:
            self.bridge_watch.set_pid(msg.pid)

    def _on_hold(self, channel: str, data: bytes) -> None:
        try:
            msg = channels.decode_as(ecs_lcm.twin_hold_t, data, channel)
        except ValueError as exc:
            self._reject(channel, str(exc))
            return
        # A holder has handled messages up to a recent instant of this twin's time; anything else (a log replayed
        # onto the bus, say) is not a holder.
        if not self.utime() - 1_000_000 <= msg.utime <= self.utime():
            self._reject(channel, f"hold handled up to {msg.utime}, not a recent instant of this twin "
                                  f"({self.utime()})")
            return
        key = (msg.process, msg.pid)
        if msg.until_utime == msg.RELEASE:
            if self.holders.pop(key, None) is not None:
                log.info("%s (pid %d) released the clock", msg.process, msg.pid)
            return
        holder = self.holders.get(key)
        if holder is None:
            holder = self.holders[key] = Holder(msg.process, msg.pid, msg.until_utime, msg.owner, self.wall())
            log.info("%s (pid %d) holds the clock%s", msg.process, msg.pid, " (the job's owner)" if msg.owner else "")
        holder.until_utime = max(holder.until_utime, msg.until_utime)
        holder.heard(self.wall())
        if msg.owner and not self.claimed:
            self.claimed = True
            log.info("time starts: %s owns the run", msg.process)

    def held_until(self) -> int:
        if not self.claimed:
            return self.utime(0)
        return min((h.until_utime for h in self.holders.values()), default=2**63 - 1)

    # -- messages of one tick
    def _arm_state(self) -> ecs_lcm.arm_state_t:
        tw = self.twin
        msg = ecs_lcm.arm_state_t()
        msg.utime, msg.sim_time_s, msg.tick = self.utime(), self.tick * CONTROL_PERIOD_S, self.tick
        msg.last_setpoint_seq = self.setpoint_seq
        msg.ee_position_m = list(tw.data.xpos[tw.ee_body])
        msg.ee_quaternion_wxyz = list(tw.data.xquat[tw.ee_body])
        msg.ee_twist = list(tw.ee_twist())
        msg.robot_mode = ecs_lcm.robot_state_t.MODE_MOVE if self.bridge_coupled else ecs_lcm.robot_state_t.MODE_IDLE
        return msg

    def _publish_clock(self, waiting_for: str = "") -> None:
        msg = ecs_lcm.twin_clock_t()
        msg.utime, msg.sim_time_s, msg.tick = self.utime(), self.tick * CONTROL_PERIOD_S, self.tick
        msg.wall_utime, msg.waiting_for = time.time_ns() // 1000, waiting_for
        self.bus.publish(channels.TWIN_CLOCK, msg.encode())

    def _publish_camera(self) -> None:
        utime = self.utime()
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
        msg.utime, msg.scene, msg.spatula = self.utime(), tw.scene, tw.spatula.name
        msg.has_target = tw.paste is not None
        if msg.has_target:
            removed = tw.material_removed()
            msg.mass_removed_pct, msg.footprint_removed_pct = removed["mass_removed_pct"], removed["footprint_removed_pct"]
            mask, paste = tw.material_mask(), tw.paste
            msg.mask_rows, msg.mask_cols = mask.shape
            msg.mask_origin_m, msg.mask_cell_m = [float(v) for v in paste.origin_m], float(paste.cell_m)
            msg.mask = np.packbits(mask).tobytes()
            msg.footprint = np.packbits(paste.footprint0).tobytes()
            msg.num_mask_bytes, msg.num_footprint_bytes = len(msg.mask), len(msg.footprint)
            self.obstacle_touched |= tw.obstacle_touches > 0
            msg.obstacle_peak_force_n = tw.obstacle_peak_force_n
        msg.obstacle_contacts, msg.obstacle_touched = obstacle_contacts, self.obstacle_touched
        self.bus.publish(channels.TWIN_SCENE, msg.encode())

    def _publish_heartbeat(self) -> None:
        self.heartbeat_seq += 1
        self.last_heartbeat_wall = self.wall()
        msg = ecs_lcm.heartbeat_t()
        msg.utime, msg.process, msg.pid, msg.seq = self.utime(), "ecs-sim", os.getpid(), self.heartbeat_seq
        msg.state, msg.config_sha256 = msg.STATE_RUNNING, self.fingerprint
        msg.detail = (f"twin time {self.tick * CONTROL_PERIOD_S:.1f} s; rejected {sum(self.rejected.values())}; "
                      f"holders {', '.join(sorted(h.name for h in self.holders.values())) or 'none'}")
        self.bus.publish(channels.HEARTBEAT, msg.encode())

    def _publish_fault(self, code: int, severity: int, message: str) -> None:
        msg = ecs_lcm.fault_t()
        msg.utime, msg.source, msg.code, msg.severity, msg.latched = self.utime(), "ecs-sim", code, severity, False
        msg.message = message
        self.bus.publish(channels.FAULT, msg.encode())
        (log.error if severity == msg.SEVERITY_ERROR else log.warning)("%s", message)

    # -- waiting: the world pauses, nothing faults; a process that is gone is named
    def _serve_scans(self) -> None:
        """Scans of the world as it stands at this tick: served at each tick and while the twin waits, so a job
        that asks and then thinks while holding the clock (the runtime plans) finds the scan there."""
        while self.scan_requests:
            request = self.scan_requests.pop(0)
            box = (np.array(request.roi_min_m), np.array(request.roi_max_m)) if request.use_roi else None
            self.bus.publish(channels.SCANNER_CLOUD, cloud_message(
                self.twin.scan(box), request.request_id, ecs_lcm.point_cloud_t.SOURCE_SCANNER, "base",
                self.utime()).encode())

    def _wait(self, done, waiting_for, on_silence, until_wall: float | None = None) -> float:
        """Handles messages until done() (or until_wall), repeating this tick's state and clock meanwhile;
        on_silence(now_wall) runs the watchdogs. Returns the wall time waited."""
        start = last_keepalive = self.wall()
        if self._deadline is not None:
            until_wall = self._deadline if until_wall is None else min(until_wall, self._deadline)
        while not done() and not self._stop:
            now = self.wall()
            if until_wall is not None and now >= until_wall:
                break
            timeout = KEEPALIVE_S if until_wall is None else min(KEEPALIVE_S, until_wall - now)
            handle_pending(self.bus, max(0.0, min(timeout, 0.01)))
            self._serve_scans()
            now = self.wall()
            if now - last_keepalive >= KEEPALIVE_S:
                last_keepalive = now
                self.bus.publish(channels.TWIN_ARM_STATE, self._arm_state().encode())
                self._publish_clock(waiting_for())
                if now - self.last_heartbeat_wall >= 1.0:
                    self._publish_heartbeat()
            if on_silence is not None and on_silence(now):
                break
        return self.wall() - start

    def _wait_for_bridge(self) -> None:
        silence = SilenceTimer()
        silence.heard(self.wall())
        watch = self.bridge_watch
        watch.quiet()

        def gone(now):
            silent_s = silence.check(now)
            why = watch.judge(silent_s, self.cfg.liveness_timeout_s, self.cfg.busy_timeout_s)
            if why is None:
                return False
            self.bridge_coupled = False
            self.bridge_faults += 1
            self._publish_fault(ecs_lcm.fault_t.FAULT_PROCESS_DIED, ecs_lcm.fault_t.SEVERITY_ERROR,
                                f"firmware_bridge stopped answering the arm link: no setpoint for tick {self.tick} "
                                f"in {silent_s:.1f} s of wall time ({why}); the arm holds its last setpoint and "
                                "the twin runs on")
            return True
        self.waited_s["firmware_bridge"] += self._wait(lambda: self.answered_tick >= self.tick,
                                                       lambda: "firmware_bridge", gone)

    def _wait_for_holders(self) -> None:
        next_utime = self.utime(self.tick + 1)

        def blocking():
            return [h for h in self.holders.values() if h.until_utime < next_utime]

        def waiting_for():
            if not self.claimed:
                return "the job's owner (start held)"
            return ", ".join(sorted({h.name for h in blocking()}))

        def lapse(now):
            for key, holder in list(self.holders.items()):
                if holder.until_utime >= next_utime:
                    continue
                silent_s = holder.silence.check(now)
                why = holder.watch.judge(silent_s, HOLD_LAPSE_S, max(HOLD_LAPSE_S, self.cfg.busy_timeout_s))
                if why is not None:
                    del self.holders[key]
                    self.lapsed_holds += 1
                    self._publish_fault(ecs_lcm.fault_t.FAULT_PROCESS_DIED, ecs_lcm.fault_t.SEVERITY_WARNING,
                                        f"{holder.name} (pid {key[1]}) held the twin's clock and said nothing for "
                                        f"{silent_s:.0f} s of wall time ({why}): its hold lapsed, time runs on")
            return False
        self.waited_s["holders"] += self._wait(lambda: self.held_until() >= next_utime, waiting_for, lapse)

    def run(self, duration_s: float | None = None, paced: bool = True, sim_duration_s: float | None = None) -> dict:
        """Steps physics in 1 ms control ticks, in lockstep with the bridge once it answers, never past a holder's
        hold, and (when paced) no faster than sim.realtime_factor x wall time.

        Stops after duration_s of wall time or sim_duration_s of simulated time, whichever comes first."""
        tw, cfg = self.twin, self.cfg
        steps_per_tick = max(1, int(round(CONTROL_PERIOD_S / cfg.timestep_s)))
        ft_every = max(1, int(round(1.0 / (cfg.ft.rdt_rate_hz * CONTROL_PERIOD_S))))
        cam_every = max(1, int(round(1.0 / (cfg.camera.rate_hz * CONTROL_PERIOD_S))))
        hb_every = max(1, int(round(self.heartbeat_period_s / CONTROL_PERIOD_S)))
        factor = cfg.realtime_factor if paced else 0.0
        start_wall, start_tick = self.wall(), self.tick
        pace_wall, pace_tick = start_wall, self.tick
        self._stop = False
        self._deadline = None if duration_s is None else start_wall + duration_s
        while not self._stop:
            if self._deadline is not None and self.wall() >= self._deadline:
                break
            # This tick's outputs: the F/T record first, then the state the bridge answers.
            self.netft.poll()
            if self.tick > 0 and self.tick % ft_every == 0:
                self.netft.publish(tw.ft_reading())
            self.bus.publish(channels.TWIN_ARM_STATE, self._arm_state().encode())
            if (self.tick > 0 and self.tick % cam_every == 0) or self.camera_requested:
                self.camera_requested = False
                self._publish_camera()
            self._serve_scans()
            # Each period of twin time, and each period of wall time when twin time runs slower: ">= heartbeat.rate_hz"
            if self.tick % hb_every == 0 or self.wall() - self.last_heartbeat_wall >= self.heartbeat_period_s:
                self._publish_heartbeat()
            if self.bridge_coupled:
                self._wait_for_bridge()
                if self.bridge_coupled and self.answered_tick < self.tick:
                    break  # stopped or out of time while waiting
            else:
                handle_pending(self.bus, 0.0)
            # The clock comes after the bridge's answer: everything stamped up to it has been sent.
            if self.tick % self.clock_every == 0:
                self._publish_clock()
            if sim_duration_s is not None and (self.tick - start_tick) * CONTROL_PERIOD_S >= sim_duration_s - 1e-9:
                break
            self._wait_for_holders()
            if self.held_until() < self.utime(self.tick + 1):
                break  # stopped or out of time while held
            if factor > 0:
                due = pace_wall + (self.tick + 1 - pace_tick) * CONTROL_PERIOD_S / factor
                now = self.wall()
                if now > due + 0.1:  # behind after a stall: carry on from here, no burst to catch up
                    pace_wall, pace_tick = now, self.tick + 1
                elif now < due:
                    self._wait(lambda: False, lambda: "", None, until_wall=due)
                    if self._stop:
                        break
            tw.physics_step(steps_per_tick)
            self.tick += 1
        wall = self.wall() - start_wall
        sim_s = (self.tick - start_tick) * CONTROL_PERIOD_S
        return {"wall_s": wall, "sim_s": sim_s, "realtime_factor": sim_s / wall if wall > 0 else 0.0,
                "rdt_records": self.netft.rdt_sequence, "camera_clouds": self.camera_seq,
                "rejected": dict(self.rejected), "setpoint_gaps": self.setpoint_gaps,
                "bridge_faults": self.bridge_faults, "lapsed_holds": self.lapsed_holds,
                "waited_for_bridge_s": round(self.waited_s["firmware_bridge"], 3),
                "waited_for_holders_s": round(self.waited_s["holders"], 3)}

    def stop(self, *_):
        self._stop = True

    def close(self):
        self.netft.close()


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
        sim = SimProcess(config, bus, fingerprint=config_fingerprint(args.config, args.overrides))
    except (BusError, SpatulaError, TwinError, OSError) as exc:
        print(f"ecs-sim: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGINT, sim.stop)
    signal.signal(signal.SIGTERM, sim.stop)
    log.info("running: spatula %s, scene %s, NetFT on 127.0.0.1:%d, twin time from %d us, real-time factor %s%s",
             sim.twin.spatula.name, sim.twin.scene, sim.netft.port, sim.epoch_utime,
             config.sim.realtime_factor or "0 (as fast as the lockstep allows)",
             "; held at 0 until the job's owner holds the clock" if config.sim.start_held else "")
    stats = sim.run(args.duration_s)
    sim.close()
    log.info("stopped: %s", stats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
