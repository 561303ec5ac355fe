"""ecs-sim speaks what the hardware speaks: NetFT RDT on 127.0.0.1, LCM clouds, the arm link (memq:// bus)."""
import os
import socket
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from ecs_runtime import channels, ecs_lcm  # noqa: E402
from ecs_runtime.bus import now_utime, open_bus  # noqa: E402
from ecs_runtime.config import EcsConfig, load_config  # noqa: E402
from ecs_runtime.sim import netft  # noqa: E402
from ecs_runtime.sim import process as sim_process  # noqa: E402
from ecs_runtime.sim.process import SimProcess  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture()
def sim():
    cfg = load_config(EcsConfig, None, ["lcm.url=memq://", "sim.camera.rate_hz=20"])
    bus = open_bus("memq://")
    process = SimProcess(cfg, bus, netft_port=0)  # ephemeral port on 127.0.0.1
    yield process, bus
    process.close()


def udp_client(timeout_s=1.0):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(timeout_s)
    return sock


def drain(sock):
    packets = []
    sock.setblocking(False)
    while True:
        try:
            packets.append(sock.recvfrom(128)[0])
        except BlockingIOError:
            return packets


def test_rdt_records_decode_independently_and_match_the_sensor(sim):
    process, _ = sim
    client = udp_client()
    client.sendto(struct.pack("!HHI", 0x1234, 0x0002, 50), ("127.0.0.1", process.netft.port))
    sent = []
    original = process.netft.publish

    def spy(wrench):
        if process.netft.streaming:
            sent.append(np.array(wrench))
        original(wrench)

    process.netft.publish = spy
    process.run(sim_duration_s=0.2, paced=False)
    packets = drain(client)
    assert len(packets) == 50, "sample_count=50 must stop after 50 records"
    cpf, cpt = process.cfg.ft.counts_per_force, process.cfg.ft.counts_per_torque
    previous = None
    for packet, wrench in zip(packets, sent):
        assert len(packet) == 36
        rdt_seq, ft_seq, status, *counts = struct.unpack("!3I6i", packet)
        assert status == 0
        if previous is not None:
            assert rdt_seq == previous + 1
        previous = rdt_seq
        decoded = np.array(counts[:3]) / cpf, np.array(counts[3:]) / cpt
        np.testing.assert_allclose(decoded[0], wrench[:3], atol=1.0 / cpf)
        np.testing.assert_allclose(decoded[1], wrench[3:], atol=1.0 / cpt)
    assert cpf != cpt, "the twin's config uses distinct scales so a swapped or hard-coded scale shows"


def test_rdt_stop_and_software_bias(sim):
    process, _ = sim
    client = udp_client()
    addr = ("127.0.0.1", process.netft.port)
    client.sendto(netft.encode_request(netft.CMD_START_REALTIME), addr)
    process.run(sim_duration_s=0.05, paced=False)
    client.sendto(netft.encode_request(netft.CMD_SET_SOFTWARE_BIAS), addr)
    process.run(sim_duration_s=0.05, paced=False)
    drain(client)
    process.run(sim_duration_s=0.05, paced=False)
    _, _, _, wrench = netft.decode_record(drain(client)[-1], process.cfg.ft.counts_per_force,
                                          process.cfg.ft.counts_per_torque)
    assert np.linalg.norm(wrench[:3]) < 0.5  # biased to about zero (noise remains)
    client.sendto(netft.encode_request(netft.CMD_STOP), addr)
    process.run(sim_duration_s=0.05, paced=False)
    drain(client)
    process.run(sim_duration_s=0.05, paced=False)
    assert drain(client) == []


def test_malformed_rdt_requests_are_counted_and_ignored(sim):
    process, _ = sim
    client = udp_client()
    addr = ("127.0.0.1", process.netft.port)
    for junk in (b"", b"\x12", struct.pack("!HHI", 0xBEEF, 2, 0), struct.pack("!HHI", 0x1234, 0x77, 0)):
        client.sendto(junk, addr)
    process.run(sim_duration_s=0.05, paced=False)
    assert process.netft.rejected == 4
    assert not process.netft.streaming


def collect(bus, channel):
    got = []
    bus.subscribe(channel, lambda ch, data: got.append(channels.decode(ch, data)))
    return got


def test_arm_link_moves_the_ee_and_reports_state(sim):
    process, bus = sim
    states = collect(bus, channels.TWIN_ARM_STATE)
    start = process.twin.ee_pose()
    msg = ecs_lcm.arm_setpoint_t()
    msg.utime, msg.seq = now_utime(), 1
    msg.position_m = list(start[:3, 3] + [0.0, 0.02, 0.03])
    msg.quaternion_wxyz = list(process.twin.data.xquat[process.twin.ee_body])
    bus.publish(channels.TWIN_ARM_SETPOINT, msg.encode())
    process.run(sim_duration_s=1.0, paced=False)
    bus.handle_timeout(0)
    while bus.handle_timeout(0) > 0:
        pass
    assert states, "no arm state published"
    last = states[-1]
    np.testing.assert_allclose(last.ee_position_m, msg.position_m, atol=1e-3)
    assert last.last_setpoint_seq == 1


def test_camera_clouds_scans_and_truth_are_published(sim):
    process, bus = sim
    clouds, scans, truth = (collect(bus, c) for c in (channels.CAMERA_CLOUD, channels.SCANNER_CLOUD,
                                                        channels.TWIN_CONTACT_TRUTH))
    request = ecs_lcm.scan_request_t()
    request.request_id = 42
    bus.publish(channels.SCANNER_REQUEST, request.encode())
    process.run(sim_duration_s=0.2, paced=False)
    while bus.handle_timeout(0) > 0:
        pass
    assert len(clouds) >= 3 and [c.seq for c in clouds] == list(range(1, len(clouds) + 1))
    points = np.frombuffer(clouds[-1].data, "<f4").reshape(-1, 3)
    assert clouds[-1].num_points == len(points) > 10000 and clouds[-1].frame == "camera"
    assert len(scans) == 1 and scans[0].seq == 42 and scans[0].frame == "base"
    assert truth and truth[-1].source == ecs_lcm.contact_state_t.SOURCE_GROUND_TRUTH


@pytest.mark.parametrize("channel, payload", [
    (channels.TWIN_ARM_SETPOINT, b"garbage"),
    (channels.TWIN_ARM_SETPOINT, "nan"),
    (channels.TWIN_ARM_SETPOINT, "bad_quaternion"),
    (channels.TWIN_ARM_SETPOINT, "stale"),
    (channels.SCANNER_REQUEST, b"\x00" * 20),
])
def test_malformed_messages_are_counted_and_the_twin_keeps_running(sim, channel, payload):
    process, bus = sim
    before = process.twin.ee_pose()
    if payload == "stale":  # e.g. replayed from a log: a real setpoint, a second old
        msg = ecs_lcm.arm_setpoint_t()
        msg.utime, msg.position_m = now_utime() - 1_000_000, list(before[:3, 3] + [0.0, 0.0, 0.05])
        msg.quaternion_wxyz = list(process.twin.data.xquat[process.twin.ee_body])
        payload = msg.encode()
    if payload in ("nan", "bad_quaternion"):
        msg = ecs_lcm.arm_setpoint_t()
        msg.position_m = [float("nan"), 0.0, 0.0] if payload == "nan" else list(before[:3, 3])
        msg.quaternion_wxyz = [1.0, 0.0, 0.0, 0.0] if payload == "nan" else [2.0, 0.0, 0.0, 0.0]
        payload = msg.encode()
    bus.publish(channel, payload)
    stats = process.run(sim_duration_s=0.1, paced=False)
    assert stats["rejected"] == {channel: 1}
    assert stats["sim_s"] > 0.09
    np.testing.assert_allclose(process.twin.ee_pose()[:3, 3], before[:3, 3], atol=1e-3)


def test_the_longest_wait_between_arm_states_is_reported(sim):
    process, _ = sim
    now = [0.0]
    physics_step = process.twin.physics_step

    def step(n):  # each control tick takes 1 ms of "wall time", the 30th one 60 ms
        physics_step(n)
        now[0] += 0.060 if round(process.twin.data.time * 1e3) == 30 else 0.001
    process.twin.physics_step = step
    stats = process.run(sim_duration_s=0.1, paced=False, clock=lambda: now[0])
    assert stats["longest_arm_state_gap_ms"] == pytest.approx(60.0, abs=0.2)
    assert stats["arm_state_gaps_over_20ms"] == 1


def scheduling_in_a_child(priority: int) -> str:
    code = ("import os; from ecs_runtime.sim.process import use_realtime_priority; "
            f"print(use_realtime_priority({priority})); print(os.sched_getscheduler(0) == os.SCHED_FIFO)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_realtime_priority_zero_keeps_the_default_scheduler():
    assert scheduling_in_a_child(0).splitlines() == ["default scheduler (sim.realtime_priority = 0)", "False"]


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root here")
def test_realtime_priority_is_taken_with_the_privilege():
    assert scheduling_in_a_child(10).splitlines() == ["SCHED_FIFO 10", "True"]


def test_a_refused_realtime_priority_is_reported(monkeypatch):
    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(sim_process.os, "sched_setscheduler", refuse)
    assert "needs root or CAP_SYS_NICE" in sim_process.use_realtime_priority(10)
