#!/usr/bin/env python3
"""Prints every acceptance figure of firmware_bridge next to its target, then its latency and jitter.

    .venv/bin/python tools/bench/bridge_acceptance.py

Runs the C++ tests, the pytest integration suites (bridge + twin, bridge + fake NetFT box) and a timing run of
bridge + twin on a private loopback LCM port. Not a test: timings depend on the machine.
"""
from __future__ import annotations

import re
import statistics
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
from bridge_harness import (Processes, Recorder, arm, free_udp_port, private_lcm_url, start_bridge,  # noqa: E402
                            start_sim, target, twin_utime)
from ecs_runtime import channels, ecs_lcm  # noqa: E402


def run_ctest():
    out = subprocess.run(["ctest", "--test-dir", str(REPO / "build" / "firmware_bridge")], capture_output=True,
                         text=True).stdout
    m = re.search(r"(\d+)% tests passed, (\d+) tests failed out of (\d+)", out)
    return (int(m.group(3)) - int(m.group(2)), int(m.group(3))) if m else (0, 0)


def run_pytest(path):
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", str(path)],
                          capture_output=True, text=True, cwd=REPO)
    return proc.returncode == 0, proc.stdout


def timing(seconds=10.0):
    url, port = private_lcm_url(), free_udp_port()
    procs = Processes()
    rec = Recorder(url, channels=(channels.ROBOT_STATE, channels.TWIN_ARM_SETPOINT, channels.WRENCH_RAW,
                                  channels.FAULT))
    try:
        start_sim(procs, url, port)
        start_bridge(procs, url, port)
        rec.wait_for(lambda: (s := rec.latest(channels.ROBOT_STATE)) is not None
                     and s.robot_mode == ecs_lcm.robot_state_t.MODE_MOVE, 20.0, "the twin")
        time.sleep(0.3)
        arm(rec, 99)
        q = list(rec.latest(channels.ROBOT_STATE).ee_quaternion_wxyz)
        home = np.array(rec.latest(channels.ROBOT_STATE).ee_position_m)
        latencies = []
        for seq in range(1, 101):
            goal = home + [0.0, 0.002 * (seq % 2), 0.0]
            rec.clear(channels.TWIN_ARM_SETPOINT)
            sent = time.monotonic()
            rec.publish(channels.EE_TARGET, target(99, seq, goal, q, twin_utime(rec)))

            def moved():
                for t, m in rec.get(channels.TWIN_ARM_SETPOINT):
                    if t > sent and abs(m.position_m[1] - goal[1]) < 0.002 - 1e-6:
                        return t
                return None
            latencies.append(rec.wait_for(moved, 2.0, "the setpoint to move") - sent)
            time.sleep(0.05)
        rec.clear(channels.ROBOT_STATE)
        time.sleep(seconds)
        stamps = np.array([t for t, _ in rec.get(channels.ROBOT_STATE)])
    finally:
        procs.stop_all()
        rec.close()
    return np.array(latencies), np.diff(stamps)


def main() -> int:
    report = Report()
    row = report.row
    print("C++ tests (guard rules, RDT codec against hand-written bytes, sequence wrap-around, config)")
    passed, total = run_ctest()
    row("ctest passed", f"{passed}/{total}", "all", total > 0 and passed == total)

    print("Bridge + twin (real processes, loopback)")
    good, out = run_pytest(REPO / "tests" / "test_bridge_integration.py")
    names = ["a target moves the twin EE there", "NetFT 10 s at 1 kHz: no gaps", "twin killed -> fault",
             "bad targets rejected, EE still", "log replay while armed moves nothing"]
    results = re.findall(r"(PASSED|FAILED|ERROR)", out) or []
    loss = re.search(r"NetFT over 10 s: (\d+) records, (\d+) gaps seen here, (\d+) lost at the bridge \(([\d.]+) %\)",
                     out)
    kill = re.search(r"fault (\d+) ms after the kill", out)
    row("integration suite", "pass" if good else "FAIL", "pass", good)
    if loss:
        row("NetFT loss rate over 10 s", f"{loss.group(4)} % of {loss.group(1)}", "0 gaps",
                  loss.group(2) == "0" and loss.group(3) == "0")
    if kill:
        row("twin killed -> bridge fault published", f"{kill.group(1)} ms", "<= 100 ms", int(kill.group(1)) <= 100)
    for name in names if good else []:
        row(name, "pass", "pass", None)

    print("Bridge + fake NetFT box (silent, bad status, skipped and wrapped sequence, short packets, stop)")
    good, _ = run_pytest(REPO / "tests" / "test_bridge_netft.py")
    row("fake NetFT suite: survives and reports each", "pass" if good else "FAIL", "pass", good)

    print("Timing (bridge + twin, 1 kHz control, 200 Hz state)")
    latencies, intervals = timing()
    ms = latencies * 1e3
    row("command publish -> first setpoint toward it, p50 (ms)", f"{np.percentile(ms, 50):.2f}", "-", None)
    row("command publish -> first setpoint toward it, p99 (ms)", f"{np.percentile(ms, 99):.2f}", "-", None)
    iv = intervals * 1e3
    row("robot_state interval mean (ms)", f"{iv.mean():.3f}", "5.000 (200 Hz)", None)
    row("robot_state interval std / p99 |dev| (ms)",
        f"{iv.std():.3f} / {np.percentile(np.abs(iv - 5.0), 99):.3f}", "-", None)
    row("robot_state rate (Hz)", f"{1e3 / statistics.median(iv):.1f}", ">= 100", 1e3 / statistics.median(iv) >= 100)
    return report.summary()


if __name__ == "__main__":
    sys.exit(main())
