"""ecs-sim speaks what the hardware speaks: NetFT RDT on 127.0.0.1, LCM clouds, the arm link (memq:// bus)."""
import socket
import struct
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from ecs_runtime import channels, ecs_lcm  # noqa: E402
from ecs_runtime.bus import now_utime, open_bus  # noqa: E402
from ecs_runtime.config import EcsConfig, load_config  # noqa: E402
from ecs_twin import netft  # noqa: E402
from ecs_twin import process as sim_process  # noqa: E402
from ecs_twin.process import SimProcess  # noqa: E402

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
    setpoint = (list(start[:3, 3] + [0.0, 0.02, 0.03]), list(process.twin.data.xquat[process.twin.ee_body]))
    answered = answer_every_tick(bus, setpoint=setpoint)
    process.run(sim_duration_s=1.0, paced=False)
    bus.handle_timeout(0)
    while bus.handle_timeout(0) > 0:
        pass
    assert states, "no arm state published"
    last = states[-1]
    np.testing.assert_allclose(last.ee_position_m, setpoint[0], atol=1e-3)
    assert last.last_setpoint_seq == len(answered) - 1  # the state before the last answer


def test_camera_clouds_scans_and_truth_are_published(sim):
    process, bus = sim
    clouds, scans, truth = (collect(bus, c) for c in (channels.CAMERA_CLOUD, channels.SCANNER_CLOUD,
                                                        channels.TWIN_CONTACT_TRUTH))
    request = ecs_lcm.scan_request_t()
    request.utime, request.request_id = process.utime(), 42  # asked in this twin's time (a replayed one is not)
    bus.publish(channels.SCANNER_REQUEST, request.encode())
    process.run(sim_duration_s=0.2, paced=False)
    while bus.handle_timeout(0) > 0:
        pass
    assert len(clouds) >= 3 and [c.seq for c in clouds] == list(range(1, len(clouds) + 1))
    points = np.frombuffer(clouds[-1].data, "<f4").reshape(-1, 3)
    assert clouds[-1].num_points == len(points) > 10000 and clouds[-1].frame == "camera"
    assert len(scans) == 1 and scans[0].seq == 42 and scans[0].frame == "base"
    assert truth and truth[-1].source == ecs_lcm.contact_state_t.SOURCE_GROUND_TRUTH


def test_a_camera_request_is_answered_at_the_next_tick_besides_the_stream(sim):
    process, bus = sim
    clouds = collect(bus, channels.CAMERA_CLOUD)
    period_us = int(round(1e6 / process.cfg.camera.rate_hz))
    process.run(sim_duration_s=0.3 * period_us * 1e-6, paced=False)  # before the stream's first frame
    request = ecs_lcm.camera_request_t()
    request.utime, request.request_id = process.utime(), 1
    asked_at = process.utime()
    bus.publish(channels.CAMERA_REQUEST, request.encode())
    process.run(sim_duration_s=0.005, paced=False)
    while bus.handle_timeout(0) > 0:
        pass
    assert len(clouds) == 1 and 0 < clouds[0].utime - asked_at <= 2_000  # within two 1 ms ticks of the request
    process.run(sim_duration_s=period_us * 1e-6, paced=False)
    while bus.handle_timeout(0) > 0:
        pass
    assert len(clouds) == 2 and (clouds[1].utime - process.utime(0)) % period_us == 0  # the stream's own slot
    stale = ecs_lcm.camera_request_t()
    stale.utime = process.utime() - 5_000_000  # replayed from a log: not a request of this twin
    bus.publish(channels.CAMERA_REQUEST, stale.encode())
    stats = process.run(sim_duration_s=0.005, paced=False)
    assert stats["rejected"] == {channels.CAMERA_REQUEST: 1}


@pytest.mark.parametrize("channel, payload", [
    (channels.TWIN_ARM_SETPOINT, b"garbage"),
    (channels.TWIN_ARM_SETPOINT, "nan"),
    (channels.TWIN_ARM_SETPOINT, "bad_quaternion"),
    (channels.TWIN_ARM_SETPOINT, "stale"),
    (channels.SCANNER_REQUEST, b"\x00" * 20),
    (channels.CAMERA_REQUEST, b"\x00" * 20),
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


def answer_every_tick(bus, skip_from_tick=None, setpoint=None):
    """A bridge in miniature: answers each arm state with `setpoint` (position, quaternion), else where the EE is;
    none from skip_from_tick on."""
    answered = []

    def on_state(_c, data):
        state = ecs_lcm.arm_state_t.decode(data)
        if skip_from_tick is not None and state.tick >= skip_from_tick or (answered and answered[-1] == state.tick):
            return
        msg = ecs_lcm.arm_setpoint_t()
        msg.utime, msg.tick, msg.seq = state.utime, state.tick, len(answered) + 1
        msg.position_m, msg.quaternion_wxyz = setpoint or (list(state.ee_position_m), list(state.ee_quaternion_wxyz))
        bus.publish(channels.TWIN_ARM_SETPOINT, msg.encode())
        answered.append(state.tick)
    bus.subscribe(channels.TWIN_ARM_STATE, on_state)
    return answered


def test_lockstep_each_tick_is_answered_before_the_next(sim):
    process, bus = sim
    answered = answer_every_tick(bus)
    stats = process.run(sim_duration_s=0.2, paced=False)
    assert answered == list(range(len(answered))) and len(answered) >= 200
    assert process.bridge_coupled and stats["bridge_faults"] == 0 and stats["setpoint_gaps"] == 0


def test_a_bridge_that_stops_answering_is_named_and_the_twin_runs_on():
    cfg = load_config(EcsConfig, None, ["lcm.url=memq://", "sim.liveness_timeout_s=0.2"])
    bus = open_bus("memq://")
    process = SimProcess(cfg, bus, netft_port=0)
    faults = collect(bus, channels.FAULT)
    answer_every_tick(bus, skip_from_tick=10)
    stats = process.run(sim_duration_s=0.1, paced=False)
    process.close()
    while bus.handle_timeout(0) > 0:
        pass
    assert stats["bridge_faults"] == 1 and stats["sim_s"] >= 0.1
    assert stats["waited_for_bridge_s"] >= 0.2
    assert any("firmware_bridge stopped answering" in f.message and f.source == "ecs-sim" for f in faults)


def hold(process, until_tick, name="holder", owner=False, utime=None):
    msg = ecs_lcm.twin_hold_t()
    msg.utime = process.utime() if utime is None else utime
    msg.process, msg.pid, msg.owner = name, 1, owner
    msg.until_utime = msg.RELEASE if until_tick is None else process.utime(until_tick)
    return msg.encode()


def test_time_stands_at_a_hold_and_runs_on_when_it_is_released(sim):
    process, bus = sim
    clocks = collect(bus, channels.TWIN_CLOCK)
    bus.publish(channels.TWIN_HOLD, hold(process, 20))
    process.run(duration_s=0.3, paced=False)
    assert process.tick == 20
    while bus.handle_timeout(0) > 0:
        pass
    assert clocks[-1].tick == 20 and clocks[-1].waiting_for == "holder"
    bus.publish(channels.TWIN_HOLD, hold(process, None))
    process.run(sim_duration_s=0.05, paced=False)
    assert process.tick >= 70 and not process.holders


def test_a_twin_started_held_waits_for_the_owner_and_replayed_holds_are_refused():
    cfg = load_config(EcsConfig, None, ["lcm.url=memq://", "sim.start_held=true"])
    bus = open_bus("memq://")
    process = SimProcess(cfg, bus, netft_port=0)
    try:
        bus.publish(channels.TWIN_HOLD, hold(process, 50, name="ecs-ft"))  # not the owner: time stands
        bus.publish(channels.TWIN_HOLD, hold(process, 50, name="replayed", owner=True, utime=process.utime() - 5_000_000))
        process.run(duration_s=0.2, paced=False)
        assert process.tick == 0 and process.rejected == {channels.TWIN_HOLD: 1}
        bus.publish(channels.TWIN_HOLD, hold(process, 10, name="ecs-runtime", owner=True))
        process.run(duration_s=0.2, paced=False)
        assert process.tick == 10
    finally:
        process.close()


def test_a_silent_holder_lapses(sim, monkeypatch):
    process, bus = sim
    monkeypatch.setattr(sim_process, "HOLD_LAPSE_S", 0.2)
    faults = collect(bus, channels.FAULT)
    bus.publish(channels.TWIN_HOLD, hold(process, 5))
    stats = process.run(sim_duration_s=0.05, paced=False)
    while bus.handle_timeout(0) > 0:
        pass
    assert stats["lapsed_holds"] == 1 and process.tick >= 50
    assert any("its hold lapsed" in f.message for f in faults)


def test_realtime_factor_paces_twin_time():
    cfg = load_config(EcsConfig, None, ["lcm.url=memq://", "sim.realtime_factor=0.5", "sim.camera.rate_hz=1"])
    bus = open_bus("memq://")
    process = SimProcess(cfg, bus, netft_port=0)
    stats = process.run(sim_duration_s=0.1)
    process.close()
    assert stats["wall_s"] >= 0.19  # 0.1 s of twin time at half real time


def test_the_box_serves_its_configuration_page(sim):
    import urllib.error
    import urllib.request
    import xml.etree.ElementTree as ET

    process, _ = sim
    base = f"http://127.0.0.1:{process.netft.http_port}"
    page = ET.fromstring(urllib.request.urlopen(f"{base}/netftapi2.xml", timeout=5).read())
    assert float(page.findtext("cfgcpf")) == process.cfg.ft.counts_per_force
    assert float(page.findtext("cfgcpt")) == process.cfg.ft.counts_per_torque
    assert (page.findtext("scfgfu"), page.findtext("scfgtu")) == ("N", "N-m")
    assert page.findtext("prodname") == process.cfg.ft.product_name
    with pytest.raises(urllib.error.HTTPError, match="404"):
        urllib.request.urlopen(f"{base}/index.html", timeout=5)


@pytest.mark.parametrize("rate_hz", [1.0, 5.0])
def test_the_twin_beats_at_the_configured_heartbeat_rate_of_its_own_time(rate_hz):
    cfg = load_config(EcsConfig, None, ["lcm.url=memq://", f"heartbeat.rate_hz={rate_hz}"])
    bus = open_bus("memq://")
    beats = []
    bus.subscribe(channels.HEARTBEAT, lambda _c, data: beats.append(ecs_lcm.heartbeat_t.decode(data).utime))
    process = SimProcess(cfg, bus, netft_port=0)
    try:
        process.run(sim_duration_s=2.0, paced=False)
        while bus.handle_timeout(0):
            pass
    finally:
        process.close()
    # One a period of 2 s of twin time, tick 0 included (a slow host adds beats on the wall clock's period, never
    # fewer); at a fixed second it was 3 either way
    assert len(beats) >= 2 * rate_hz + 1, beats
