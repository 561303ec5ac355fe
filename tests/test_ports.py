"""Private ports for stacks: never from the ephemeral range, never one another process holds; a port LCM cannot
bind is a named error at open."""
import random
import socket

import pytest

from bridge_harness import GROUP
from ecs_runtime import ports
from ecs_runtime.bus import BusError, open_bus


def test_reserved_ports_are_outside_the_ephemeral_range_and_distinct():
    low, high = ports.ephemeral_range()
    held = [ports.reserve_udp_port("127.0.0.1") for _ in range(20)]
    try:
        numbers = [r.port for r in held]
        assert len(set(numbers)) == len(numbers)
        assert all(not low <= n <= high for n in numbers)
    finally:
        for r in held:
            r.close()


class Sequence(random.Random):
    """Hands out the given ports in order."""

    def __init__(self, *values):
        super().__init__()
        self.values = list(values)

    def choice(self, _seq):
        return self.values.pop(0)


def test_a_port_held_by_a_socket_or_another_reserver_is_skipped():
    with ports.reserve_udp_port() as first:
        taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with ports.reserve_udp_port() as probe:
            free_port = probe.port
        taken_port = next(p for p in ports.candidate_ports() if p not in (first.port, free_port)
                          and ports._bindable(p, ""))
        taken.bind(("127.0.0.1", taken_port))
        try:
            got = ports.reserve_udp_port(rng=Sequence(first.port, taken_port, free_port))
            assert got.port == free_port
            got.close()
        finally:
            taken.close()


def test_no_port_left_is_a_named_error():
    with ports.reserve_udp_port() as held:
        with pytest.raises(ports.PortError, match="no free UDP port"):
            ports.reserve_udp_port(tries=3, rng=Sequence(held.port, held.port, held.port))


def test_a_bus_whose_port_is_taken_is_refused_at_open():
    with ports.reserve_udp_port() as reservation:
        squatter = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # no SO_REUSEADDR: LCM cannot share it
        squatter.bind(("", reservation.port))
        try:
            with pytest.raises(BusError, match=f"cannot receive on LCM.*{reservation.port}"):
                open_bus(f"udpm://{GROUP}:{reservation.port}?ttl=0")
        finally:
            squatter.close()
