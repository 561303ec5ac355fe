"""Runs firmware_bridge and ecs-sim as real processes on a private LCM port on loopback, for integration tests."""
from __future__ import annotations

import os
import random
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import lcm

from ecs_runtime import channels, doctor, ecs_lcm
from ecs_runtime.bus import now_utime

REPO = Path(__file__).resolve().parents[1]
BRIDGE_BIN = REPO / "build" / "firmware_bridge" / "firmware_bridge"
CONFIG = REPO / "ecs_runtime" / "configs" / "twin.toml"
GROUP = "239.255.76.67"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def private_lcm_url() -> str:
    """LCM's group on a port of our own, TTL 0; refuses to hand one out unless the group routes to lo."""
    route = doctor.group_route(GROUP)
    assert route.ok, f"LCM group does not route to lo, refusing to send: {route.detail}"
    return f"udpm://{GROUP}:{random.randint(20000, 60000)}?ttl=0&recv_buf_size=2097152"


@dataclass
class Recorder:
    """Collects decoded messages on the bridge's channels in a background thread."""
    url: str
    channels: tuple = (channels.ROBOT_STATE, channels.WRENCH_RAW, channels.FAULT, channels.HEARTBEAT)
    messages: dict = field(default_factory=dict)

    def __post_init__(self):
        self.bus = lcm.LCM(self.url)
        self.lock = threading.Lock()
        self._stop = threading.Event()
        for channel in self.channels:
            # LCM drops a subscription's messages beyond 30 unhandled; a test thread may lag that far.
            self.bus.subscribe(channel, self._on).set_queue_capacity(10000)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _on(self, channel, data):
        msg = channels.decode(channel, data)
        with self.lock:
            self.messages.setdefault(channel, []).append((time.monotonic(), msg))

    def _run(self):
        while not self._stop.is_set():
            if select.select([self.bus.fileno()], [], [], 0.01)[0]:
                self.bus.handle_timeout(0)

    def get(self, channel):
        with self.lock:
            return list(self.messages.get(channel, []))

    def latest(self, channel):
        got = self.get(channel)
        return got[-1][1] if got else None

    def clear(self, channel=None):
        with self.lock:
            if channel is None:
                self.messages.clear()
            else:
                self.messages.pop(channel, None)

    def wait_for(self, predicate, timeout_s=5.0, what="condition"):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            time.sleep(0.005)
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")

    def publish(self, channel, msg):
        self.bus.publish(channel, msg.encode())

    def close(self):
        self._stop.set()
        self.thread.join(timeout=1)


class Processes:
    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def start(self, args, name):
        # Output goes to a file: a pipe nobody reads would block the process once full.
        log = tempfile.NamedTemporaryFile("w+", prefix=f"{name}-", suffix=".log", delete=False)
        proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        proc.name, proc.log_path = name, log.name
        self.procs.append(proc)
        return proc

    def stop_all(self):
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()


def overrides(url: str, netft_port: int, extra=()) -> list[str]:
    out = [f"lcm.url={url}", f"sim.ft.rdt_port={netft_port}", f"bridge.netft.port={netft_port}", *extra]
    return [a for item in out for a in ("--set", item)]


def start_sim(procs: Processes, url: str, netft_port: int, extra=()):
    return procs.start([sys.executable, "-m", "ecs_runtime.sim.process", *overrides(url, netft_port, extra)], "ecs-sim")


def start_bridge(procs: Processes, url: str, netft_port: int, extra=()):
    assert BRIDGE_BIN.exists(), f"{BRIDGE_BIN} missing: `make setup` builds it"
    return procs.start([str(BRIDGE_BIN), "--config", str(CONFIG), *overrides(url, netft_port, extra)], "bridge")


def arm(rec: Recorder, session_id: int):
    req = ecs_lcm.bridge_request_t()
    req.utime, req.session_id, req.request, req.reason = now_utime(), session_id, req.REQUEST_ARM, "test"
    rec.publish(channels.BRIDGE_REQUEST, req)
    rec.wait_for(lambda: (s := rec.latest(channels.ROBOT_STATE)) is not None and s.session_id == session_id
                 and s.guard_state == ecs_lcm.robot_state_t.GUARD_ARMED, 5.0, "the bridge to arm")


def target(session_id: int, seq: int, position, quaternion, utime=None, max_age_s=0.5):
    msg = ecs_lcm.ee_target_t()
    msg.utime = now_utime() if utime is None else utime
    msg.session_id, msg.seq = session_id, seq
    msg.position_m, msg.quaternion_wxyz, msg.max_age_s = list(position), list(quaternion), max_age_s
    return msg


def output(proc) -> str:
    return Path(proc.log_path).read_text()
