"""firmware_bridge + the twin as real processes, LCM on loopback (a private port), NetFT on 127.0.0.1."""
import math
import signal
import subprocess
import time

import lcm

import numpy as np
import pytest

pytest.importorskip("mujoco")

from bridge_harness import (CONFIG, Processes, Recorder, arm, free_udp_port, lcm_tool, output,  # noqa: E402
                            private_lcm_url, start_bridge, start_sim, target, twin_utime)
from ecs_runtime import channels, ecs_lcm  # noqa: E402
from ecs_runtime.config import EcsConfig, config_fingerprint, load_config  # noqa: E402

SESSION = 7001


# The twin's start pose puts the flange at z = 0.090 m; a ceiling 5 mm above it lets a small step leave the box.
LOW_CEILING = "bridge.guard.workspace_max_m=[0.85, 0.4, 0.095]"


@pytest.fixture()
def cell(request):
    url, port = private_lcm_url(), free_udp_port()
    procs = Processes()
    rec = Recorder(url)
    sim = start_sim(procs, url, port)
    bridge = start_bridge(procs, url, port, getattr(request, "param", ()))
    try:
        rec.wait_for(lambda: (s := rec.latest(channels.ROBOT_STATE)) is not None
                     and s.robot_mode == ecs_lcm.robot_state_t.MODE_MOVE, 20.0, "robot state from the twin")
        rec.wait_for(lambda: (w := rec.latest(channels.WRENCH_RAW)) is not None
                     and w.sensor_status == ecs_lcm.wrench_t.SENSOR_OK, 5.0, "F/T stream")
        time.sleep(0.2)  # let the tare buffer fill
        yield {"url": url, "rec": rec, "sim": sim, "bridge": bridge, "procs": procs, "netft_port": port}
    except AssertionError:
        raise AssertionError("start-up failed:\n" + output(sim) + output(bridge))
    finally:
        procs.stop_all()
        rec.close()


def ee_position(rec):
    return np.array(rec.latest(channels.ROBOT_STATE).ee_position_m)


def ee_quaternion(rec):
    return list(rec.latest(channels.ROBOT_STATE).ee_quaternion_wxyz)


def test_a_target_moves_the_twin_ee_there(cell):
    rec = cell["rec"]
    arm(rec, SESSION)
    start = ee_position(rec)
    goal = start + [0.0, 0.015, 0.02]
    rec.publish(channels.EE_TARGET, target(SESSION, 1, goal, ee_quaternion(rec), twin_utime(rec)))
    rec.wait_for(lambda: np.linalg.norm(ee_position(rec) - goal) < 2e-3, 5.0, "the EE to reach the target")
    state = rec.latest(channels.ROBOT_STATE)
    assert state.last_accepted_seq == 1 and state.num_rejected == 0


def test_netft_stream_has_no_gaps_for_10_s(cell):
    rec = cell["rec"]
    rec.clear(channels.WRENCH_RAW)
    time.sleep(10.0)
    samples = [m for _, m in rec.get(channels.WRENCH_RAW)]
    seqs = np.array([m.rdt_sequence for m in samples], dtype=np.int64)
    gaps = int(np.sum(np.diff(seqs) - 1))
    loss = samples[-1].num_lost - samples[0].num_lost
    twin_s = (samples[-1].utime - samples[0].utime) * 1e-6  # the stream follows twin time, slower on a loaded host
    print(f"\nNetFT over 10 s of wall time ({twin_s:.1f} s of twin time): {len(samples)} records, {gaps} gaps seen "
          f"here, {loss} lost at the bridge ({loss / max(1, len(samples)) * 100:.3f} %)")
    assert twin_s > 1.0 and len(samples) >= round(twin_s * 1000)  # 1 kHz of twin time, every record
    assert loss == 0 and gaps == 0
    assert all(m.sensor_status == ecs_lcm.wrench_t.SENSOR_OK for m in samples)


def test_killing_the_twin_raises_a_fault_within_the_wall_limit(cell):
    rec = cell["rec"]
    limit_s = load_config(EcsConfig).bridge.twin_link_timeout_s
    arm(rec, SESSION)
    rec.clear(channels.FAULT)
    killed = time.monotonic()
    cell["sim"].send_signal(signal.SIGKILL)
    rec.wait_for(lambda: any(m.code == ecs_lcm.fault_t.FAULT_ARM_LINK_LOST for _, m in rec.get(channels.FAULT)),
                 limit_s + 2.0, "an arm-link fault")
    when, fault = next((t, m) for t, m in rec.get(channels.FAULT) if m.code == ecs_lcm.fault_t.FAULT_ARM_LINK_LOST)
    print(f"\nfault {1e3 * (when - killed):.0f} ms after the kill (limit {limit_s * 1e3:.0f} ms of wall time)")
    # Only time the bridge was running counts towards the limit: on a loaded host the fault may come later. The
    # silence starts at the last state heard, up to one keepalive (50 ms) before the kill.
    assert limit_s - 0.05 <= when - killed < limit_s + 2.0
    assert fault.latched and "ecs-sim" in fault.message
    rec.wait_for(lambda: rec.latest(channels.ROBOT_STATE) is not None, 1.0, "robot state")


def test_a_stall_of_the_whole_host_or_of_the_bridge_pauses_the_world(cell):
    """Twin time stands still while either side of the lockstep is held up: no fault, the arm does not move."""
    rec, sim, bridge = cell["rec"], cell["sim"], cell["bridge"]
    arm(rec, SESSION)
    rec.clear(channels.FAULT)
    for stopped in ((bridge, sim), (bridge,)):
        before = rec.latest(channels.TWIN_CLOCK).utime
        for proc in stopped:
            proc.send_signal(signal.SIGSTOP)
        time.sleep(0.6 if len(stopped) == 1 else 2.0)  # the bridge alone: within the twin's 1 s liveness limit
        paused = rec.latest(channels.TWIN_CLOCK)
        for proc in stopped:
            proc.send_signal(signal.SIGCONT)
        assert paused.utime - before < 100_000, "twin time ran on while the lockstep was held up"
        rec.wait_for(lambda: rec.latest(channels.TWIN_CLOCK).utime > paused.utime + 200_000, 5.0, "time to run again")
    errors = [m.message for _, m in rec.get(channels.FAULT) if m.severity == ecs_lcm.fault_t.SEVERITY_ERROR]
    assert errors == []
    assert rec.latest(channels.ROBOT_STATE).guard_state == ecs_lcm.robot_state_t.GUARD_ARMED


def test_the_twin_alone_going_quiet_is_caught(cell):
    rec, sim = cell["rec"], cell["sim"]
    arm(rec, SESSION)
    sim.send_signal(signal.SIGSTOP)
    try:
        rec.wait_for(lambda: any(m.code == ecs_lcm.fault_t.FAULT_ARM_LINK_LOST for _, m in rec.get(channels.FAULT)),
                     3.0, "an arm-link fault")
    finally:
        sim.send_signal(signal.SIGCONT)


def test_a_bridge_that_stops_answering_is_named_by_the_twin(cell):
    rec, bridge = cell["rec"], cell["bridge"]
    bridge.send_signal(signal.SIGKILL)
    rec.wait_for(lambda: any(m.source == "ecs-sim" and "firmware_bridge stopped answering" in m.message
                             for _, m in rec.get(channels.FAULT)), 3.0, "the twin to name the bridge")
    clock = rec.latest(channels.TWIN_CLOCK).utime
    rec.wait_for(lambda: rec.latest(channels.TWIN_CLOCK).utime > clock + 100_000, 3.0, "the twin to run on")


def test_a_bridge_restarted_after_a_crash_comes_back_disarmed(cell):
    """What a supervisor does (deploy/systemd/ecs-bridge.service: Restart=on-failure): the same command again. The
    session that was armed does not survive it; nothing moves until a client arms a new one."""
    rec, R = cell["rec"], ecs_lcm.robot_state_t
    arm(rec, SESSION)
    q, start = ee_quaternion(rec), ee_position(rec)
    rec.publish(channels.EE_TARGET, target(SESSION, 1, start + [0.004, 0, 0], q, twin_utime(rec)))
    rec.wait_for(lambda: rec.latest(channels.ROBOT_STATE).last_accepted_seq == 1, 5.0, "the first target")
    cell["bridge"].send_signal(signal.SIGKILL)
    cell["bridge"].wait(timeout=10)
    start_bridge(cell["procs"], cell["url"], cell["netft_port"])
    state = rec.wait_for(lambda: (s := rec.latest(channels.ROBOT_STATE)).guard_state != R.GUARD_ARMED and s, 30.0,
                         "robot state from the restarted bridge")
    assert state.guard_state == R.GUARD_DISARMED and state.session_id != SESSION and state.last_accepted_seq == 0
    here = ee_position(rec)
    before = state.num_rejected
    rec.publish(channels.EE_TARGET, target(SESSION, 2, here + [0.004, 0, 0], q, twin_utime(rec)))  # the old run's next
    state = rec.wait_for(lambda: (s := rec.latest(channels.ROBOT_STATE)).num_rejected > before and s, 5.0,
                         "the old session's target rejected")
    assert state.last_rejection == R.REJECT_NOT_ARMED
    assert np.linalg.norm(ee_position(rec) - here) < 1e-3
    arm(rec, SESSION + 1)  # the runtime arms again: only then does a target move the arm
    rec.publish(channels.EE_TARGET, target(SESSION + 1, 1, here + [0.004, 0, 0], q, twin_utime(rec)))
    rec.wait_for(lambda: np.linalg.norm(ee_position(rec) - (here + [0.004, 0, 0])) < 1e-3, 5.0, "the new session")


def bad_targets(position, quaternion, now):
    """(name, message, expected rejection) for every kind of bad target, from an armed session at seq 1.

    Each would be accepted but for its one fault (the workspace case under LOW_CEILING)."""
    q = quaternion
    R = ecs_lcm.robot_state_t
    near = position + [0.005, 0, 0]
    return [
        ("repeated sequence", target(SESSION, 1, near, q, now), R.REJECT_OLD_SEQUENCE),
        ("lower sequence", target(SESSION, 0, near, q, now), R.REJECT_OLD_SEQUENCE),
        ("stale timestamp", target(SESSION, 10, near, q, now - 2_000_000), R.REJECT_TOO_OLD),
        ("NaN", target(SESSION, 11, [math.nan, near[1], near[2]], q, now), R.REJECT_NOT_FINITE),
        ("10 cm jump", target(SESSION, 12, position + [0.1, 0, 0], q, now), R.REJECT_STEP_TOO_LARGE),
        ("outside the workspace", target(SESSION, 13, position + [0, 0, 0.01], q, now), R.REJECT_OUTSIDE_WORKSPACE),
        ("wrong session", target(SESSION + 1, 14, near, q, now), R.REJECT_WRONG_SESSION),
    ]


@pytest.mark.parametrize("cell", [(LOW_CEILING,)], indirect=True)
def test_bad_targets_are_rejected_and_nothing_moves(cell):
    rec = cell["rec"]
    arm(rec, SESSION)
    q = ee_quaternion(rec)
    start = ee_position(rec)
    first = start + [0.003, 0, 0]  # one good target, so "repeated" and "lower" have something to repeat
    rec.publish(channels.EE_TARGET, target(SESSION, 1, first, q, twin_utime(rec)))
    rec.wait_for(lambda: np.linalg.norm(ee_position(rec) - first) < 1e-3, 5.0, "the first target")
    time.sleep(0.3)
    here = ee_position(rec)
    for name, _, expected in bad_targets(here, q, 0):
        before = rec.latest(channels.ROBOT_STATE).num_rejected
        msg = dict((n, m) for n, m, _ in bad_targets(here, q, twin_utime(rec)))[name]
        rec.publish(channels.EE_TARGET, msg)
        state = rec.wait_for(lambda: (s := rec.latest(channels.ROBOT_STATE)).num_rejected > before and s, 2.0,
                             f"rejection of the {name} target")
        assert state.last_rejection == expected, name
        assert state.last_accepted_seq == 1, name
        if msg.session_id == SESSION:  # the sender's own answer; another session's target is not ours to answer
            assert state.last_rejected_seq == msg.seq, name
    time.sleep(0.3)
    assert np.linalg.norm(ee_position(rec) - here) < 1e-3
    assert any(m.code == ecs_lcm.fault_t.FAULT_COMMAND_REJECTED for _, m in rec.get(channels.FAULT))


def test_only_the_holder_of_the_arm_key_commands_the_arm(cell):
    """The session id is on the bus for all to read; without the key, nothing it sends counts."""
    rec = cell["rec"]
    arm(rec, SESSION)
    q, start = ee_quaternion(rec), ee_position(rec)
    R = ecs_lcm.robot_state_t
    stranger = bytes(range(32))
    intruders = [
        ("unsigned in-step target", lambda: rec.publish(channels.EE_TARGET, target(
            SESSION, 1, start + [0.005, 0, 0], q, twin_utime(rec)), key=None)),
        ("target signed with another key", lambda: rec.publish(channels.EE_TARGET, target(
            SESSION, 2, start + [0.005, 0, 0], q, twin_utime(rec)), key=stranger)),
        ("seq = INT64_MAX, to lock the client out", lambda: rec.publish(channels.EE_TARGET, target(
            SESSION, 2**63 - 1, start, q, twin_utime(rec)), key=None)),
    ]
    for name, send in intruders:
        before = rec.latest(channels.ROBOT_STATE).num_rejected
        send()
        state = rec.wait_for(lambda: (s := rec.latest(channels.ROBOT_STATE)).num_rejected > before and s, 5.0, name)
        assert state.last_rejection == R.REJECT_BAD_MAC and state.last_accepted_seq == 0, name
        assert state.last_rejected_seq == 0, f"{name}: taken for the session's own target"
    for request in (ecs_lcm.bridge_request_t.REQUEST_DISARM, ecs_lcm.bridge_request_t.REQUEST_ARM):
        req = ecs_lcm.bridge_request_t()
        req.utime, req.session_id, req.request, req.reason = twin_utime(rec), SESSION + 9, request, "intruder"
        rec.publish(channels.BRIDGE_REQUEST, req, key=stranger)
    rec.wait_for(lambda: any("not signed with the arm key" in m.message for _, m in rec.get(channels.FAULT)), 5.0,
                 "the unsigned requests reported")
    state = rec.latest(channels.ROBOT_STATE)
    assert state.guard_state == R.GUARD_ARMED and state.session_id == SESSION
    assert np.linalg.norm(ee_position(rec) - start) < 1e-3
    # The key holder's own next target, seq 1, is accepted: nobody locked it out.
    goal = start + [0.004, 0, 0]
    rec.publish(channels.EE_TARGET, target(SESSION, 1, goal, q, twin_utime(rec)))
    rec.wait_for(lambda: np.linalg.norm(ee_position(rec) - goal) < 1e-3, 5.0, "the key holder's target")


def test_replaying_a_log_while_armed_moves_nothing(cell, tmp_path):
    rec, url = cell["rec"], cell["url"]
    log_path = tmp_path / "earlier.lcmlog"
    # An earlier run, recorded by lcm-logger as a user would (every channel). A recorder in this test's Python
    # thread fell behind the 1 kHz streams on a loaded host and lost some of the targets it was to record.
    logger = subprocess.Popen([lcm_tool("lcm-logger"), f"--lcm-url={url}", "-f", str(log_path)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        rec.wait_for(lambda: log_path.exists(), 10.0, "lcm-logger to start")
        arm(rec, SESSION)
        start = ee_position(rec)
        q = ee_quaternion(rec)
        for seq in range(1, 6):  # five accepted targets, 5 mm apart
            rec.publish(channels.EE_TARGET, target(SESSION, seq, start + [0, 0.005 * seq, 0], q, twin_utime(rec)))
            time.sleep(0.2)
        rec.wait_for(lambda: rec.latest(channels.ROBOT_STATE).last_accepted_seq == 5, 3.0, "five targets")
        time.sleep(0.3)  # the logger's flush interval is 0.1 s
    finally:
        logger.send_signal(signal.SIGINT)
        logger.wait(timeout=10)
    recorded = [e for e in lcm.EventLog(str(log_path), "r") if e.channel == channels.EE_TARGET]
    assert recorded, "lcm-logger recorded none of the targets"
    time.sleep(0.5)
    arm(rec, SESSION + 1)  # a new session, armed
    here = ee_position(rec)
    rejected = rec.latest(channels.ROBOT_STATE).num_rejected
    # The commands of that run (its arm requests and targets): a replay of every channel doubles the bus's traffic for
    # its length. Replayed arm states and whole runs are the campaign's and test_twin_time's.
    subprocess.run([lcm_tool("lcm-logplayer"), f"--lcm-url={url}", "-e",
                    f"^({channels.EE_TARGET}|{channels.BRIDGE_REQUEST})$", str(log_path)], timeout=60,
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # Judged on the bridge's clock: the replayed targets are in its socket when the replay ends, and it handles what
    # has arrived before it answers the next tick; 60 s of wall time only bounds a hang (a starved host is slow).
    replay_end = twin_utime(rec)
    state = rec.wait_for(lambda: (s := rec.latest(channels.ROBOT_STATE)).utime > replay_end + 1_000_000 and s, 60.0,
                         "a second of twin time after the replay")
    assert state.num_rejected - rejected >= len(recorded), \
        f"{state.num_rejected - rejected} of the {len(recorded)} replayed targets rejected"
    # Also when the replay comes within the command age (twin time runs slow on a loaded host): the replayed arm
    # request cannot bring the ended session back.
    assert state.last_accepted_seq == 0 and state.session_id == SESSION + 1
    assert np.linalg.norm(ee_position(rec) - here) < 1e-3


@pytest.mark.parametrize("cell", [(), (LOW_CEILING,)], indirect=True)
def test_every_process_reports_the_fingerprint_of_its_config(cell, request):
    """The bridge (C++) and ecs-sim (Python) compute one fingerprint for one config; a stack's own bus, ports and
    key do not change it, anything else does."""
    rec = cell["rec"]
    rec.wait_for(lambda: {m.process for _, m in rec.get(channels.HEARTBEAT)} >= {"ecs-sim", "firmware_bridge"}, 10.0,
                 "heartbeats of both")
    reported = {m.process: m.config_sha256 for _, m in rec.get(channels.HEARTBEAT)}
    bridge_overrides = list(request.node.callspec.params["cell"])
    assert reported["ecs-sim"] == config_fingerprint(None, [])
    assert reported["firmware_bridge"] == config_fingerprint(CONFIG, bridge_overrides)
    assert (reported["firmware_bridge"] == reported["ecs-sim"]) == (not bridge_overrides)
