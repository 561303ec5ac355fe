"""firmware_bridge against a fake NetFT box (bridge_harness.FakeNetFt) that speaks real RDT over UDP on 127.0.0.1
and misbehaves on request, and serves its configuration page (netftapi2.xml) over HTTP on the same port number."""
import signal
import time

import pytest

from bridge_harness import (CPF, CPT, FakeNetFt, FakeTwin, Processes, Recorder, free_udp_port, output,
                            private_lcm_url, start_bridge)
from ecs_runtime import channels, ecs_lcm

F = ecs_lcm.fault_t


@pytest.fixture()
def rig():
    url, port = private_lcm_url(), free_udp_port()
    box = FakeNetFt(port)
    procs = Processes()
    rec = Recorder(url)
    twin = FakeTwin(url)  # the bridge ticks on arm states
    bridge = start_bridge(procs, url, port)
    try:
        rec.wait_for(lambda: (w := rec.latest(channels.WRENCH_RAW)) is not None and w.sensor_status == 0, 5.0,
                     "the bridge to stream")
        yield box, rec, bridge
    finally:
        procs.stop_all()
        twin.close()
        rec.close()
        box.close()


def faults(rec, code):
    return [m for _, m in rec.get(channels.FAULT) if m.code == code]


def test_counts_are_scaled_by_the_boxs_own_calibration(rig):
    _, rec, _ = rig
    w = rec.latest(channels.WRENCH_RAW)
    assert w.force_n == pytest.approx([0.5, -0.25, 2.0])
    assert w.torque_nm == pytest.approx([0.01, 0.02, -0.03])
    assert w.kind == ecs_lcm.wrench_t.KIND_RAW and w.frame == "ft_sensor"
    assert "calibration from the box (Fake Net F/T)" in output(rig[2])


@pytest.fixture()
def bare():
    """A bus, a fake twin and the harness; the test starts its own box and bridge."""
    url, port = private_lcm_url(), free_udp_port()
    procs, rec, twin, boxes = Processes(), Recorder(url), FakeTwin(url), []
    try:
        yield url, port, procs, rec, boxes
    finally:
        procs.stop_all()
        twin.close()
        rec.close()
        for box in boxes:
            box.close()


def test_an_override_the_box_contradicts_stops_the_bridge_before_it_streams(bare):
    url, port, procs, rec, boxes = bare
    boxes.append(FakeNetFt(port))
    bridge = start_bridge(procs, url, port, ["bridge.netft.counts_per_force=1000000.0",
                                             "bridge.netft.counts_per_torque=1000000.0"])  # the box says 2e6
    assert bridge.wait(timeout=60) == 1, output(bridge)
    assert "counts_per_torque = 1000000 in the config, but the box (Fake Net F/T) reports 2000000" in output(bridge)
    rec.wait_for(lambda: faults(rec, F.FAULT_FT_STATUS), 5.0, "the refusal on the bus")
    assert "NetFT calibration" in faults(rec, F.FAULT_FT_STATUS)[0].message
    assert rec.get(channels.WRENCH_RAW) == [] and boxes[0].commands == []  # nothing streamed


def test_a_box_without_its_page_needs_an_override(bare):
    url, port, procs, rec, boxes = bare
    boxes.append(FakeNetFt(port, serve_page=False))
    bridge = start_bridge(procs, url, port, ["bridge.netft.calibration_timeout_s=0.5"])
    assert bridge.wait(timeout=60) == 1, output(bridge)
    assert "no NetFT calibration" in output(bridge) and "netftapi2.xml" in output(bridge)

    bridge = start_bridge(procs, url, port, ["bridge.netft.calibration_timeout_s=0.5",
                                             f"bridge.netft.counts_per_force={CPF / 2}",
                                             f"bridge.netft.counts_per_torque={CPT / 2}"])
    rec.wait_for(lambda: (w := rec.latest(channels.WRENCH_RAW)) is not None and w.sensor_status == 0, 20.0,
                 "the bridge to stream")
    assert rec.latest(channels.WRENCH_RAW).force_n == pytest.approx([1.0, -0.5, 4.0])  # the override's scale
    assert "the config's override" in output(bridge)


def test_silence_is_reported_and_streaming_is_requested_again(rig):
    box, rec, bridge = rig
    starts_before = box.commands.count(0x0002)
    box.mode = "silent"
    rec.wait_for(lambda: faults(rec, F.FAULT_FT_SILENT), 10.0, "an F/T-silent fault")
    rec.wait_for(lambda: box.commands.count(0x0002) > starts_before, 10.0, "a new start request")
    box.mode = "normal"
    rec.wait_for(lambda: rec.latest(channels.WRENCH_RAW).sensor_status == 0 and
                 any(m.code == F.FAULT_CLEARED and "streaming" in m.message for _, m in rec.get(channels.FAULT)),
                 2.0, "streaming to resume")
    assert bridge.poll() is None


def test_bad_status_word_is_reported(rig):
    box, rec, bridge = rig
    box.mode = "bad_status"
    rec.wait_for(lambda: faults(rec, F.FAULT_FT_STATUS), 10.0, "an F/T-status fault")
    assert "0x80000000" in faults(rec, F.FAULT_FT_STATUS)[0].message
    rec.wait_for(lambda: rec.latest(channels.WRENCH_RAW).sensor_status == ecs_lcm.wrench_t.SENSOR_ERROR, 10.0,
                 "SENSOR_ERROR on the wrench stream")
    assert bridge.poll() is None


def test_skipped_sequence_numbers_are_counted_as_lost(rig):
    box, rec, bridge = rig
    box.mode = "skip"
    rec.wait_for(lambda: rec.latest(channels.WRENCH_RAW).num_lost >= 10, 10.0, "lost records to be counted")
    assert rec.latest(channels.WRENCH_RAW).num_lost % 5 == 0
    assert bridge.poll() is None


def test_sequence_wrap_around_is_not_a_loss(rig):
    box, rec, bridge = rig
    box.seq = 2**32 - 200  # wraps to 0 within 0.2 s
    time.sleep(0.5)
    before = rec.latest(channels.WRENCH_RAW).num_lost
    time.sleep(0.5)
    w = rec.latest(channels.WRENCH_RAW)
    assert w.rdt_sequence < 2**31  # wrapped
    assert w.num_lost == before
    assert bridge.poll() is None


def test_short_packets_are_dropped_and_reported(rig):
    box, rec, bridge = rig
    box.mode = "short"
    # What is reported, not when: reports and heartbeats come about once a second of the bridge's own running, which
    # beside a loaded CI was more than 2 s of wall time (10 s only bounds a hang).
    rec.wait_for(lambda: any("malformed RDT" in m.message for _, m in rec.get(channels.FAULT)), 10.0,
                 "a malformed-packet report")
    rec.wait_for(lambda: "malformed 0" not in rec.latest(channels.HEARTBEAT).detail, 10.0, "the heartbeat count")
    assert bridge.poll() is None


def test_stop_is_sent_on_sigterm(rig):
    box, _, bridge = rig
    bridge.send_signal(signal.SIGTERM)
    assert bridge.wait(timeout=5) == 0
    time.sleep(0.05)
    assert box.commands[-1] == 0x0000, output(bridge)
