"""A job never adopts a stack it did not start unless told to (--attach), and then only one that runs its config;
a child that cannot start stops the ones started before it."""
import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("mujoco")

from bridge_harness import (KEY_FILE, Processes, Recorder, free_udp_port, overrides, private_lcm_url,  # noqa: E402
                            stack_sets, start_bridge, start_sim)
from ecs_runtime import channels  # noqa: E402
from test_runtime import short_goal  # noqa: E402


@pytest.fixture()
def hand_started(request):
    """ecs-sim, firmware_bridge and ecs-ft started by hand on a bus of their own, as a user would; extra overrides
    for all of them from the test's parameter."""
    extra = tuple(getattr(request, "param", ()))
    url, port = private_lcm_url(), free_udp_port()
    procs = Processes()
    rec = Recorder(url)
    start_sim(procs, url, port, extra)
    start_bridge(procs, url, port, extra)
    procs.start([sys.executable, "-m", "ecs_runtime.ft_node", *overrides(url, port, extra)], "ecs-ft")
    try:
        rec.wait_for(lambda: {m.process for _, m in rec.get(channels.HEARTBEAT)} >=
                     {"ecs-sim", "firmware_bridge", "ecs-ft"}, 30.0, "the hand-started stack")
        yield {"url": url, "port": port, "rec": rec}
    finally:
        procs.stop_all()
        rec.close()


def runtime(tmp_path, stack, *args):
    cmd = [sys.executable, "-m", "ecs_runtime.runtime", "--goal", str(short_goal(tmp_path, lines=2)), *args]
    for s in (*stack_sets(stack["url"], stack["port"]), f"bridge.auth_key_file={KEY_FILE}",
              f'runtime.out_dir="{tmp_path / "runs"}"'):
        cmd += ["--set", s]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240, cwd=tmp_path)
    runs = sorted((tmp_path / "runs").glob("*"))
    return proc, (json.loads((runs[-1] / "summary.json").read_text()) if runs else None)


def test_a_stack_someone_else_started_is_not_adopted_without_attach(tmp_path, hand_started):
    proc, summary = runtime(tmp_path, hand_started)
    assert proc.returncode == 1 and "--attach" in proc.stderr and "did not start" in proc.stderr, proc.stderr
    assert summary["exit_reason"] == "cell" and summary["steps"] == 0


@pytest.mark.parametrize("hand_started", [("bridge.guard.max_force_n=25.0",)], indirect=True)
def test_attach_refuses_a_stack_that_runs_another_config(tmp_path, hand_started):
    proc, summary = runtime(tmp_path, hand_started, "--attach")
    assert proc.returncode == 1 and "runs another config than this job's" in proc.stderr, proc.stderr
    assert summary["steps"] == 0


def test_attach_uses_a_stack_that_runs_the_same_config(tmp_path, hand_started):
    proc, summary = runtime(tmp_path, hand_started, "--attach")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert summary["exit_reason"] == "goal reached"


def test_on_hardware_the_job_starts_nothing_and_asks_for_no_twin():
    from ecs_runtime.config import EcsConfig, default_config_path, load_config
    from ecs_runtime.launcher import Cell, CellError
    path = default_config_path().parent / "hardware.toml"
    config = load_config(EcsConfig, path, ["lcm.url=memq://"])
    with pytest.raises(CellError, match="not running: firmware_bridge, ecs-ft") as error:
        with Cell(config, path, ["lcm.url=memq://"], need=("sim", "bridge", "ft")):
            pass
    assert "ecs-sim" not in str(error.value)


def test_attach_takes_the_heartbeats_it_has_heard_and_waits_for_no_more(tmp_path, monkeypatch):
    """Each process of the stack beats once, before the job looks (and never again here): the job attaches on
    those, it does not wait a period (or, for silent ones, its 30 s timeout) for the next."""
    from ecs_runtime import auth, launcher
    from ecs_runtime.config import EcsConfig, config_fingerprint, default_config_path, load_config
    from ecs_runtime.ecs_lcm import heartbeat_t
    path = default_config_path().parent / "hardware.toml"
    sets = ["lcm.url=memq://", f"bridge.auth_key_file={auth.write_key_file(tmp_path / 'arm.key')}"]
    config = load_config(EcsConfig, path, sets)

    def heard_once(bus, window_s=1.5, more_s=2.5, enough=()):
        beats = {}
        for name in enough:
            msg = heartbeat_t()
            msg.process, msg.pid, msg.state = name, os.getpid(), heartbeat_t.STATE_RUNNING
            msg.config_sha256 = config_fingerprint(path, sets)
            beats[name] = msg
        return beats
    monkeypatch.setattr(launcher, "live_processes", heard_once)
    wait_live = launcher.Cell._wait_live  # a job that waited for more would fail in 0.5 s, not 30
    monkeypatch.setattr(launcher.Cell, "_wait_live", lambda self, mirror, seen, timeout_s=30.0:
                        wait_live(self, mirror, seen, 0.5))
    with launcher.Cell(config, path, sets, need=("bridge", "ft")) as cell:
        assert cell.attach
