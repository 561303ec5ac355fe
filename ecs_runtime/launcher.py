"""The one place that starts processes. On the twin it brings up what is not already running (ecs-sim,
firmware_bridge, ecs-ft) as children and tears them down at exit; on hardware it only checks they are live.

A job owns its bus. On the twin the config's LCM URL is taken by the first job (a lock file per URL); a second job
started beside it gets a stack of its own on a private port, with its own NetFT port, so any number of stacks run
side by side without cross-talk. A URL the user sets (`--set lcm.url=...`) is used as given, or refused when
another job owns it. The job's clock comes from here too: the twin's, held by the job from time 0 in a stack it
starts, so a seeded run repeats exactly.
"""
from __future__ import annotations

import ctypes
import fcntl
import hashlib
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from urllib.parse import urlsplit, urlunsplit

from ecs_runtime import auth, channels
from ecs_runtime.bridge_process import BridgeNotFound, bridge_binary
from ecs_runtime.bus import BusError, open_bus
from ecs_runtime.clock import WallClock, clock_for
from ecs_runtime.config import EcsConfig, config_fingerprint
from ecs_runtime.mirror import BusMirror
from ecs_runtime.ports import PortError, PortReservation, reserve_udp_port

log = logging.getLogger("ecs-launcher")
PROCESS_NAMES = {"sim": "ecs-sim", "bridge": "firmware_bridge", "ft": "ecs-ft"}
LOCK_DIR = Path(tempfile.gettempdir())
PR_SET_PDEATHSIG = 1


class CellError(RuntimeError):
    """A process the job needs is not running, cannot be started or died; the message says which and how."""


def live_processes(bus, window_s: float = 1.5, more_s: float = 2.5, enough: tuple[str, ...] = ()) -> dict:
    """The latest heartbeat of each process heard on the bus within window_s (wall time: nothing runs yet), or, once
    one is heard, within more_s after it: the others beat at heartbeat.rate_hz of their own (twin) time, slower on a
    busy host.
    With `enough` (the processes a job attaches to) it stops as soon as each of those is heard."""
    mirror, seen = heartbeats(bus)
    if mirror.wait_for(lambda: bool(seen), window_s):
        mirror.wait_for(lambda: bool(enough) and set(enough) <= set(seen), more_s)
    mirror.unfollow(channels.HEARTBEAT)
    return seen


def heartbeats(bus) -> tuple[BusMirror, dict]:
    """A mirror of the bus on the wall clock (no stack's clock yet) and what it fills: process -> its newest
    heartbeat, whatever clock that process stamps by."""
    seen: dict = {}
    mirror = BusMirror(bus, WallClock(), channels.MalformedReport(log))
    mirror.follow(channels.HEARTBEAT, keep=lambda r: seen.update({r.msg.process: r.msg}), stamps="any")
    return mirror, seen


def take_bus(url: str):
    """An exclusive lock on url for this process's life (released by the kernel when it dies), or None."""
    name = hashlib.sha1(url.encode()).hexdigest()[:16]
    handle = open(LOCK_DIR / f"ecs-bus-{name}.lock", "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        return None
    handle.seek(0)
    handle.truncate()
    handle.write(f"{os.getpid()} {url}\n")
    handle.flush()
    return handle


def with_port(url: str, port: int) -> str:
    parts = urlsplit(url)
    return urlunsplit(parts._replace(netloc=f"{parts.hostname}:{port}"))


def _die_with_parent() -> None:
    # A child of a job that dies (SIGKILL included) must not run on, holding the bus and a NetFT port.
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def exit_description(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with status {code}"


class Cell:
    """Context manager: the processes in `need` are live inside the block, on `bus`, with the job's `clock`.

    Each child's output goes to <log_dir>/<process>.log (kept: a run keeps its stack's logs), or without a log_dir to
    a temporary file that is removed when the block ends without an error (an error's message names the file)."""

    def __init__(self, config: EcsConfig, config_path: Path, overrides: list[str], need=("sim", "bridge"),
                 extra_overrides: list[str] = (), process: str = "ecs-job", follow: tuple[str, ...] = (),
                 attach: bool = False, log_dir: Path | None = None):
        self.config, self.config_path = config, Path(config_path)
        # The job's own overrides first, so that what the user set on the command line wins.
        self.overrides = list(extra_overrides) + list(overrides)
        # On hardware the twin is not there; everything else must be running already (attached, never started).
        self.need = tuple(k for k in need if k != "sim") if config.target == "hardware" else tuple(need)
        self.process, self.follow = process, follow
        self.attach = attach or config.target == "hardware"
        self.fingerprint = config_fingerprint(config_path, self.overrides)
        self.children: list[subprocess.Popen] = []
        self.bus = self.clock = self.lock = None
        self.url = config.lcm.url
        self.stack_overrides: list[str] = []
        self.ports: list[PortReservation] = []
        self.auth_key: bytes | None = None  # the arm key of the stack's bridge (auth.py), for the job's ArmClient
        self._key_dir: str | None = None
        self.log_dir = None if log_dir is None else Path(log_dir)

    def _args(self):
        out = ["--config", str(self.config_path)]
        for item in self.overrides + self.stack_overrides:
            out += ["--set", item]
        return out

    def _command(self, key):
        module = {"sim": "ecs_twin.process", "bridge": "ecs_runtime.bridge_process", "ft": "ecs_runtime.ft_node"}[key]
        return [sys.executable, "-m", module, *self._args()]

    def _choose_bus(self) -> bool:
        """Takes the config's URL or a private one; True when the stack must be started from scratch."""
        self.lock = take_bus(self.url)
        if self.lock is not None:
            return False
        if any(o.startswith("lcm.url=") for o in self.overrides):
            raise CellError(f"another job owns the LCM bus {self.url} (its lock is in {LOCK_DIR}); "
                            "leave lcm.url unset to run a stack of its own beside it")
        return self._take_private_bus()

    def _take_private_bus(self) -> bool:
        try:
            for _ in range(20):
                bus_port = reserve_udp_port()
                url = with_port(self.url, bus_port.port)
                self.lock = take_bus(url)
                if self.lock is not None:
                    self.ports.append(bus_port)
                    break
                bus_port.close()
            else:
                raise CellError("no free LCM port for a stack of its own")
            netft = reserve_udp_port("127.0.0.1", tcp_too=True)
        except PortError as exc:
            self._unlock()
            raise CellError(str(exc)) from None
        self.ports.append(netft)
        self.url = url
        self.stack_overrides = [f"lcm.url={url}", f"sim.ft.rdt_port={netft.port}", f"bridge.netft.port={netft.port}",
                                f"sim.ft.http_port={netft.port}", f"bridge.netft.http_port={netft.port}"]
        return True

    def __enter__(self):
        hardware = self.config.target == "hardware"
        fresh = False if hardware else self._choose_bus()
        try:
            self.bus = open_bus(self.url)
        except BusError as exc:
            self._unlock()
            raise CellError(str(exc)) from None
        # Attached, only the processes it needs matter: it listens until it has heard each of them
        enough = tuple(PROCESS_NAMES[k] for k in self.need) if self.attach else ()
        live = {} if fresh else live_processes(self.bus, enough=enough)
        if live and not self.attach:
            if any(o.startswith("lcm.url=") for o in self.overrides):
                self._unlock()
                raise CellError(f"processes this job did not start are live on {self.url} "
                                f"({', '.join(sorted(live))}): pass --attach to use them, or leave lcm.url unset")
            # Never adopt what someone else started (it may run other limits, another scene): a stack of our own.
            log.warning("processes this job did not start are live on %s (%s): running a stack of its own "
                        "(--attach uses them)", self.url, ", ".join(sorted(live)))
            self._unlock()
            fresh = self._take_private_bus()
            try:
                self.bus = open_bus(self.url)
            except BusError as exc:
                self._unlock()
                raise CellError(str(exc)) from None
            live = {}
        for key in self.need:
            if PROCESS_NAMES[key] in live:
                try:
                    self._check_fingerprint(live[PROCESS_NAMES[key]])
                except CellError:
                    self._unlock()
                    raise
        missing = [k for k in self.need if PROCESS_NAMES[k] not in live]
        if missing and hardware:
            raise CellError("not running: " + ", ".join(PROCESS_NAMES[k] for k in missing) +
                            " (on hardware, start them first; only the twin is brought up automatically)")
        if "bridge" in missing:
            try:
                bridge_binary(self.config.bridge.backend)  # said now, not as a child that dies at once
            except BridgeNotFound as exc:
                self._unlock()
                raise CellError(str(exc)) from None
        if "sim" in missing:
            # Time stands at 0 until this job holds the clock: every run of a stack it starts begins alike.
            self.stack_overrides.append("sim.start_held=true")
        key_file = self.config.bridge.auth_key_file
        if "bridge" in missing and not key_file:
            # A key of this stack's own, readable by this user only, gone with the job.
            self._key_dir = tempfile.mkdtemp(prefix="ecs-stack-")
            key_file = str(auth.write_key_file(Path(self._key_dir) / "arm.key"))
            self.stack_overrides.append(f"bridge.auth_key_file={key_file}")
        if "bridge" in self.need:
            if not key_file:
                self._unlock()
                raise CellError("the running firmware_bridge was not started by this job and bridge.auth_key_file is "
                                "not set: its arm key is unknown (set the file it was started with)")
            try:
                self.auth_key = auth.read_key(key_file)
            except auth.AuthError as exc:
                self._unlock()
                raise CellError(str(exc)) from None
        mirror, seen = heartbeats(self.bus)
        # The processes just heard count as live: waiting for their next heartbeat cost an attach up to a period.
        seen.update({name: msg for name, msg in live.items() if name in {PROCESS_NAMES[k] for k in self.need}})
        try:
            for key in missing:  # a child that cannot start stops the ones started before it (the except below)
                log_file = (open(self.log_dir / f"{PROCESS_NAMES[key]}.log", "w") if self.log_dir is not None else
                            tempfile.NamedTemporaryFile("w", prefix=f"ecs-{key}-", suffix=".log", delete=False))
                proc = subprocess.Popen(self._command(key), stdout=log_file, stderr=subprocess.STDOUT,
                                        start_new_session=True, preexec_fn=_die_with_parent)
                proc.ecs_name, proc.log_path = PROCESS_NAMES[key], log_file.name
                self.children.append(proc)
            self._wait_live(mirror, seen)
            mirror.unfollow(channels.HEARTBEAT)
            children = {proc.ecs_name for proc in self.children}
            for key in self.need:  # one heard only now is not ours either: it must run our config
                msg = seen[PROCESS_NAMES[key]]
                if msg.process not in children:
                    self._check_fingerprint(msg)
            follow = tuple(f for f in self.follow if any(PROCESS_NAMES[k] == f for k in self.need))
            # Who is who from the start: a silent peer is judged by its pid (liveness.py) before its next heartbeat.
            pids = {**{name: msg.pid for name, msg in seen.items()},
                    **{proc.ecs_name: proc.pid for proc in self.children}}
            self.clock = clock_for(self.config, self.bus, self.process, owner=True, follow=follow, check=self.check,
                                   pids=pids)
            self.clock.start(self.bus)
        except Exception:
            self.__exit__(None, None, None)
            raise
        return self

    def _check_fingerprint(self, msg) -> None:
        if msg.config_sha256 != self.fingerprint:
            raise CellError(f"{msg.process} (pid {msg.pid}) runs another config than this job's (fingerprint "
                            f"{msg.config_sha256[:12] or 'none'} vs {self.fingerprint[:12]}): start it with the same "
                            "--config and --set, or let this job start its own")

    def _wait_live(self, mirror: BusMirror, seen: dict, timeout_s: float = 30.0):
        wanted = {PROCESS_NAMES[k] for k in self.need}
        if mirror.wait_for(lambda: wanted <= set(seen), timeout_s, check=self.check) is None:
            raise CellError(f"no heartbeat from {', '.join(sorted(wanted - set(seen)))} within {timeout_s:.0f} s")

    def check(self) -> None:
        """Raises CellError naming a child that is gone."""
        for proc in self.children:
            if proc.poll() is not None:
                raise CellError(f"{proc.ecs_name} {exit_description(proc.returncode)}; log: {proc.log_path}")

    def logs(self) -> dict[str, str]:
        return {proc.ecs_name: proc.log_path for proc in self.children}

    def _unlock(self):
        if self._key_dir is not None:
            shutil.rmtree(self._key_dir, ignore_errors=True)
            self._key_dir = None
        if self.lock is not None:
            self.lock.close()
            self.lock = None
        for reservation in self.ports:
            reservation.close()
        self.ports.clear()

    def __exit__(self, *exc):
        if self.clock is not None:
            self.clock.release(self.bus)
        # The twin first: a bridge stopped before it would leave it waiting for an answer.
        for proc in sorted(self.children, key=lambda p: p.ecs_name != "ecs-sim"):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.children:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        if exc[0] is None and self.log_dir is None:
            for proc in self.children:
                Path(proc.log_path).unlink(missing_ok=True)
        self.children.clear()
        self._unlock()
        return False
