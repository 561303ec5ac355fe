"""Runs firmware_bridge and ecs-sim as real processes on a private LCM port on loopback, for integration tests."""
from __future__ import annotations

import http.server
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import lcm

from ecs_runtime import auth, channels, doctor, ecs_lcm
from ecs_runtime.bridge_process import bridge_binary
from ecs_runtime.ports import PortReservation, reserve_udp_port

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "ecs_runtime" / "configs" / "twin.toml"
GROUP = "239.255.76.67"


# Held for the life of the test process: a stack started with one of these ports may bind it at any time.
_RESERVED: list[PortReservation] = []
_KEY_DIR = tempfile.mkdtemp(prefix="ecs-test-key-")
# The arm key of every bridge the harness starts; Recorder.publish signs targets and requests with it.
KEY_FILE = auth.write_key_file(Path(_KEY_DIR) / "arm.key")
KEY = auth.read_key(KEY_FILE)


def free_udp_port() -> int:
    """A NetFT port on 127.0.0.1 (RDT over UDP, the configuration page over TCP) that no other socket or test on this
    host will take."""
    _RESERVED.append(reserve_udp_port("127.0.0.1", tcp_too=True))
    return _RESERVED[-1].port


def private_lcm_url() -> str:
    """LCM's group on a port of our own, TTL 0; refuses to hand one out unless the group routes to lo."""
    route = doctor.group_route(GROUP)
    assert route.ok, f"LCM group does not route to lo, refusing to send: {route.detail}"
    _RESERVED.append(reserve_udp_port())
    return f"udpm://{GROUP}:{_RESERVED[-1].port}?ttl=0&recv_buf_size=2097152"


@dataclass
class Recorder:
    """Collects decoded messages on the bridge's channels in a background thread."""
    url: str
    channels: tuple = (channels.ROBOT_STATE, channels.WRENCH_RAW, channels.FAULT, channels.HEARTBEAT,
                       channels.TWIN_CLOCK)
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
        try:
            msg = channels.decode(channel, data)
        except ValueError:
            return  # a hostile test's garbage on a channel recorded here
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

    def publish(self, channel, msg, key=KEY):
        """Publishes msg; a target or request is signed with key first (None: sent as it is)."""
        if key is not None and isinstance(msg, (ecs_lcm.ee_target_t, ecs_lcm.bridge_request_t)):
            auth.sign(msg, key)
        self.bus.publish(channel, msg.encode())

    def close(self):
        self._stop.set()
        self.thread.join(timeout=1)


# --- A fake NetFT box, written from the RDT layout and the configuration page's tags, independently of ecs_twin.netft.
CPF, CPT = 1_000_000.0, 2_000_000.0  # counts per N and per N*m
# The box's page gives torque per N*mm, as many ATI boxes are set: the bridge must convert.
PAGE = (f"<?xml version=\"1.0\"?><netft><prodname>Fake Net F/T</prodname><cfgcpf>{CPF:.0f}</cfgcpf>"
        f"<cfgcpt>{CPT / 1000:.0f}</cfgcpt><scfgfu>N</scfgfu><scfgtu>N-mm</scfgtu></netft>").encode()


class _Page(http.server.BaseHTTPRequestHandler):
    def do_GET(self):  # noqa: N802
        if self.path != "/netftapi2.xml":
            self.send_error(404)
            return
        self.send_response(200)
        self.send_header("Content-Length", str(len(PAGE)))
        self.end_headers()
        self.wfile.write(PAGE)

    def log_message(self, *args):
        pass


class FakeNetFt:
    """Streams 1 kHz records after a start command; `mode` picks the misbehaviour. serve_page=False: a box without
    its configuration page."""

    def __init__(self, port, serve_page=True):
        self.http = http.server.ThreadingHTTPServer(("127.0.0.1", port), _Page) if serve_page else None
        if self.http:
            threading.Thread(target=self.http.serve_forever, kwargs={"poll_interval": 0.1}, daemon=True).start()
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
        if self.http:
            self.http.shutdown()
            self.http.server_close()


class FakeTwin:
    """Arm states at 1 kHz of wall time, as a twin that never waits: drives a bridge that has no ecs-sim."""

    def __init__(self, url: str, position=(0.5, 0.0, 0.3)):
        self.bus = lcm.LCM(url)
        self.position = list(position)
        self.epoch_utime = time.time_ns() // 1000
        self.tick = 0
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        start = time.monotonic()
        while not self._stop.is_set():
            msg = ecs_lcm.arm_state_t()
            msg.utime, msg.sim_time_s, msg.tick = self.epoch_utime + 1000 * self.tick, 1e-3 * self.tick, self.tick
            msg.ee_position_m, msg.ee_quaternion_wxyz = self.position, [1.0, 0.0, 0.0, 0.0]
            msg.robot_mode = ecs_lcm.robot_state_t.MODE_MOVE
            self.bus.publish(channels.TWIN_ARM_STATE, msg.encode())
            self.tick += 1
            time.sleep(max(0.0, start + 1e-3 * self.tick - time.monotonic()))

    def close(self):
        self._stop.set()
        self.thread.join(timeout=1)


class Processes:
    def __init__(self):
        self.procs: list[subprocess.Popen] = []
        self._logs = tempfile.TemporaryDirectory(prefix="ecs-test-logs-")  # removed with the processes

    def start(self, args, name):
        # Output goes to a file: a pipe nobody reads would block the process once full.
        path = Path(self._logs.name) / f"{len(self.procs)}-{name}.log"
        with open(path, "w") as log:
            proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        proc.name, proc.log_path = name, str(path)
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
                proc.wait()
        self._logs.cleanup()


def lcm_tool(name: str) -> str:
    """The lcm wheel's native tool (lcm-logger, lcm-logplayer), not its Python wrapper in .venv/bin: the wrapper runs
    the tool as a child, so a signal reaches only the wrapper, and a wrapper started with SIGINT ignored (every job a
    non-interactive shell puts in the background) ignores it for good while the tool runs on."""
    return str(Path(lcm.LCM_BIN_DIR).resolve() / name)


def stack_sets(url: str, netft_port: int) -> list[str]:
    """The --set values of a stack of its own: its bus and its box (RDT and configuration page on one number)."""
    return [f"lcm.url={url}", f"sim.ft.rdt_port={netft_port}", f"bridge.netft.port={netft_port}",
            f"sim.ft.http_port={netft_port}", f"bridge.netft.http_port={netft_port}"]


def overrides(url: str, netft_port: int, extra=()) -> list[str]:
    out = [*stack_sets(url, netft_port), f"bridge.auth_key_file={KEY_FILE}", *extra]
    return [a for item in out for a in ("--set", item)]


def start_sim(procs: Processes, url: str, netft_port: int, extra=()):
    return procs.start([sys.executable, "-m", "ecs_twin.process", *overrides(url, netft_port, extra)], "ecs-sim")


def start_bridge(procs: Processes, url: str, netft_port: int, extra=()):
    bridge_binary()  # "run make setup" now, when it is not built, not as a child that dies
    return procs.start([sys.executable, "-m", "ecs_runtime.bridge_process", "--config", str(CONFIG),
                        *overrides(url, netft_port, extra)], "bridge")


def twin_utime(rec: Recorder) -> int:
    """Now, on the bridge's clock (twin time): its latest robot state's stamp."""
    rec.wait_for(lambda: rec.latest(channels.ROBOT_STATE) is not None, 20.0, "robot state")
    return rec.latest(channels.ROBOT_STATE).utime


def arm(rec: Recorder, session_id: int, timeout_s: float = 20.0):
    """Arms the bridge for session_id, asking again every 0.5 s: on a loaded host the recorder's latest state (the
    request's stamp) can be older than the bridge's command age by the time the request arrives."""
    deadline = time.monotonic() + timeout_s
    while True:
        req = ecs_lcm.bridge_request_t()
        req.utime, req.session_id, req.request, req.reason = twin_utime(rec), session_id, req.REQUEST_ARM, "test"
        rec.publish(channels.BRIDGE_REQUEST, req)
        try:
            rec.wait_for(lambda: (s := rec.latest(channels.ROBOT_STATE)) is not None and s.session_id == session_id
                         and s.guard_state == ecs_lcm.robot_state_t.GUARD_ARMED, 0.5, "the bridge to arm")
            return
        except AssertionError:
            if time.monotonic() > deadline:
                raise AssertionError(f"the bridge did not arm within {timeout_s} s") from None


def target(session_id: int, seq: int, position, quaternion, utime, max_age_s=0.5):
    """An EE target stamped `utime`: the bridge's clock (twin_utime) for a fresh one."""
    msg = ecs_lcm.ee_target_t()
    msg.utime = utime
    msg.session_id, msg.seq = session_id, seq
    msg.position_m, msg.quaternion_wxyz, msg.max_age_s = list(position), list(quaternion), max_age_s
    return msg


def output(proc) -> str:
    return Path(proc.log_path).read_text()
