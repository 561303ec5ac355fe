"""firmware_bridge built against libfranka 0.9.2 (make franka), its franka backend pointed at a fake FCI peer that
speaks libfranka's protocol on 127.0.0.1 (firmware_bridge/test/franka/), with a fake NetFT box: the guard's limits hold
on that path as on the twin's. Skipped where the franka build is missing."""
import signal
import subprocess
import time

import numpy as np
import pytest

from bridge_harness import (FakeNetFt, Processes, Recorder, arm, free_udp_port, output, private_lcm_url, start_bridge,
                            target, twin_utime)
from ecs_runtime import channels, ecs_lcm
from ecs_runtime.bridge_process import BRIDGE_BIN_ENV, CHECKOUT_BUILDS

FRANKA_BUILD = CHECKOUT_BUILDS["franka"].parent
FAKE_FCI = FRANKA_BUILD / "fake_fci_server"
MODEL = FRANKA_BUILD / "libecs_fake_fcimodels.so"
START = (0.4, 0.0, 0.3)  # the fake arm's end effector, base frame
SESSION = 41
# A ceiling 5 mm above the fake arm, as tests/test_bridge_integration.py's LOW_CEILING is above the twin's.
CEILING = f"bridge.guard.workspace_max_m=[0.85, 0.4, {START[2] + 0.005}]"
R = ecs_lcm.robot_state_t

pytestmark = pytest.mark.skipif(not FAKE_FCI.is_file(), reason=f"no franka build at {FRANKA_BUILD} (make franka)")


@pytest.fixture()
def panda(monkeypatch):
    fci = subprocess.Popen([str(FAKE_FCI), str(MODEL), *map(str, START)], stdout=subprocess.PIPE, text=True)
    assert "listening" in fci.stdout.readline()
    url, port = private_lcm_url(), free_udp_port()
    box, rec, procs = FakeNetFt(port), Recorder(url), Processes()
    monkeypatch.setenv(BRIDGE_BIN_ENV, str(CHECKOUT_BUILDS["franka"]))
    bridge = start_bridge(procs, url, port, ["bridge.backend=franka", "bridge.robot_ip=127.0.0.1",
                                             "bridge.franka.realtime_config=ignore", CEILING])
    try:
        rec.wait_for(lambda: (s := rec.latest(channels.ROBOT_STATE)) is not None
                     and s.robot_mode == R.MODE_MOVE, 20.0, "robot state from libfranka")
        rec.wait_for(lambda: (w := rec.latest(channels.WRENCH_RAW)) is not None and w.sensor_status == 0, 10.0,
                     "F/T stream")
        time.sleep(0.2)  # the tare buffer
        yield rec, bridge, fci
    except AssertionError:
        raise AssertionError("start-up failed:\n" + output(bridge)) from None
    finally:
        procs.stop_all()
        rec.close()
        box.close()
        fci.terminate()
        fci.wait(timeout=10)


def position(rec):
    return np.array(rec.latest(channels.ROBOT_STATE).ee_position_m)


def test_the_franka_bridge_moves_on_a_good_target_and_refuses_one_outside_the_workspace(panda):
    rec, bridge, _ = panda
    arm(rec, SESSION)
    q = list(rec.latest(channels.ROBOT_STATE).ee_quaternion_wxyz)
    start = position(rec)
    assert np.linalg.norm(start - START) < 1e-6
    goal = start + [0.004, 0.0, 0.0]
    rec.publish(channels.EE_TARGET, target(SESSION, 1, goal, q, twin_utime(rec)))
    rec.wait_for(lambda: np.linalg.norm(position(rec) - goal) < 1e-3, 10.0, "the arm to reach the target")
    here = position(rec)
    before = rec.latest(channels.ROBOT_STATE).num_rejected
    rec.publish(channels.EE_TARGET, target(SESSION, 2, here + [0, 0, 0.01], q, twin_utime(rec)))
    state = rec.wait_for(lambda: (s := rec.latest(channels.ROBOT_STATE)).num_rejected > before and s, 5.0,
                         "the rejection")
    # What tests/test_bridge_integration.py's twin gets for the same target under its ceiling.
    assert state.last_rejection == R.REJECT_OUTSIDE_WORKSPACE and state.last_rejected_seq == 2
    assert state.last_accepted_seq == 1
    assert any(m.code == ecs_lcm.fault_t.FAULT_COMMAND_REJECTED for _, m in rec.get(channels.FAULT))
    time.sleep(0.3)
    assert np.linalg.norm(position(rec) - here) < 1e-3  # nothing moved
    assert bridge.poll() is None, output(bridge)


def faults(rec, code):
    return [m for _, m in rec.get(channels.FAULT) if m.code == code]


def request(rec, kind):
    msg = ecs_lcm.bridge_request_t()
    msg.utime, msg.session_id, msg.request, msg.reason = twin_utime(rec), SESSION, kind, "test"
    rec.publish(channels.BRIDGE_REQUEST, msg)


def test_a_reflex_is_a_latched_fault_until_recovered_then_the_arm_moves_again(panda):
    rec, bridge, fci = panda
    arm(rec, SESSION)
    fci.send_signal(signal.SIGUSR1)  # the robot stops itself
    rec.wait_for(lambda: faults(rec, ecs_lcm.fault_t.FAULT_ARM_REFLEX), 10.0, "a reflex fault")
    reflex = faults(rec, ecs_lcm.fault_t.FAULT_ARM_REFLEX)[0]
    assert reflex.latched and "cartesian_reflex" in reflex.message, reflex.message
    rec.wait_for(lambda: rec.latest(channels.ROBOT_STATE).guard_state == R.GUARD_FAULT, 5.0, "the guard in FAULT")
    q = list(rec.latest(channels.ROBOT_STATE).ee_quaternion_wxyz)
    here = position(rec)
    rec.publish(channels.EE_TARGET, target(SESSION, 1, here + [0.003, 0, 0], q, twin_utime(rec)))
    time.sleep(0.3)
    assert rec.latest(channels.ROBOT_STATE).last_accepted_seq == 0  # nothing moves in a reflex
    # Asked again every 0.5 s until it is reported, as arm() does: on a loaded host the request's stamp (the
    # recorder's latest state) can be older than the bridge's command age by the time it arrives, and it is dropped
    # (a one-shot request timed out here beside the twin-time acceptance runs and a second suite).
    deadline = time.monotonic() + 20.0
    recovered = lambda: any(m.code == ecs_lcm.fault_t.FAULT_CLEARED and "recovered" in m.message
                            for _, m in rec.get(channels.FAULT))
    while not recovered():
        assert time.monotonic() < deadline, "the bridge did not report a recovery within 20 s"
        request(rec, ecs_lcm.bridge_request_t.REQUEST_RECOVER)
        try:
            rec.wait_for(recovered, 0.5, "the recovery")
        except AssertionError:
            pass
    arm(rec, SESSION + 1)
    goal = position(rec) + [0.003, 0, 0]
    rec.publish(channels.EE_TARGET, target(SESSION + 1, 1, goal, q, twin_utime(rec)))
    rec.wait_for(lambda: np.linalg.norm(position(rec) - goal) < 1e-3, 10.0, "a new motion after recovery")
    assert bridge.poll() is None, output(bridge)


def test_a_lost_robot_is_a_latched_link_fault_and_the_bridge_exits(panda):
    rec, bridge, fci = panda
    fci.kill()  # the robot's end of the connection is gone at once
    rec.wait_for(lambda: faults(rec, ecs_lcm.fault_t.FAULT_ARM_LINK_LOST), 20.0, "a link fault")
    assert faults(rec, ecs_lcm.fault_t.FAULT_ARM_LINK_LOST)[0].latched
    assert bridge.wait(timeout=30) == 1, output(bridge)
