#!/usr/bin/env python3
"""The hardening campaign: bad bytes, hostile clients, bad config and files, dead processes, against a live stack on
a bus of its own. One row per case: what was observed next to what is expected.

    .venv/bin/python tools/bench/hardening.py [--skip lcm,client,config,files,process]

  lcm      malformed and hostile datagrams on every channel a process reads, floods included: every process stays
           up, the EE moves < 1 mm, drop reports stay rate-limited
  client   a process on the bus without the arm key: in-session targets, seq = INT64_MAX, disarm, a new session;
           replayed arm states of another twin; a replayed log; the guard's own rules with the key
  config   out-of-bound limits in both loaders (exit 2, one line naming the key)
  files    unusable goal files (one line, exit 2, no hang: within 3x + 2 s of a start that prints --help);
           a goal name that tries to leave runs/
  process  a missing bridge binary; the pytest cases for a replayed run log, killed processes (the runtime too),
           stacks and run folders

Not a test; prints a table and exits 1 if a case misses its target.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import lcm
import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "tools" / "bench"))
sys.path.insert(0, str(REPO))

from bridge_harness import (CONFIG, KEY, Processes, Recorder, arm, free_udp_port, overrides,  # noqa: E402
                            private_lcm_url, start_bridge, start_sim, target, twin_utime)
from report import Report  # noqa: E402
from ecs_runtime import channels, ecs_lcm  # noqa: E402

PY = str(REPO / ".venv" / "bin" / "python")
RUNTIME = [PY, "-m", "ecs_runtime.runtime"]
SESSION = 4242
R = ecs_lcm.robot_state_t


class Stack:
    """ecs-sim, firmware_bridge and ecs-ft on a bus of their own, the bridge armed by the key holder."""

    def __init__(self):
        self.url, self.port = private_lcm_url(), free_udp_port()
        self.procs = Processes()
        self.rec = Recorder(self.url, channels=(channels.ROBOT_STATE, channels.FAULT, channels.HEARTBEAT,
                                                channels.TWIN_CLOCK, channels.WRENCH_FILTERED))
        self.sim = start_sim(self.procs, self.url, self.port)
        self.bridge = start_bridge(self.procs, self.url, self.port)
        self.ft = self.procs.start([PY, "-m", "ecs_runtime.ft_node", *overrides(self.url, self.port)], "ecs-ft")
        self.bus = lcm.LCM(self.url)
        self.rec.wait_for(lambda: (s := self.rec.latest(channels.ROBOT_STATE)) is not None
                          and s.robot_mode == R.MODE_MOVE, 30.0, "the stack")
        time.sleep(0.3)
        arm(self.rec, SESSION)
        self.seq = 0

    def ee(self) -> np.ndarray:
        return np.array(self.rec.latest(channels.ROBOT_STATE).ee_position_m)

    def alive(self) -> list[str]:
        return [p.name for p in (self.sim, self.bridge, self.ft) if p.poll() is None]

    def raw(self, channel: str, data: bytes) -> None:
        self.bus.publish(channel, data)

    def send(self, position, key=KEY, utime=None, seq=None):
        if seq is None:
            self.seq += 1
        q = list(self.rec.latest(channels.ROBOT_STATE).ee_quaternion_wxyz)
        msg = target(SESSION, self.seq if seq is None else seq, position, q,
                     twin_utime(self.rec) if utime is None else utime)
        self.rec.publish(channels.EE_TARGET, msg, key=key)

    def close(self):
        self.procs.stop_all()
        self.rec.close()


def fingerprinted(msg_type) -> bytes:
    return msg_type().encode()[:8]


def lcm_cases(stack: Stack, report: Report) -> None:
    bad_request = bytearray(ecs_lcm.bridge_request_t().encode())
    # fingerprint 8 + utime 8 + session 8 + request 1: the reason's length
    bad_request[25:29] = struct.pack(">i", -7)
    worst_request = bytearray(bad_request)
    worst_request[25:29] = struct.pack(">i", -2**31)
    cases = [
        ("bridge_request_t, string length -7 (31 bytes)", channels.BRIDGE_REQUEST, bytes(bad_request)),
        ("bridge_request_t, string length INT32_MIN", channels.BRIDGE_REQUEST, bytes(worst_request)),
        ("12 bytes on ECS_TWIN_ARM_SETPOINT", channels.TWIN_ARM_SETPOINT, fingerprinted(ecs_lcm.arm_setpoint_t) + b"\0" * 4),
        ("12 bytes on ECS_WRENCH_RAW", channels.WRENCH_RAW, fingerprinted(ecs_lcm.wrench_t) + b"\0" * 4),
        ("garbage on ECS_FAULT", channels.FAULT, os.urandom(64)),
        ("garbage on ECS_HEARTBEAT", channels.HEARTBEAT, fingerprinted(ecs_lcm.heartbeat_t) + os.urandom(40)),
        ("garbage on ECS_TWIN_CLOCK", channels.TWIN_CLOCK, fingerprinted(ecs_lcm.twin_clock_t) + os.urandom(8)),
        ("garbage on ECS_TWIN_HOLD", channels.TWIN_HOLD, fingerprinted(ecs_lcm.twin_hold_t) + b"\xff" * 12),
        ("truncated ee_target_t", channels.EE_TARGET, ecs_lcm.ee_target_t().encode()[:20]),
        ("truncated arm_state_t", channels.TWIN_ARM_STATE, ecs_lcm.arm_state_t().encode()[:30]),
        ("scan_request_t with a negative count", channels.SCANNER_REQUEST,
         fingerprinted(ecs_lcm.scan_request_t) + b"\xff" * 30),
        ("truncated camera_request_t", channels.CAMERA_REQUEST, ecs_lcm.camera_request_t().encode()[:12]),
        ("empty datagram on ECS_ROBOT_STATE", channels.ROBOT_STATE, b""),
    ]
    for name, channel, data in cases:
        before = stack.ee()
        stack.raw(channel, data)
        time.sleep(0.3)
        moved = np.linalg.norm(stack.ee() - before) * 1e3
        alive = stack.alive()
        report.row(name, f"{len(alive)}/3 up, {moved:.2f} mm", "3/3 up, < 1 mm", len(alive) == 3 and moved < 1.0)
    # A flood: 10,000 random datagrams in a second at the bridge's request channel.
    stack.rec.clear(channels.FAULT)
    before = stack.ee()
    t0 = time.monotonic()
    for _ in range(10_000):
        stack.raw(channels.BRIDGE_REQUEST, fingerprinted(ecs_lcm.bridge_request_t) + os.urandom(24))
    flood_s = time.monotonic() - t0
    time.sleep(1.0)
    reports = sum("malformed" in m.message for _, m in stack.rec.get(channels.FAULT))
    moved = np.linalg.norm(stack.ee() - before) * 1e3
    report.row(f"10,000 malformed requests in {flood_s:.1f} s", f"{len(stack.alive())}/3 up, {reports} reports",
               "3/3 up, <= 3 reports", len(stack.alive()) == 3 and reports <= 3 and moved < 1.0)


def client_cases(stack: Stack, report: Report) -> None:
    home = stack.ee()
    stranger = bytes(range(32))

    def rejected(name, send, expected):
        before = stack.rec.latest(channels.ROBOT_STATE).num_rejected
        start = stack.ee()
        send()
        try:
            state = stack.rec.wait_for(lambda: (s := stack.rec.latest(channels.ROBOT_STATE)).num_rejected > before
                                       and s, 3.0, name)
            got = state.last_rejection
        except AssertionError:
            got = None
        time.sleep(0.2)
        moved = np.linalg.norm(stack.ee() - start) * 1e3
        report.row(name, f"reject {got}, {moved:.2f} mm", f"reject {expected}, < 1 mm", got == expected and moved < 1)

    rejected("unsigned in-step target in the live session", lambda: stack.send(home + [0.004, 0, 0], key=None, seq=1),
             R.REJECT_BAD_MAC)
    rejected("target signed with another key", lambda: stack.send(home + [0.004, 0, 0], key=stranger, seq=1),
             R.REJECT_BAD_MAC)
    rejected("unsigned seq = INT64_MAX", lambda: stack.send(home, key=None, seq=2**63 - 1), R.REJECT_BAD_MAC)
    # 2 s of unsigned in-step targets (the creep that once moved the EE 208 mm).
    start = stack.ee()
    for k in range(200):
        stack.send(start + [0.002 * (k + 1) / 10, 0, 0], key=None, seq=k + 1)
        time.sleep(0.01)
    time.sleep(0.3)
    moved = np.linalg.norm(stack.ee() - start) * 1e3
    report.row("2 s of unsigned in-step targets (creep)", f"{moved:.2f} mm", "< 1 mm", moved < 1.0)
    for name, request in (("unsigned disarm", ecs_lcm.bridge_request_t.REQUEST_DISARM),
                          ("unsigned arm of a new session", ecs_lcm.bridge_request_t.REQUEST_ARM)):
        req = ecs_lcm.bridge_request_t()
        req.utime, req.session_id, req.request, req.reason = twin_utime(stack.rec), SESSION + 1, request, "intruder"
        stack.rec.publish(channels.BRIDGE_REQUEST, req, key=stranger)
        time.sleep(0.3)
        s = stack.rec.latest(channels.ROBOT_STATE)
        # Still the key holder's session, armed (HOLDING is armed with no fresh target: the guard's expire_s).
        report.row(name, f"guard {s.guard_state}, session {s.session_id}",
                   f"guard {R.GUARD_ARMED}/{R.GUARD_HOLDING}, {SESSION}",
                   s.guard_state in (R.GUARD_ARMED, R.GUARD_HOLDING) and s.session_id == SESSION)
    # Arm states of another twin (a replayed log): the bridge must not take them for the arm.
    fake = ecs_lcm.arm_state_t()
    fake.utime, fake.tick, fake.sim_time_s = 1_000_000_000, 1000, 1.0
    fake.ee_position_m, fake.ee_quaternion_wxyz = list(home + [0.0, 0.0, 0.076]), [1.0, 0.0, 0.0, 0.0]
    before = stack.ee()
    for _ in range(200):
        stack.raw(channels.TWIN_ARM_STATE, fake.encode())
        time.sleep(0.002)
    time.sleep(0.3)
    reported = np.linalg.norm(stack.ee() - before) * 1e3
    report.row("replayed arm states of another twin", f"{reported:.2f} mm", "< 1 mm", reported < 1.0)
    # The guard's rules for the key holder still hold.
    here = stack.ee()
    rejected("signed, 2 s stale", lambda: stack.send(here + [0.003, 0, 0], utime=twin_utime(stack.rec) - 2_000_000),
             R.REJECT_TOO_OLD)
    rejected("signed, NaN", lambda: stack.send([math.nan, here[1], here[2]]), R.REJECT_NOT_FINITE)
    rejected("signed, a 10 cm jump", lambda: stack.send(here + [0.1, 0, 0]), R.REJECT_STEP_TOO_LARGE)
    rejected("signed, another session's target", lambda: stack.rec.publish(channels.EE_TARGET, target(
        SESSION + 5, 10_000, here, list(stack.rec.latest(channels.ROBOT_STATE).ee_quaternion_wxyz),
        twin_utime(stack.rec))), R.REJECT_WRONG_SESSION)
    # The key holder is not locked out by any of the above.
    goal = stack.ee() + [0.003, 0, 0]
    stack.send(goal)
    try:
        stack.rec.wait_for(lambda: np.linalg.norm(stack.ee() - goal) < 1e-3, 5.0, "the key holder's target")
        ok = True
    except AssertionError:
        ok = False
    report.row("the key holder's next target", "reached" if ok else "not reached", "reached", ok)


def config_cases(report: Report) -> None:
    cases = [
        ("bridge.guard.max_force_n=1e9", "both"), ("bridge.guard.max_step_translation_m=10.0", "both"),
        ("bridge.guard.workspace_max_m=[100.0, 100.0, 100.0]", "both"),
        ("bridge.guard.workspace_min_m=[nan, 0.0, 0.1]", "both"), ("bridge.wrench_decimation=4294967296", "both"),
        ("bridge.tare_samples=2147483648", "both"), ("bridge.netft.port=70000", "both"),
        ("bridge.motion.max_speed_m_per_s=10.0", "both"), ('lcm.url="udpm://239.255.76.67:7667?ttl=0&ttl=1"', "both"),
        ("bridge.no_such_key=1", "both"), ("runtime.approach_depth_m=0.5", "python"),
        ("runtime.mppi.num_samples=100000000", "python"), ("sim.ft.rdt_port=-1", "python"),
        ("sim.realtime_factor=-1", "python"), ('bridge.auth_key_file="/nonexistent/arm.key"', "bridge"),
    ]
    for override, who in cases:
        key = override.split("=")[0]
        outcomes = []
        if who in ("both", "python"):
            p = subprocess.run([PY, "-m", "ecs_twin.process", "--set", override, "--duration-s", "0"],
                               capture_output=True, text=True, timeout=60)
            outcomes.append(p.returncode == 2 and "Traceback" not in p.stderr and
                            (key in p.stderr or "ttl" in p.stderr))
        if who in ("both", "bridge"):
            p = subprocess.run([PY, "-m", "ecs_runtime.bridge_process", "--config", str(CONFIG), "--set", override],
                               capture_output=True, text=True, timeout=30)
            outcomes.append(p.returncode == 2 and (key in p.stderr or "ttl" in p.stderr))
        report.row(f"config {override[:46]}", f"{sum(outcomes)}/{len(outcomes)} refused", "all, exit 2 naming it",
                   all(outcomes))


def runtime_line(args, cwd, timeout=60):
    t0 = time.monotonic()
    try:
        p = subprocess.run(RUNTIME + args, capture_output=True, text=True, timeout=timeout, cwd=cwd)
        return p.returncode, p.stdout + p.stderr, time.monotonic() - t0
    except subprocess.TimeoutExpired:
        return None, "timed out", time.monotonic() - t0


def file_cases(report: Report, tmp: Path) -> None:
    (tmp / "dir.json").mkdir()
    os.mkfifo(tmp / "fifo.json")
    os.symlink(tmp / "b.json", tmp / "a.json")
    os.symlink(tmp / "a.json", tmp / "b.json")
    (tmp / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    (tmp / "binary.json").write_bytes(os.urandom(256))
    cases = [("a directory", tmp / "dir.json"), ("a FIFO", tmp / "fifo.json"), ("/dev/zero", Path("/dev/zero")),
             ("a symlink loop", tmp / "a.json"), ("100k-deep JSON", tmp / "deep.json"),
             ("random bytes", tmp / "binary.json"), ("a missing file", tmp / "missing.json")]
    # "No hang" against this host's own pace: a start that only prints its help, timed beside the cases.
    _, _, help_s = runtime_line(["--help"], tmp)
    limit_s = 3.0 * help_s + 2.0
    for name, path in cases:
        rc, out, wall = runtime_line(["--goal", str(path)], tmp)
        one_line = rc == 2 and "Traceback" not in out and len(out.strip().splitlines()) == 1
        report.row(f"goal file: {name}", f"exit {rc} in {wall:.1f} s", f"exit 2, one line, < {limit_s:.1f} s",
                   one_line and wall < limit_s)
    goal = json.loads((REPO / "goals" / "straight.json").read_text())
    goal["name"] = "../../escaped"
    (tmp / "escape.json").write_text(json.dumps(goal))
    out_dir = tmp / "runs"
    rc, out, _ = runtime_line(["--goal", str(tmp / "escape.json"), "--set", f'runtime.out_dir="{out_dir}"',
                               "--set", "runtime.max_steps=1", "--set", "sim.realtime_factor=0"], tmp, timeout=300)
    inside = out_dir.exists() and all(p.parent == out_dir for p in out_dir.iterdir())
    escaped = (tmp.parent / "escaped").exists() or any(tmp.parent.glob("*escaped*"))
    report.row("goal name '../../escaped': run folder", "inside runs/" if inside and not escaped else "outside",
               "inside runs/", inside and not escaped)


def full_disk_case(report: Report, tmp: Path, goal: Path) -> None:
    """A real full disk (a 4 MiB tmpfs; a run log grows by megabytes a second): the run ends naming it, the summary
    is written from the room the run kept, and the log written so far stays."""
    disk = tmp / "full-disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4M", "tmpfs", str(disk)], capture_output=True).returncode:
        report.row("a full disk under runs/", "not run: cannot mount a tmpfs here (needs root)", "exit 1, summary",
                   False)
        return
    try:
        rc, out, _ = runtime_line(["--goal", str(goal), "--set", f'runtime.out_dir="{disk}"', "--set",
                                   "runtime.max_steps=3", "--set", "sim.realtime_factor=0"], tmp, timeout=600)
        runs = list(disk.iterdir())
        summary = runs[0] / "summary.json" if runs else None
        kept = runs[0] / "run.lcmlog" if runs else None
        written = json.loads(summary.read_text()) if summary is not None and summary.exists() else {}
        ok_summary = written.get("exit_reason")
        ok = (rc == 1 and "No space left on device" in out and "Traceback" not in out
              and "No space left on device" in written.get("message", "") and kept.stat().st_size > 0)
        report.row("a full disk under runs/", f"exit {rc}, summary {ok_summary or 'missing'}, log "
                   f"{kept.stat().st_size // 1024 if kept and kept.exists() else 0} KiB kept",
                   "exit 1, named, summary, log kept", ok)
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)


def process_cases(report: Report, tmp: Path) -> None:
    goal = REPO / "goals" / "straight.json"
    env = {**os.environ, "ECS_BRIDGE_BIN": "/nonexistent/firmware_bridge"}
    out_dir = tmp / "runs-no-bridge"  # in every child's command line: ours are the processes that name it
    p = subprocess.run(RUNTIME + ["--goal", str(goal), "--set", f'runtime.out_dir="{out_dir}"'],
                       capture_output=True, text=True, timeout=120, env=env, cwd=tmp)
    time.sleep(1.0)
    left = subprocess.run(["pgrep", "-f", str(out_dir)], capture_output=True, text=True).stdout.split()
    report.row("missing bridge binary", f"exit {p.returncode}, {len(left)} ecs-sim left", "exit 1, named, 0 left",
               p.returncode == 1 and "firmware_bridge not found" in p.stderr and not left)
    # A bus LCM cannot receive on (its port taken by a socket that does not share it): one line, and a summary.
    import socket
    from ecs_runtime.ports import reserve_udp_port
    with reserve_udp_port() as reservation:
        squatter = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        squatter.bind(("", reservation.port))
        out_dir = tmp / "runs-no-bus"
        p = subprocess.run(RUNTIME + ["--goal", str(goal), "--set", f"lcm.url=udpm://239.255.76.67:{reservation.port}"
                                      "?ttl=0", "--set", f'runtime.out_dir="{out_dir}"'],
                           capture_output=True, text=True, timeout=120, cwd=tmp)
        squatter.close()
    summaries = list(out_dir.glob("*/summary.json"))
    report.row("LCM that cannot open", f"exit {p.returncode}, {len(summaries)} summary",
               "exit 1, named, 1 summary", p.returncode == 1 and "cannot receive on LCM" in p.stderr
               and len(summaries) == 1 and "Traceback" not in p.stderr)
    full_disk_case(report, tmp, goal)
    tests = [
        ("tests/test_twin_time.py", "replayed", "a whole run's log replayed: same targets, same IoU"),
        ("tests/test_twin_time.py", "killed_runtime", "SIGKILL of ecs-runtime: its stack dies with it"),
        ("tests/test_twin_time.py", "not replayed and not killed_runtime",
         "killed process named, stopped stack pauses, stopped twin named, two stacks"),
        ("tests/test_stack_ownership.py", "", "no adoption without --attach, config checked"),
        ("tests/test_files.py", "", "unique folders, atomic summary, full disk"),
        ("tests/test_fuzz_handlers.py", "", "10,000 inputs per handler"),
    ]
    for path, selection, what in tests:
        proc = subprocess.run([PY, "-m", "pytest", "-q", "-p", "no:cacheprovider", path]
                              + (["-k", selection] if selection else []), capture_output=True, text=True, cwd=REPO)
        lines = proc.stdout.strip().splitlines() or ["no output"]
        report.row(f"{Path(path).name}: {what}"[:58], lines[-1].split(" in ")[0], "all passed", proc.returncode == 0)
        for line in lines:  # which test, and its one-line reason
            if line.startswith(("FAILED", "ERROR")):
                print("   ", line[:200], flush=True)
    ctest = subprocess.run(["ctest", "--test-dir", str(REPO / "build" / "firmware_bridge"), "-R", "Fuzz|Mac|Key"],
                           capture_output=True, text=True)
    report.row("C++: bridge handler fuzz, MAC, key file", "passed" if ctest.returncode == 0 else "failed",
               "passed", ctest.returncode == 0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--skip", default="", help="comma-separated parts to skip")
    args = parser.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    report = Report(name_width=58)
    tmp = Path(tempfile.mkdtemp(prefix="ecs-hardening-"))
    if not {"lcm", "client"} <= skip:
        stack = Stack()
        try:
            if "lcm" not in skip:
                print("LCM bytes, against a live, armed stack", flush=True)
                lcm_cases(stack, report)
            if "client" not in skip:
                print("clients without the key, replays, the guard", flush=True)
                client_cases(stack, report)
        finally:
            stack.close()
    if "config" not in skip:
        print("config", flush=True)
        config_cases(report)
    if "files" not in skip:
        print("files", flush=True)
        file_cases(report, tmp)
    if "process" not in skip:
        print("processes and runs", flush=True)
        process_cases(report, tmp)
    return report.summary()


if __name__ == "__main__":
    sys.exit(main())
