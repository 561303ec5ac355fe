import select
import time

import pytest

from ecs_runtime import channels, doctor, ecs_lcm
from ecs_runtime.bus import DEFAULT_URL, BusError, check_url, multicast_group, open_bus
from ecs_runtime.config import EcsConfig, load_config


def test_default_url_keeps_ttl_zero():
    assert "ttl=0" in DEFAULT_URL
    check_url(DEFAULT_URL)
    with pytest.raises(BusError, match="ttl=1"):
        check_url("udpm://239.255.76.67:7667?ttl=1")
    assert multicast_group(DEFAULT_URL) == "239.255.76.67"
    assert multicast_group("memq://") is None


def test_memq_round_trip():
    bus = open_bus("memq://")
    got = []
    bus.subscribe(channels.FAULT, lambda ch, data: got.append(channels.decode(ch, data)))
    msg = ecs_lcm.fault_t()
    msg.source, msg.code, msg.message = "test", ecs_lcm.fault_t.FAULT_FORCE_LIMIT, "|F| too high"
    bus.publish(channels.FAULT, msg.encode())
    deadline = time.monotonic() + 1.0
    while not got and time.monotonic() < deadline:
        if select.select([bus.fileno()], [], [], 0.05)[0]:
            bus.handle()
    assert got and got[0].message == "|F| too high"


def test_bad_url_is_a_clear_error():
    with pytest.raises(BusError, match="cannot open LCM"):
        open_bus("nosuchprovider://")


def test_loopback_setup_and_round_trip_on_the_default_url():
    cfg = load_config(EcsConfig)
    group = multicast_group(cfg.lcm.url)
    # Traffic may be sent only once the group is known to route to lo.
    route = doctor.group_route(group)
    assert route.ok, f"run tools/setup-lcm-loopback.sh: {route.detail}"
    checks = doctor.run(cfg)
    assert [c.name for c in checks if not c.ok] == []
    assert checks[-1].name.startswith("heartbeat round trip")
