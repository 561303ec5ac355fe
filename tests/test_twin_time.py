"""Twin time end to end: ecs-runtime with the stack it starts (ecs-sim, firmware_bridge, ecs-ft as real processes).

A stack held up pauses the world and nothing faults; a process that is gone is named within the wall-time limit;
a seeded run repeats exactly; two stacks on one host keep to themselves."""
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import lcm
import numpy as np
import pytest

pytest.importorskip("mujoco")

from bridge_harness import free_udp_port, lcm_tool, private_lcm_url, stack_sets  # noqa: E402
from ecs_runtime import channels, ecs_lcm  # noqa: E402
from ecs_runtime.config import EcsConfig, load_config  # noqa: E402

LIVENESS_S = load_config(EcsConfig).sim.liveness_timeout_s
MODULES = {"ecs-sim": "ecs_twin.process", "firmware_bridge": "firmware_bridge", "ecs-ft": "ecs_runtime.ft_node"}


def goal_file(tmp_path, lines):
    data = {"name": f"line{lines}", "frame": "world", "epsilon_m": 0.008,
            "lines": [[[0.55 + 0.01 * i, -0.04, 0.0], [0.55 + 0.01 * i, 0.04, 0.0]] for i in range(lines)]}
    path = tmp_path / f"line{lines}.json"
    path.write_text(json.dumps(data))
    return path


class Run:
    """ecs-runtime as a child; its log lines are collected as they come."""

    def __init__(self, tmp_path, goal, *sets, private=True, seed=None):
        args = [sys.executable, "-m", "ecs_runtime.runtime", "--goal", str(goal)]
        if seed is not None:
            args += ["--seed", str(seed)]
        own, self.url = [], None
        if private:
            port, self.url = free_udp_port(), private_lcm_url()
            own = stack_sets(self.url, port)
        self.out_dir = tmp_path / "runs"
        for s in (*own, f'runtime.out_dir="{self.out_dir}"', "sim.realtime_factor=0", *sets):
            args += ["--set", s]
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
        self.lines: list[str] = []
        self.readers = [threading.Thread(target=self._read, args=(stream,), daemon=True)
                        for stream in (self.proc.stdout, self.proc.stderr)]
        for reader in self.readers:
            reader.start()

    def _read(self, stream):
        for line in stream:
            self.lines.append(line.rstrip("\n"))

    def wait_for_line(self, text, timeout_s=120.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(text in line for line in self.lines):
                return
            assert self.proc.poll() is None, "\n".join(self.lines)
            time.sleep(0.05)
        raise AssertionError(f"no {text!r} within {timeout_s} s:\n" + "\n".join(self.lines[-30:]))

    def child(self, name) -> int:
        children = Path(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children").read_text().split()
        for pid in map(int, children):
            if MODULES[name] in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace"):
                return pid
        raise AssertionError(f"no {name} child")

    def finish(self, timeout_s=300.0):
        rc = self.proc.wait(timeout=timeout_s)
        for reader in self.readers:
            reader.join(timeout=5)
        return rc

    def summary(self):
        runs = sorted(self.out_dir.glob("*"))
        return json.loads((runs[-1] / "summary.json").read_text()), runs[-1]

    def result_line(self):
        return next(line for line in self.lines if line.startswith("ecs-runtime:"))


def ee_targets(run_dir, skip_sessions=()):
    out = []
    for ev in lcm.EventLog(str(run_dir / "run.lcmlog"), "r"):
        if ev.channel == channels.EE_TARGET:
            m = ecs_lcm.ee_target_t.decode(ev.data)
            if m.session_id not in skip_sessions:
                out.append(list(m.position_m) + list(m.quaternion_wxyz))
    return np.array(out)


def target_sessions(run_dir):
    return {ecs_lcm.ee_target_t.decode(ev.data).session_id for ev in lcm.EventLog(str(run_dir / "run.lcmlog"), "r")
            if ev.channel == channels.EE_TARGET}


@pytest.mark.parametrize("name", ["ecs-sim", "firmware_bridge", "ecs-ft"])
def test_a_killed_process_ends_the_run_naming_it(tmp_path, name):
    run = Run(tmp_path, goal_file(tmp_path, 12))
    run.wait_for_line("action 2:")
    os.kill(run.child(name), signal.SIGKILL)
    killed = time.monotonic()
    run.wait_for_line("stopping:", timeout_s=30.0)
    detected = time.monotonic() - killed
    assert run.finish() == 1
    ended = time.monotonic() - killed
    line = run.result_line()
    print(f"\n{name} killed: the runtime stopped {detected:.2f} s later and exited at {ended:.2f} s: {line[:140]}")
    assert name in line and "stopped" in line
    assert detected < LIVENESS_S + 1.0  # the wall-time limit, plus a planning step the runtime may be in
    summary, _ = run.summary()
    assert summary["exit_reason"] in ("process died", "cell")


def test_a_stopped_stack_pauses_and_the_run_goes_on(tmp_path):
    run = Run(tmp_path, goal_file(tmp_path, 6))
    run.wait_for_line("action 1:")
    pids = [run.proc.pid] + [run.child(n) for n in MODULES]
    for pid in pids:
        os.kill(pid, signal.SIGSTOP)
    time.sleep(2.0)
    for pid in reversed(pids):
        os.kill(pid, signal.SIGCONT)
    assert run.finish() == 0, "\n".join(run.lines[-20:])
    summary, _ = run.summary()
    assert summary["exit_reason"] == "goal reached" and summary["iou"] > 0.5


def test_a_stopped_twin_is_a_fault_naming_the_twin(tmp_path):
    run = Run(tmp_path, goal_file(tmp_path, 12))
    run.wait_for_line("action 1:")
    sim = run.child("ecs-sim")
    os.kill(sim, signal.SIGSTOP)
    try:
        assert run.finish(timeout_s=60) == 1
    finally:
        try:
            os.kill(sim, signal.SIGCONT)
        except ProcessLookupError:
            pass
    assert "ecs-sim" in run.result_line()


def run_under_full_scans(run: Run) -> int:
    """Asks the run's twin for scans of the whole scene (no ROI), one at a time, until the run ends; its exit status."""
    bus = lcm.LCM(run.url)
    answered, twin_now = set(), [0]
    bus.subscribe(channels.SCANNER_CLOUD,
                  lambda _c, data: answered.add(ecs_lcm.point_cloud_t.decode(data).seq))
    bus.subscribe(channels.TWIN_CLOCK,
                  lambda _c, data: twin_now.__setitem__(0, ecs_lcm.twin_clock_t.decode(data).utime))
    request_id = 1_000_000  # not one of the runtime's own (random 62-bit) request ids
    while run.proc.poll() is None:
        if any("action 1:" in line for line in run.lines) and (request_id in answered or request_id == 1_000_000):
            request_id += 1
            req = ecs_lcm.scan_request_t()
            req.utime, req.request_id, req.use_roi = twin_now[0], request_id, False  # the twin takes its present's
            bus.publish(channels.SCANNER_REQUEST, req.encode())
        bus.handle_timeout(200)
    return run.finish()


def test_a_twin_silent_while_it_works_is_held_up_not_gone(tmp_path):
    """A scan of the whole scene takes the twin ~0.25 s of CPU without a message: past limits of 0.1 s. Judged by
    silence alone (the bridge's busy limit for the twin set to its link limit) that is a fault naming the twin; judged
    by whether it runs, the run goes on to the goal. Only the bridge's judgement of the twin is made tight in the
    control: with the runtime's limits tight too (sim.busy_timeout_s, which it holds every process it follows to), a
    loaded host had ecs-ft lag 0.1 s behind twin time at the start and named it first."""
    tight = ["sim.liveness_timeout_s=0.1", "bridge.twin_link_timeout_s=0.1"]
    goal = goal_file(tmp_path, 4)
    (tmp_path / "watched").mkdir()
    run = Run(tmp_path / "watched", goal, *tight)
    assert run_under_full_scans(run) == 0, "\n".join(run.lines[-20:])
    summary, _ = run.summary()
    assert summary["exit_reason"] == "goal reached"
    (tmp_path / "silence").mkdir()
    control = Run(tmp_path / "silence", goal, *tight, "bridge.twin_busy_timeout_s=0.1")
    assert run_under_full_scans(control) == 1, "the twin was never silent past the limit: this test shows nothing"
    line = control.result_line()
    if "the bridge's log says: " in line:
        # On a host this loaded the bridge judged the twin hung already while it started, before the job listened;
        # the runtime points to the bridge's word.
        line = Path(line.split("the bridge's log says: ")[1].split(")")[0]).read_text()
    assert "ecs-sim" in line and "hung" in line, line


def test_a_seeded_run_repeats_exactly_and_another_seed_differs(tmp_path):
    goal = goal_file(tmp_path, 4)
    results = []
    for k, seed in enumerate((5, 5, 6)):
        (tmp_path / str(k)).mkdir()
        run = Run(tmp_path / str(k), goal, seed=seed)
        assert run.finish() == 0, "\n".join(run.lines[-20:])
        summary, run_dir = run.summary()
        assert summary["seed"] == seed
        results.append((ee_targets(run_dir), summary["iou"]))
    (a, iou_a), (b, iou_b), (c, _) = results
    assert a.shape == b.shape and np.abs(a - b).max() <= 1e-9 and round(iou_a, 4) == round(iou_b, 4)
    assert a.shape != c.shape or np.abs(a - c).max() > 1e-6


def wait_until_armed(url, timeout_s=120.0):
    bus = lcm.LCM(url)
    armed = []
    bus.subscribe(channels.ROBOT_STATE, lambda _c, d: armed.append(
        ecs_lcm.robot_state_t.decode(d).guard_state == ecs_lcm.robot_state_t.GUARD_ARMED))
    deadline = time.monotonic() + timeout_s
    while not any(armed):
        assert time.monotonic() < deadline, "the run never armed the bridge"
        bus.handle_timeout(100)


def test_a_run_log_replayed_onto_the_bus_changes_nothing(tmp_path):
    """lcm-logplayer of a whole earlier run while a new run is armed: every message of the other twin (its clock,
    arm states, F/T, clouds, scans, targets, holds, faults) is dropped, so the seeded new run does exactly what it
    does alone: the same targets (the EE never moves toward a replayed pose) and the same IoU."""
    goal = goal_file(tmp_path, 4)
    (tmp_path / "0").mkdir()
    (tmp_path / "1").mkdir()
    first = Run(tmp_path / "0", goal, seed=5)
    assert first.finish() == 0, "\n".join(first.lines[-20:])
    summary_a, dir_a = first.summary()
    second = Run(tmp_path / "1", goal, seed=5)
    wait_until_armed(second.url)
    # Over and over until the run ends: twin time runs at the host's pace, so one pass could end before the run
    # decides anything.
    stop = threading.Event()
    passes = []

    def replay():
        while not stop.is_set():
            player = subprocess.Popen([lcm_tool("lcm-logplayer"), "-l", second.url,
                                       str(dir_a / "run.lcmlog")], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL)
            while player.poll() is None and not stop.is_set():
                time.sleep(0.05)
            cut = player.poll() is None  # the run ended mid-pass: a pass lasts the old run's twin time
            if cut:
                player.kill()
            player.wait()
            passes.append((player.returncode, cut))

    replayer = threading.Thread(target=replay, daemon=True)
    replayer.start()
    try:
        assert second.finish() == 0, "\n".join(second.lines[-20:])
    finally:
        stop.set()
        replayer.join(timeout=10)
    assert passes and all(rc == 0 for rc, cut in passes if not cut), f"lcm-logplayer failed: {passes}"
    summary_b, dir_b = second.summary()
    clocks = [ecs_lcm.twin_clock_t.decode(ev.data) for ev in lcm.EventLog(str(dir_b / "run.lcmlog"), "r")
              if ev.channel == channels.TWIN_CLOCK]
    assert len({c.utime - 1000 * c.tick for c in clocks}) == 2, "the replay did not reach the new run's bus"
    replayed = target_sessions(dir_a)
    assert replayed & target_sessions(dir_b), "no replayed target reached the new run's bus"
    a, b = ee_targets(dir_a), ee_targets(dir_b, skip_sessions=replayed)  # the new run's own targets
    assert a.shape == b.shape and np.abs(a - b).max() <= 1e-9
    assert round(summary_a["iou"], 4) == round(summary_b["iou"], 4)


def test_a_killed_runtime_takes_its_stack_with_it(tmp_path):
    """SIGKILL of ecs-runtime (no handler runs): its ecs-sim, firmware_bridge and ecs-ft die with it (the kernel's
    parent-death signal), so nothing of the stack is left holding the bus or the arm."""
    run = Run(tmp_path, goal_file(tmp_path, 4))
    wait_until_armed(run.url)
    children = [run.child(name) for name in MODULES]
    run.proc.kill()
    run.finish()
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and any(Path(f"/proc/{pid}").exists() for pid in children):
        time.sleep(0.05)
    left = [pid for pid in children if Path(f"/proc/{pid}").exists()
            and Path(f"/proc/{pid}/stat").read_text().split(") ")[-1][0] != "Z"]
    assert not left, f"left running after ecs-runtime was killed: {left}"


def test_two_stacks_at_once_keep_to_themselves(tmp_path):
    goal = goal_file(tmp_path, 4)
    runs = []
    for k in range(2):
        (tmp_path / str(k)).mkdir()
        runs.append(Run(tmp_path / str(k), goal, private=False))
    for run in runs:
        assert run.finish() == 0, "\n".join(run.lines[-20:])
    epochs = []
    for run in runs:
        summary, run_dir = run.summary()
        assert summary["exit_reason"] == "goal reached"
        clocks = [ecs_lcm.twin_clock_t.decode(ev.data) for ev in lcm.EventLog(str(run_dir / "run.lcmlog"), "r")
                  if ev.channel == channels.TWIN_CLOCK]
        run_epochs = {c.utime - 1000 * c.tick for c in clocks}
        assert len(run_epochs) == 1, "one run's log holds another twin's clock"
        epochs.append(run_epochs.pop())
        assert any("LCM bus" in line for line in run.lines)
    assert epochs[0] != epochs[1]
