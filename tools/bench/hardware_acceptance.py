#!/usr/bin/env python3
"""Every acceptance figure of "hardware at its real protocols", each next to its target.

    .venv/bin/python tools/bench/hardware_acceptance.py [--repeats 20] [--pynetft-s 2]

  build    what `make setup` adds to CI: the vendored libfranka 0.9.2 and the bridge's franka build, each from
           scratch in a temporary folder (median of one; the host is shared, so a figure, with its target)
  suite    the franka backend's suite against the fake FCI peer, --repeats times (test_franka_arm --gtest_repeat)
  netft    pynetft, with its defaults, against the twin's box for --pynetft-s of twin time: records/s, sequence
           gaps, each sample against the record the box sent and the twin's true wrench
  guard    the franka build pointed at the fake FCI refuses an out-of-workspace target with the twin's code
           (tests/test_franka_bridge.py beside tests/test_bridge_integration.py's bad-target test)

Needs `make setup` first. Not a test.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tools" / "bench"))
sys.path.insert(0, str(REPO / "tests"))
from report import Report  # noqa: E402

FRANKA_BUILD = REPO / "build" / "firmware_bridge_franka"


def timed(cmd, **kw) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, **kw)
    return time.monotonic() - t0, proc


def build_times(rep: Report) -> None:
    print("build: what make setup adds (from scratch, in a temporary folder)")
    lcm_dir = subprocess.run([sys.executable, "-c", "import lcm, pathlib; print(pathlib.Path(lcm.__file__).parent.parent"
                              " / 'lib/lcm/cmake')"], capture_output=True, text=True, check=True).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        lib_s, proc = timed(["bash", str(REPO / "tools/build-libfranka.sh"), tmp],
                            env={**os.environ, "ECS_VENDORED_LIBFRANKA": "1"})
        if proc.returncode != 0:
            rep.row("libfranka 0.9.2 (vendored) build", "failed", "builds", False)
            print(proc.stderr[-2000:])
            return
        franka_dir = proc.stdout.strip().splitlines()[-1]
        build = Path(tmp) / "bridge"
        bridge_s, proc = timed(["bash", "-c", f"cmake -S {REPO}/firmware_bridge -B {build} -Dlcm_DIR={lcm_dir} "
                                f"-DECS_WITH_LIBFRANKA=ON -DFranka_DIR={franka_dir} -DECS_TWIN_TESTS=OFF "
                                f"-DECS_LIBFRANKA_SOURCE_DIR={tmp}/libfranka-src -DCMAKE_BUILD_TYPE=RelWithDebInfo "
                                f">/dev/null && cmake --build {build} -j 2 >/dev/null"])
        rep.row("libfranka 0.9.2 (vendored): extract, configure, build, install", f"{lib_s:.0f} s", "(figure)", None)
        rep.row("the bridge's franka build and its suite", f"{bridge_s:.0f} s" if proc.returncode == 0 else "failed",
                "builds", proc.returncode == 0)
        rep.row("added to CI, both (plus the suite's run, below)", f"{lib_s + bridge_s:.0f} s", "<= 90 s",
                lib_s + bridge_s <= 90)


def suite(rep: Report, repeats: int) -> None:
    print(f"suite: the franka backend against the fake FCI peer, {repeats} repeats")
    binary = FRANKA_BUILD / "test_franka_arm"
    if not binary.is_file():
        rep.row("test_franka_arm", "not built", "make franka", False)
        return
    wall, proc = timed([str(binary), f"--gtest_repeat={repeats}"], timeout=1800)
    tests = len(re.findall(r"^\[ RUN      \]", proc.stdout, re.M)) // max(repeats, 1)
    passed_runs = proc.stdout.count("[  PASSED  ] ")
    failed = sorted(set(re.findall(r"^\[  FAILED  \] (\S+) \(", proc.stdout, re.M)))
    rep.row(f"repeats with all {tests} tests passing", f"{passed_runs - (1 if failed else 0)} of {repeats}",
            f"{repeats} of {repeats}", not failed and proc.returncode == 0)
    for name in failed:
        print(f"      failed: {name}")
    rep.row("one repeat's run time (what ctest adds)", f"{wall / repeats:.1f} s", "(figure)", None)


def netft(rep: Report, seconds: float) -> None:
    print(f"netft: pynetft with its defaults against the twin's box, {seconds:.0f} s of twin time")
    from ecs_runtime.bus import open_bus
    from ecs_runtime.config import EcsConfig, load_config
    from ecs_twin.process import SimProcess
    from test_netft_client import stream

    cfg = load_config(EcsConfig, None, ["lcm.url=memq://", "sim.camera.rate_hz=1"])
    sim = SimProcess(cfg, open_bus("memq://"), netft_port=0)
    try:
        window, sent, wall_s = stream(sim, seconds, settle_s=0.5)  # the first 0.5 s: connecting
    finally:
        sim.close()
    rate, lost, dropped = box_rate(seconds)
    matched = [(np.array(s.wrench), sent[s.rdt_sequence]) for s in window if s.rdt_sequence in sent]
    scale = np.array([cfg.sim.ft.counts_per_force] * 3 + [cfg.sim.ft.counts_per_torque] * 3)
    noise = np.array([cfg.sim.ft.force_noise_n] * 3 + [cfg.sim.ft.torque_noise_nm] * 3)
    counts_off = max((np.abs(w - r) * scale).max() for w, (r, _) in matched) if matched else np.inf
    sigmas_off = max((np.abs(w - t) / noise).max() for w, (_, t) in matched) if matched else np.inf
    unit = window[0].force_unit.value + ", " + window[0].torque_unit.value if window else "-"
    rep.row("calibration read from the box's page (units)", unit, "N, N-m", unit == "N, N-m")
    rep.row("records/s pynetft receives from ecs-sim (its own process)", f"{rate:.0f}", ">= 990", rate >= 990)
    rep.row("  records lost on the way (pynetft's sequence gaps)", str(lost), "(figure)", None)
    rep.row("  samples pynetft's one-deep Python queue dropped", str(dropped), "(figure)", None)
    rep.row("samples that are records the box sent", f"{len(matched)} of {len(window)}", "all",
            bool(window) and len(matched) == len(window))
    rep.row("  largest difference from the record, counts", f"{counts_off:.2f}", "<= 0.5", counts_off <= 0.5 + 1e-6)
    rep.row("  largest difference from the twin's true wrench, sigma", f"{sigmas_off:.1f}", "< 6 (the noise)",
            sigmas_off < 6)


def box_rate(seconds: float) -> tuple[float, int, int]:
    """pynetft against ecs-sim as its own process (as the box is hardware of its own), from pynetft's own counters:
    records/s its receiver took, records lost on the way (sequence gaps), samples its one-deep Python queue dropped
    (its default; a consumer late by a millisecond loses one)."""
    import pynetft

    from ecs_runtime.ports import reserve_udp_port

    with reserve_udp_port("127.0.0.1", tcp_too=True) as port:
        sim = subprocess.Popen([sys.executable, "-m", "ecs_twin.process", "--set", "lcm.url=memq://",
                                "--set", f"sim.ft.rdt_port={port.port}", "--set", f"sim.ft.http_port={port.port}"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            config = pynetft.Config(sensor_host="127.0.0.1", rdt_port=port.port, http_port=port.port,
                                    configuration_timeout=30.0, configuration_connect_timeout=30.0)
            with pynetft.Client(config, callback=lambda sample: None) as client:
                deadline = time.monotonic() + 60
                while client.health().received_count == 0 and time.monotonic() < deadline:
                    time.sleep(0.05)
                time.sleep(0.5)  # past the start
                before, t0 = client.health(), time.monotonic()
                time.sleep(seconds)
                after, wall_s = client.health(), time.monotonic() - t0
        finally:
            sim.terminate()
            sim.wait(timeout=30)
    return ((after.received_count - before.received_count) / wall_s, after.lost_count - before.lost_count,
            after.python_queue_dropped_count - before.python_queue_dropped_count)


def guard(rep: Report) -> None:
    print("guard: the franka build's refusal of an out-of-workspace target, beside the twin's")
    for name, test in (("franka backend (fake FCI)", "tests/test_franka_bridge.py"),
                       ("twin backend", "tests/test_bridge_integration.py::test_bad_targets_are_rejected_and_nothing_moves")):
        _, proc = timed([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", test], cwd=REPO, timeout=600)
        last = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-200:]
        ok = proc.returncode == 0 and "skipped" not in last
        rep.row(f"{name}: REJECT_OUTSIDE_WORKSPACE, FAULT_COMMAND_REJECTED", last[:22], "passes", ok)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--pynetft-s", type=float, default=2.0)
    parser.add_argument("--skip", default="", help="comma-separated parts to skip: build,suite,netft,guard")
    args = parser.parse_args(argv)
    skip = set(filter(None, args.skip.split(",")))
    rep = Report()
    if "build" not in skip:
        build_times(rep)
    if "suite" not in skip:
        suite(rep, args.repeats)
    if "netft" not in skip:
        netft(rep, args.pynetft_s)
    if "guard" not in skip:
        guard(rep)
    return rep.summary()


if __name__ == "__main__":
    sys.exit(main())
