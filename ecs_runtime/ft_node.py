"""ecs-ft: raw wrench (ECS_WRENCH_RAW, from the bridge) -> filtered, gravity-compensated wrench in the EE frame
(ECS_WRENCH_FILTERED) at ft_node.publish_rate_hz. Needs the F/T calibration file (`ecs-calibrate ft`) and a fresh
EE orientation (ECS_ROBOT_STATE); without one it publishes nothing and says so in its heartbeat.

Sample times are the raw samples' stamps (twin time on the twin). On the twin it holds the clock one period at a time,
so everything it filters up to a twin time is out before the twin passes it."""
from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

from ecs_runtime import channels, ecs_lcm, se3
from ecs_runtime.bus import BusError, open_bus
from ecs_runtime.clock import ClockStalled, WallClock, clock_for
from ecs_runtime.mirror import BusMirror
from ecs_runtime.calibration.files import CalibrationFileError, load_ft
from ecs_runtime.config import EcsConfig, FtNodeConfig, add_config_args, config_fingerprint, config_from_args
from ecs_runtime.ft_filter import FtCalibration, FtPipeline, WrenchFilter
from ecs_runtime.spatula import SpatulaError, load_spatula


def make_pipeline(cfg: FtNodeConfig, calib: FtCalibration, sensor_in_ee_m) -> FtPipeline:
    """The one F/T pipeline, shared by ecs-ft and the in-process data collection (sensor_in_ee_m: the cell's)."""
    wf = WrenchFilter([cfg.process_std_force_n] * 3 + [cfg.process_std_torque_nm] * 3,
                      [cfg.measurement_std_force_n] * 3 + [cfg.measurement_std_torque_nm] * 3,
                      cfg.spike_gate_sigma, cfg.spike_max_consecutive)
    return FtPipeline(wf, calib, sensor_in_ee_m, int(round(1e6 / cfg.publish_rate_hz)))


log = logging.getLogger("ecs-ft")


class FtNode:
    def __init__(self, cfg: FtNodeConfig, sensor_in_ee_m, calib: FtCalibration, bus, clock=None,
                 fingerprint: str = ""):
        self.fingerprint = fingerprint  # config_fingerprint of what it was started with, in its heartbeat
        self.cfg, self.bus = cfg, bus
        self.clock = clock or WallClock()
        self.pipeline = make_pipeline(cfg, calib, sensor_in_ee_m)
        self.unusable = 0  # raw records taken off the bus but not filtered: sensor not OK, or not finite
        self.published = 0
        self.stale = False
        # The bridge's readings and states of this clock's present only: a replayed log's raw wrenches would run
        # through the filter and come out as this arm's.
        self.mirror = BusMirror(bus, self.clock, channels.MalformedReport(log))
        self.mirror.follow(channels.ROBOT_STATE)
        self.mirror.follow(channels.WRENCH_RAW, keep=self._on_raw, queue_capacity=2000)

    @property
    def rejected(self) -> int:
        """Raw records and states dropped (out of the present, out of order, malformed) or not filtered."""
        return self.mirror.dropped(channels.WRENCH_RAW) + self.mirror.dropped(channels.ROBOT_STATE) + self.unusable

    def _on_raw(self, received):
        msg = received.msg
        if msg.sensor_status != ecs_lcm.wrench_t.SENSOR_OK:
            self.unusable += 1
            return
        raw = np.array(list(msg.force_n) + list(msg.torque_nm))
        state = self.mirror.latest(channels.ROBOT_STATE)  # its stamp: the bridge stamps it and the records alike
        self.stale = state is None or (msg.utime - state.utime) * 1e-6 > self.cfg.robot_state_timeout_s
        self.R_base_ee = None if state is None else se3.quat_to_matrix(state.ee_quaternion_wxyz)
        try:
            out = self.pipeline.push(msg.utime, raw, None if self.stale else self.R_base_ee)
        except ValueError:  # NaN from the sensor: counted, never filtered in
            self.unusable += 1
            return
        if out is None:
            return
        filtered = ecs_lcm.wrench_t()
        filtered.utime, filtered.kind, filtered.frame = msg.utime, filtered.KIND_FILTERED, "ee"
        filtered.force_n, filtered.torque_nm = list(out[:3]), list(out[3:])
        filtered.rdt_sequence, filtered.ft_sequence = msg.rdt_sequence, msg.ft_sequence
        filtered.status_word, filtered.num_lost, filtered.sensor_status = msg.status_word, msg.num_lost, 0
        self.bus.publish(channels.WRENCH_FILTERED, filtered.encode())
        self.published += 1

    def heartbeat(self, seq: int):
        msg = ecs_lcm.heartbeat_t()
        msg.utime, msg.process, msg.pid, msg.seq = self.clock.now_utime(), "ecs-ft", os.getpid(), seq
        msg.state = msg.STATE_DEGRADED if self.stale else msg.STATE_RUNNING
        msg.config_sha256 = self.fingerprint
        msg.detail = (f"published {self.published}, rejected {self.rejected}, spikes {self.pipeline.filter.rejected}"
                      + ("; no fresh EE orientation" if self.stale else ""))
        self.bus.publish(channels.HEARTBEAT, msg.encode())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="ecs-ft", description=__doc__)
    add_config_args(parser)
    args = parser.parse_args(argv)
    config = config_from_args(args, EcsConfig, "ecs-ft")
    try:
        calib = load_ft(Path(config.calibration.ft_file), load_spatula(config.cell.tool).name)
        bus = open_bus(config.lcm.url)
    except (CalibrationFileError, SpatulaError, BusError) as exc:
        print(f"ecs-ft: {exc}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    clock = clock_for(config, bus, "ecs-ft")
    node = FtNode(config.ft_node, config.cell.sensor_in_ee_m(), calib, bus, clock,
                  config_fingerprint(args.config, args.overrides))
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    run(node, clock, bus, lambda: bool(stop), 1.0 / config.heartbeat.rate_hz)
    clock.release(bus)
    return 0


def run(node: FtNode, clock, bus, stopped, heartbeat_period_s: float = 1.0) -> None:
    """Filters until stopped(); one heartbeat per heartbeat_period_s of the clock. A stalled twin is waited out, not
    a fault of ours: the twin and the job name who stopped."""
    seq, next_beat, stalled, last_wall = 0, None, None, time.monotonic()
    while not stopped():
        try:
            if next_beat is None:
                clock.start(bus)
                next_beat = clock.now_s()
            # Each period of the clock, and each period of wall time when twin time runs slower: ">= the rate"
            if clock.now_s() >= next_beat or time.monotonic() - last_wall >= heartbeat_period_s:
                seq += 1
                node.heartbeat(seq)
                next_beat, last_wall = clock.now_s() + heartbeat_period_s, time.monotonic()
            clock.step(bus)
        except ClockStalled as exc:
            # Held at time 0 until the job starts is no stall worth a word.
            if str(exc) != stalled and "start held" not in str(exc):
                log.warning("waiting: %s", exc)
            stalled = str(exc)
            seq += 1
            node.heartbeat(seq)
            continue
        if stalled is not None and "start held" not in stalled:
            log.info("twin time runs again")
        stalled = None


if __name__ == "__main__":
    sys.exit(main())
