#!/usr/bin/env python3
"""Twin time under load: spurious faults per hour of twin time, and how fast the twin runs.

    .venv/bin/python tools/bench/twin_time.py [--seconds 60] [--loads 0,2,4]

For each load (busy processes beside the stack) it runs ecs-sim (realtime_factor 0, camera at 10 Hz) and
firmware_bridge on a private loopback port, arms a session and moves the arm back and forth on twin time, and counts
every ERROR fault raised after arming (target: 0 at every load). It prints the twin time covered, faults per hour of
twin time, and the real-time factor (twin seconds per wall second). Side by side in one run: compare rows, not runs.
Not a test: timings depend on the machine.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "tools" / "bench"))
sys.path.insert(0, str(REPO))

from report import Report  # noqa: E402
from bridge_harness import (Processes, Recorder, arm, free_udp_port, output, private_lcm_url,  # noqa: E402
                            start_bridge, start_sim, target, twin_utime)
from ecs_runtime import channels, ecs_lcm  # noqa: E402

F = ecs_lcm.fault_t
STACK = ["sim.realtime_factor=0", "sim.camera.rate_hz=10"]


def busy_processes(count: int) -> list[subprocess.Popen]:
    return [subprocess.Popen(["sh", "-c", "while :; do :; done"]) for _ in range(count)]


def one_run(seconds: float, load: int) -> dict:
    url, port = private_lcm_url(), free_udp_port()
    procs = Processes()
    rec = Recorder(url, channels=(channels.ROBOT_STATE, channels.FAULT, channels.TWIN_CLOCK))
    busy = []
    try:
        start_sim(procs, url, port, STACK)
        start_bridge(procs, url, port, STACK)
        rec.wait_for(lambda: (s := rec.latest(channels.ROBOT_STATE)) is not None
                     and s.robot_mode == ecs_lcm.robot_state_t.MODE_MOVE, 30.0, "the twin")
        time.sleep(0.3)
        arm(rec, 77)
        armed_utime = twin_utime(rec)
        home = np.array(rec.latest(channels.ROBOT_STATE).ee_position_m)
        q = list(rec.latest(channels.ROBOT_STATE).ee_quaternion_wxyz)
        busy = busy_processes(load)
        start_wall, start_clock = time.monotonic(), rec.latest(channels.TWIN_CLOCK)
        deadline, seq = time.monotonic() + seconds, 0
        while time.monotonic() < deadline:
            seq += 1
            rec.publish(channels.EE_TARGET, target(77, seq, home + [0.0, 0.01 * (seq % 2), 0.0], q, twin_utime(rec)))
            now = twin_utime(rec)
            rec.wait_for(lambda: twin_utime(rec) >= now + 250_000, 60.0, "a quarter second of twin time")
        end_wall, end_clock = time.monotonic(), rec.latest(channels.TWIN_CLOCK)
    finally:
        for p in busy:
            p.kill()
        procs.stop_all()
        rec.close()
    faults = [m for _, m in rec.get(channels.FAULT) if m.utime > armed_utime and m.severity == F.SEVERITY_ERROR
              and "shutting down" not in m.message]
    twin_s = end_clock.sim_time_s - start_clock.sim_time_s
    return {"twin_s": twin_s, "wall_s": end_wall - start_wall, "faults": faults, "logs": [output(p) for p in procs.procs]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0, help="wall time of motion per load (default 60)")
    parser.add_argument("--loads", default="0,2,4", help="busy processes beside the stack, one run each")
    args = parser.parse_args()
    report = Report(name_width=52)
    for load in [int(x) for x in args.loads.split(",")]:
        run = one_run(args.seconds, load)
        print(f"{load} busy processes: {run['twin_s']:.1f} s of twin time in {run['wall_s']:.1f} s of wall time")
        per_hour = len(run["faults"]) / max(run["twin_s"], 1e-9) * 3600.0
        report.row("spurious faults per hour of twin time", f"{per_hour:.1f} ({len(run['faults'])})", "0",
                   len(run["faults"]) == 0)
        for fault in run["faults"]:
            print(f"    {fault.source}: {fault.message}")
        report.row("twin real-time factor (realtime_factor 0, camera 10 Hz)", f"{run['twin_s'] / run['wall_s']:.2f}",
                   "-", None)
    return report.summary()


if __name__ == "__main__":
    sys.exit(main())
