#!/usr/bin/env python3
"""How long the twin's 1 kHz loop can stall, and whether the bridge faults for it, with and without SCHED_FIFO.

    .venv/bin/python tools/bench/twin_link_timing.py [--seconds 20] [--load 2]

ecs-sim stands in for the arm's controller and the F/T box; the bridge faults after bridge.arm_link_timeout_s
without arm state and bridge.netft.silence_timeout_s without F/T. For each scheduling (the shipped realtime
priorities, then both at 0) on an idle host and beside `--load` busy processes, it runs ecs-sim + firmware_bridge
on a private loopback port while a session moves the arm back and forth, and prints ecs-sim's longest wait between
two arm states and the faults the bridge raised. Side by side in one run: compare rows, not runs.
Not a test: timings depend on the machine.
"""
from __future__ import annotations

import argparse
import ast
import re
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
                            start_bridge, start_sim, target)
from ecs_runtime import channels, ecs_lcm  # noqa: E402
from ecs_runtime.config import EcsConfig, load_config  # noqa: E402

DEFAULT_SCHEDULER = ["sim.realtime_priority=0", "bridge.realtime_priority=0"]
F = ecs_lcm.fault_t


def busy_processes(count: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]


def one_run(seconds: float, extra: list[str], load: int) -> dict:
    url, port = private_lcm_url(), free_udp_port()
    procs = Processes()
    # What a calibration or collection session reads, so that the client's own load is in the figures.
    rec = Recorder(url, channels=(channels.ROBOT_STATE, channels.FAULT, channels.WRENCH_RAW, channels.CAMERA_CLOUD))
    busy = []
    try:
        sim = start_sim(procs, url, port, extra)
        start_bridge(procs, url, port, extra)
        rec.wait_for(lambda: (s := rec.latest(channels.ROBOT_STATE)) is not None
                     and s.robot_mode == ecs_lcm.robot_state_t.MODE_MOVE, 30.0, "the twin")
        time.sleep(0.3)
        arm(rec, 77)
        armed_at = time.monotonic()
        home = np.array(rec.latest(channels.ROBOT_STATE).ee_position_m)
        q = list(rec.latest(channels.ROBOT_STATE).ee_quaternion_wxyz)
        busy = busy_processes(load)
        deadline, seq = time.monotonic() + seconds, 0
        while time.monotonic() < deadline:
            seq += 1
            rec.publish(channels.EE_TARGET, target(77, seq, home + [0.0, 0.01 * (seq % 2), 0.0], q))
            time.sleep(0.25)
    finally:
        for p in busy:
            p.kill()
        procs.stop_all()
        rec.close()
    stopped = re.search(r"stopped: (\{.*\})", output(sim))
    stats = ast.literal_eval(stopped.group(1)) if stopped else {}
    scheduling = re.search(r"NetFT on [\d.:]+, (.*)", output(sim))
    # Before arming the bridge reports the F/T as silent until ecs-sim's box streams: start-up, not a stall.
    faults = [m for t, m in rec.get(channels.FAULT) if t > armed_at and m.severity == F.SEVERITY_ERROR]
    return {"stats": stats, "scheduling": scheduling.group(1) if scheduling else "?",
            "link_lost": sum(f.code == F.FAULT_ARM_LINK_LOST for f in faults),
            "force_or_ft": sum(f.code in (F.FAULT_FORCE_LIMIT, F.FAULT_FT_SILENT) for f in faults)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=20.0, help="motion time per run (default 20)")
    parser.add_argument("--load", type=int, default=2, help="busy processes beside the loaded runs (default 2)")
    args = parser.parse_args()
    cfg = load_config(EcsConfig).bridge
    print(f"bridge limits: arm_link_timeout_s {cfg.arm_link_timeout_s * 1e3:.0f} ms, "
          f"netft.silence_timeout_s {cfg.netft.silence_timeout_s * 1e3:.0f} ms; {args.seconds:.0f} s per run")
    report = Report(name_width=50)
    for name, extra in (("shipped priorities", []), ("default scheduler", DEFAULT_SCHEDULER)):
        for load in (0, args.load):
            run = one_run(args.seconds, extra, load)
            stats = run["stats"]
            print(f"{name}, {load} busy processes (ecs-sim: {run['scheduling']})")
            report.row("longest wait between two arm states (ms)", f"{stats.get('longest_arm_state_gap_ms', '?')}",
                       f"< {cfg.arm_link_timeout_s * 1e3:.0f} ms", None)
            report.row("arm-state waits over 20 ms", f"{stats.get('arm_state_gaps_over_20ms', '?')}", "-", None)
            report.row("bridge faults: arm link lost / force or F/T", f"{run['link_lost']} / {run['force_or_ft']}",
                       "0 / 0", None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
