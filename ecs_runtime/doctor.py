"""ecs-doctor: checks that this host can run ecs on LCM, then round-trips a heartbeat on the configured bus.

Every check prints one line; the exit status is 1 if any failed. The round trip runs only when the multicast group
routes to lo, so a mis-set host never sends ecs traffic onto a real network.
"""
from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
import time
from dataclasses import dataclass

from ecs_runtime import channels, ecs_lcm
from ecs_runtime.bus import BusError, multicast_group, now_utime, open_bus
from ecs_runtime.clock import WallClock
from ecs_runtime.config import EcsConfig, add_config_args, config_from_args
from ecs_runtime.mirror import BusMirror

MIN_RMEM_BYTES = 2 * 1024 * 1024
IFF_MULTICAST = 0x1000  # linux/if.h


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str


def lo_multicast() -> Check:
    flags = int(open("/sys/class/net/lo/flags").read(), 16)
    return Check("multicast enabled on lo", bool(flags & IFF_MULTICAST), f"lo flags {flags:#x}")


def group_route(group: str) -> Check:
    try:
        out = subprocess.run(["ip", "route", "get", group], capture_output=True, text=True, timeout=5).stdout
    except (OSError, subprocess.TimeoutExpired) as exc:
        return Check(f"{group} routed to lo", False, f"`ip route get` failed: {exc}")
    return Check(f"{group} routed to lo", " dev lo " in f" {out} ", out.splitlines()[0] if out else "no route")


def rmem_max() -> Check:
    value = int(open("/proc/sys/net/core/rmem_max").read())
    return Check(f"net.core.rmem_max >= {MIN_RMEM_BYTES}", value >= MIN_RMEM_BYTES, f"{value} bytes")


def round_trip(url: str, timeout_s: float = 2.0) -> Check:
    name = f"heartbeat round trip on {url}"
    try:
        bus = open_bus(url)
    except BusError as exc:
        return Check(name, False, str(exc))
    received = []
    mirror = BusMirror(bus, WallClock(), channels.MalformedReport(logging.getLogger("ecs-doctor")))
    mirror.follow(channels.HEARTBEAT, keep=lambda r: received.append(r.msg), stamps="any")
    msg = ecs_lcm.heartbeat_t()
    msg.utime, msg.process, msg.pid, msg.seq = now_utime(), "ecs-doctor", os.getpid(), 1
    msg.state, msg.detail = ecs_lcm.heartbeat_t.STATE_RUNNING, "loopback self-test"
    start = time.monotonic()
    bus.publish(channels.HEARTBEAT, msg.encode())
    if mirror.wait_for(lambda: any(m.pid == msg.pid and m.utime == msg.utime for m in received), timeout_s):
        return Check(name, True, f"{(time.monotonic() - start) * 1e3:.2f} ms")
    return Check(name, False, f"nothing came back within {timeout_s} s")


def run(config: EcsConfig) -> list[Check]:
    group = multicast_group(config.lcm.url)
    checks = []
    if group is not None:
        checks += [lo_multicast(), group_route(group), rmem_max()]
    if all(c.ok for c in checks):
        checks.append(round_trip(config.lcm.url))
    return checks


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ecs-doctor", description=__doc__)
    add_config_args(parser)
    args = parser.parse_args(argv)
    config = config_from_args(args, EcsConfig, "ecs-doctor")
    checks = run(config)
    for check in checks:
        print(f"{'ok  ' if check.ok else 'FAIL'}  {check.name}: {check.detail}")
    if not all(c.ok for c in checks):
        print("ecs-doctor: set-up incomplete; run `make setup` (as root) or tools/setup-lcm-loopback.sh")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
