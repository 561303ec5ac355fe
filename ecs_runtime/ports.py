"""UDP ports for a stack of its own (its LCM bus, its NetFT box), safe against every other process on the host.

A port from the kernel's ephemeral range is not safe to hand out: any socket that sends without binding gets one
from there, so the port a test picked can be taken by someone else's client before the stack binds it (LCM then
fails with "bind: Address already in use"). So ports come from below that range, where nothing is assigned
automatically; a lock file per port keeps two reservers on one host from picking the same one, and a bind test
skips a port some service already uses. The reservation lasts while its holder keeps it (or its process lives).
"""
from __future__ import annotations

import errno
import fcntl
import random
import socket
import tempfile
from pathlib import Path

LOCK_DIR = Path(tempfile.gettempdir())
LOWEST_PORT = 10000
RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")


class PortError(RuntimeError):
    """No port could be reserved."""


def ephemeral_range() -> tuple[int, int]:
    try:
        low, high = (int(v) for v in RANGE_FILE.read_text().split())
        return low, high
    except (OSError, ValueError):
        return 32768, 60999  # Linux's default


def candidate_ports() -> range:
    """Ports outside the ephemeral range, above the registered services that crowd the low thousands."""
    low, high = ephemeral_range()
    if low - LOWEST_PORT >= 1000:
        return range(LOWEST_PORT, low)
    if 65535 - high >= 1000:
        return range(high + 1, 65536)
    raise PortError(f"the ephemeral port range {low}-{high} leaves no room for a private port (see {RANGE_FILE})")


class PortReservation:
    """One port held for this process: `port`; close() gives it back."""

    def __init__(self, port: int, lock):
        self.port, self._lock = port, lock

    def close(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _bindable(port: int, host: str, kind: int = socket.SOCK_DGRAM) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            if exc.errno in (errno.EADDRINUSE, errno.EACCES):
                return False
            raise
    return True


def reserve_udp_port(host: str = "", tries: int = 200, rng: random.Random | None = None,
                     tcp_too: bool = False) -> PortReservation:
    """A free UDP port on host ("" = every address) that no other ecs process holds; with tcp_too, free for TCP as
    well (a NetFT box: RDT over UDP, its configuration page over TCP, on one number)."""
    rng = rng or random.SystemRandom()
    ports = candidate_ports()
    for _ in range(tries):
        port = rng.choice(ports)
        lock = open(LOCK_DIR / f"ecs-port-{port}.lock", "a+")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        if (_bindable(port, host) and (host == "" or _bindable(port, ""))
                and (not tcp_too or _bindable(port, host, socket.SOCK_STREAM))):
            return PortReservation(port, lock)
        lock.close()
    raise PortError(f"no free UDP port in {ports.start}-{ports.stop - 1} after {tries} tries")
