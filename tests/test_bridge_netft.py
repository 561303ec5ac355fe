"""firmware_bridge against a fake NetFT box that speaks real RDT over UDP on 127.0.0.1 and misbehaves on request.

The fake is written from the RDT layout here, independently of ecs_twin.netft.
"""
import signal
import socket
import struct
import threading
import time

import pytest

from bridge_harness import FakeTwin, Processes, Recorder, free_udp_port, output, private_lcm_url, start_bridge
from ecs_runtime import channels, ecs_lcm

CPF, CPT = 1_000_000.0, 2_000_000.0  # the twin config's scales, which the bridge reads
F = ecs_lcm.fault_t


class FakeNetFt:
    """Streams 1 kHz records after a start command; `mode` picks the misbehaviour."""

    def __init__(self, port):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.0005)
        self.client = None
        self.commands = []
        self.mode = "normal"
        self.seq = 1000
        self.sent = 0
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def record(self, seq, status=0, force=(0.5, -0.25, 2.0), torque=(0.01, 0.02, -0.03)):
        counts = [round(f * CPF) for f in force] + [round(t * CPT) for t in torque]
        return struct.pack("!3I6i", seq % 2**32, seq % 2**32, status, *counts)

    def _run(self):
        next_send = time.monotonic()
        while not self._stop.is_set():
            try:
                packet, addr = self.sock.recvfrom(64)
                header, command, _count = struct.unpack("!HHI", packet)
                if header == 0x1234:
                    self.commands.append(command)
                    if command == 0x0002:
                        self.client = addr
                    elif command == 0x0000:
                        self.client = None
            except (socket.timeout, struct.error):
                pass
            now = time.monotonic()
            if self.client is None or now < next_send:
                continue
            next_send += 0.001
            if self.mode == "silent":
                continue
            self.seq += 1
            if self.mode == "skip" and self.seq % 100 == 0:
                self.seq += 5  # five records never sent
            packet = self.record(self.seq, status=0x80000000 if self.mode == "bad_status" else 0)
            if self.mode == "short" and self.seq % 50 == 0:
                packet = packet[:20]
            self.sock.sendto(packet, self.client)
            self.sent += 1

    def close(self):
        self._stop.set()
        self.thread.join(timeout=1)
        self.sock.close()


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


def test_counts_are_scaled_by_the_configured_counts_per_unit(rig):
    _, rec, _ = rig
    w = rec.latest(channels.WRENCH_RAW)
    assert w.force_n == pytest.approx([0.5, -0.25, 2.0])
    assert w.torque_nm == pytest.approx([0.01, 0.02, -0.03])
    assert w.kind == ecs_lcm.wrench_t.KIND_RAW and w.frame == "ft_sensor"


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
