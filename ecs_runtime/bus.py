"""Opening the LCM bus. Everything that publishes goes through open_bus, so the URL rules live here."""
from __future__ import annotations

import time
from urllib.parse import parse_qs, urlsplit

import lcm

# LCM's default multicast group and port, with TTL 0: packets never leave this host.
DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"
# Subscribed to (never published) only to make LCM bind its receiving socket at open.
_PROBE_CHANNEL = "ECS_BUS_PROBE"


class BusError(RuntimeError):
    """The LCM URL is unusable or LCM could not open it."""


def multicast_group(url: str) -> str | None:
    """The multicast group of a udpm:// URL, or None for other providers (memq://, file://)."""
    parts = urlsplit(url)
    return parts.hostname if parts.scheme == "udpm" else None


def check_url(url: str) -> None:
    """Rejects a udpm URL whose TTL is not 0: ecs traffic must stay on this host."""
    parts = urlsplit(url)
    if parts.scheme != "udpm":
        return
    ttl = parse_qs(parts.query).get("ttl", ["0"])[-1]
    if ttl != "0":
        raise BusError(f"LCM URL {url!r} has ttl={ttl}; ecs requires ttl=0 so traffic stays on this host")


def open_bus(url: str) -> lcm.LCM:
    """The bus at url, able to send and receive: LCM opens its receiving socket on the first subscription, so one
    is made here and a port LCM cannot bind is this error, not a None subscription later."""
    check_url(url)
    hint = " (run `make setup` or tools/setup-lcm-loopback.sh as root)" if multicast_group(url) else ""
    try:
        bus = lcm.LCM(url)
    except (RuntimeError, OSError) as exc:
        raise BusError(f"cannot open LCM at {url!r}: {exc}{hint}") from None
    probe = bus.subscribe(_PROBE_CHANNEL, lambda _channel, _data: None)
    if probe is None:
        raise BusError(f"cannot receive on LCM at {url!r}: its port is taken by a socket that does not share it "
                       f"(see `ss -uanp | grep {urlsplit(url).port}`)")
    bus.unsubscribe(probe)
    return bus


def now_utime() -> int:
    """Microseconds since the Unix epoch: the `utime` of every ecs message."""
    return time.time_ns() // 1000
