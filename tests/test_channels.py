import re

import pytest

from conftest import REPO
from ecs_runtime import channels, ecs_lcm

HEADER = REPO / "firmware_bridge" / "include" / "ecs_bridge" / "channels.hpp"


def python_channel_constants():
    return {name: value for name, value in vars(channels).items() if name.isupper() and isinstance(value, str)}


def test_every_channel_has_a_message_type_and_names_are_unique():
    consts = python_channel_constants()
    assert set(consts.values()) == set(channels.MESSAGE_TYPES)
    assert len(set(consts.values())) == len(consts)


def test_cpp_bridge_defaults_mirror_python():
    cpp = dict(re.findall(r'constexpr\s+const\s+char\s*\*\s*k(\w+)\s*=\s*"([^"]+)"', HEADER.read_text()))
    as_snake = {re.sub(r"(?<!^)(?=[A-Z])", "_", k).upper(): v for k, v in cpp.items()}
    python = {name: value for name, value in python_channel_constants().items() if value in channels.BRIDGE_CHANNELS}
    assert as_snake == python


def test_decode_known_channel():
    msg = ecs_lcm.heartbeat_t()
    msg.process = "x"
    assert channels.decode(channels.HEARTBEAT, msg.encode()).process == "x"


def test_decode_unknown_or_malformed_names_the_problem():
    with pytest.raises(ValueError, match="unknown LCM channel 'NOPE'"):
        channels.decode("NOPE", b"")
    with pytest.raises(ValueError, match="malformed heartbeat_t on ECS_HEARTBEAT"):
        channels.decode(channels.HEARTBEAT, b"\x00" * 12)
