"""The one place that starts processes. On the twin it brings up what is not already running (ecs-sim,
firmware_bridge, ecs-ft) as children and tears them down at exit; on hardware it only checks they are live."""
from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ecs_runtime import channels, ecs_lcm
from ecs_runtime.config import EcsConfig

REPO = Path(__file__).resolve().parents[1]
PROCESS_NAMES = {"sim": "ecs-sim", "bridge": "firmware_bridge", "ft": "ecs-ft"}


class CellError(RuntimeError):
    """A process the job needs is not running and cannot be started; the message says which and how."""


def bridge_binary() -> Path:
    path = Path(os.environ.get("ECS_BRIDGE_BIN", REPO / "build" / "firmware_bridge" / "firmware_bridge"))
    if not path.exists():
        raise CellError(f"firmware_bridge not found at {path}: run `make setup` (or set ECS_BRIDGE_BIN)")
    return path


def live_processes(bus, window_s: float = 1.5) -> set[str]:
    """Names of the processes whose heartbeat arrives on the bus within window_s."""
    seen: set[str] = set()
    sub = bus.subscribe(channels.HEARTBEAT, lambda _c, data: seen.add(ecs_lcm.heartbeat_t.decode(data).process))
    deadline = time.monotonic() + window_s
    while time.monotonic() < deadline:
        if select.select([bus.fileno()], [], [], 0.05)[0]:
            bus.handle_timeout(0)
    bus.unsubscribe(sub)
    return seen


class Cell:
    """Context manager: the processes in `need` are live inside the block."""

    def __init__(self, config: EcsConfig, config_path: Path, overrides: list[str], bus, need=("sim", "bridge"),
                 extra_overrides: list[str] = ()):
        self.config, self.config_path, self.bus = config, Path(config_path), bus
        # The job's own overrides first, so that what the user set on the command line wins.
        self.overrides = list(extra_overrides) + list(overrides)
        self.need = need
        self.children: list[subprocess.Popen] = []

    def _args(self):
        out = ["--config", str(self.config_path)]
        for item in self.overrides:
            out += ["--set", item]
        return out

    def _command(self, key):
        if key == "bridge":
            return [str(bridge_binary()), *self._args()]
        module = {"sim": "ecs_runtime.sim.process", "ft": "ecs_runtime.ft_node"}[key]
        return [sys.executable, "-m", module, *self._args()]

    def __enter__(self):
        live = live_processes(self.bus)
        missing = [k for k in self.need if PROCESS_NAMES[k] not in live]
        if missing and self.config.target == "hardware":
            raise CellError("not running: " + ", ".join(PROCESS_NAMES[k] for k in missing) +
                            " (on hardware, start them first; only the twin is brought up automatically)")
        for key in missing:
            log = tempfile.NamedTemporaryFile("w", prefix=f"ecs-{key}-", suffix=".log", delete=False)
            # ecs-sim and the bridge raise their own scheduling priority (sim/bridge.realtime_priority).
            proc = subprocess.Popen(self._command(key), stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
            proc.ecs_name, proc.log_path = PROCESS_NAMES[key], log.name
            self.children.append(proc)
        try:
            self._wait_live()
        except CellError:
            self.__exit__(None, None, None)
            raise
        return self

    def _wait_live(self, timeout_s: float = 30.0):
        wanted = {PROCESS_NAMES[k] for k in self.need}
        seen: set[str] = set()
        sub = self.bus.subscribe(channels.HEARTBEAT,
                                 lambda _c, data: seen.add(ecs_lcm.heartbeat_t.decode(data).process))
        deadline = time.monotonic() + timeout_s
        try:
            while not wanted <= seen:
                for proc in self.children:
                    if proc.poll() is not None:
                        raise CellError(f"{proc.ecs_name} exited with {proc.returncode}; log: {proc.log_path}")
                if time.monotonic() > deadline:
                    raise CellError(f"no heartbeat from {', '.join(sorted(wanted - seen))} within {timeout_s:.0f} s")
                if select.select([self.bus.fileno()], [], [], 0.05)[0]:
                    self.bus.handle_timeout(0)
        finally:
            self.bus.unsubscribe(sub)

    def __exit__(self, *exc):
        for proc in self.children:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.children:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        self.children.clear()
        return False
