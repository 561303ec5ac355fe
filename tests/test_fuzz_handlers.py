"""No datagram ends a process: every message type's decoder and every process's LCM handlers take random and
mutated inputs (truncations, bit flips, negative and huge lengths behind a valid fingerprint) without raising.

The inputs are drawn from ECS_FUZZ_SEED (printed; default: a new seed each run), INPUTS_PER_HANDLER per handler."""
import os
import random
import struct
import time

import numpy as np
import pytest

from ecs_runtime import channels
from ecs_runtime.bus import open_bus

INPUTS_PER_HANDLER = 10_000
SEED = int(os.environ.get("ECS_FUZZ_SEED", time.time_ns() % 2**32))


def sample_messages(msg_type) -> list[bytes]:
    """Well-formed encodings to mutate: the default message, and one with its strings and arrays filled in."""
    out = [msg_type().encode()]
    msg = msg_type()
    for name in msg_type.__slots__:
        value = getattr(msg, name)
        if isinstance(value, str):
            setattr(msg, name, "ecs-sim")
        elif isinstance(value, bytes):
            setattr(msg, name, bytes(24))
    for count_name, data_name in (("num_points", "data"), ("num_steps", "contact_probability")):
        if hasattr(msg, count_name) and isinstance(getattr(msg, data_name, None), (list, bytes)):
            try:
                setattr(msg, count_name, 0)
                out.append(msg.encode())
            except Exception:  # noqa: BLE001 - a filled-in sample that does not encode is simply not used
                pass
    try:
        out.append(msg.encode())
    except Exception:  # noqa: BLE001
        pass
    return out


def mutations(rng: random.Random, samples: list[bytes], count: int):
    fingerprint_len = 8
    for _ in range(count):
        base = bytearray(rng.choice(samples))
        kind = rng.randrange(6)
        if kind == 0:  # random bytes behind the right fingerprint
            base = base[:fingerprint_len] + bytearray(rng.randbytes(rng.randrange(0, 64)))
        elif kind == 1:  # truncated
            base = base[:rng.randrange(0, len(base) + 1)]
        elif kind == 2:  # bit flips
            for _ in range(rng.randrange(1, 8)):
                if len(base) > fingerprint_len:
                    i = rng.randrange(fingerprint_len, len(base))
                    base[i] ^= 1 << rng.randrange(8)
        elif kind == 3 and len(base) >= fingerprint_len + 4:  # a length or count overwritten: negative, huge
            i = rng.randrange(fingerprint_len, len(base) - 3)
            base[i:i + 4] = struct.pack(">i", rng.choice([-1, -2**31, 2**31 - 1, 2**20, rng.randrange(-2**31, 2**31)]))
        elif kind == 4:  # extended with garbage
            base += rng.randbytes(rng.randrange(1, 32))
        else:  # pure noise
            base = bytearray(rng.randbytes(rng.randrange(0, 48)))
        yield bytes(base)


@pytest.mark.parametrize("channel", sorted(set(channels.MESSAGE_TYPES)))
def test_every_decoder_raises_only_value_error(channel):
    rng = random.Random(f"{SEED}-{channel}")
    samples = sample_messages(channels.MESSAGE_TYPES[channel])
    decoded = 0
    for data in mutations(rng, samples, INPUTS_PER_HANDLER):
        try:
            channels.decode(channel, data)
            decoded += 1
        except ValueError:
            pass
        except Exception as exc:  # pragma: no cover - the failure this test exists for
            pytest.fail(f"ECS_FUZZ_SEED={SEED}: {type(exc).__name__} escaped decoding {data!r} on {channel}: {exc}")
    print(f"\n{channel}: {INPUTS_PER_HANDLER} inputs (seed {SEED}), {decoded} decoded")


def feed(handlers: dict, count: int = INPUTS_PER_HANDLER, after=None) -> None:
    """Calls each LCM callback (channel -> callback(channel, data)) with count mutated inputs of its type, and
    after(channel) after each (a read that decodes what the handler only kept)."""
    for channel, callback in handlers.items():
        rng = random.Random(f"{SEED}-handler-{channel}")
        samples = sample_messages(channels.MESSAGE_TYPES[channel])
        for data in mutations(rng, samples, count):
            try:
                callback(channel, data)
                if after is not None:
                    after(channel)
            except Exception as exc:  # pragma: no cover
                pytest.fail(f"ECS_FUZZ_SEED={SEED}: {type(exc).__name__} escaped a handler on {channel} for "
                            f"{data!r}: {exc}")


class TapBus:
    """A memq bus that also remembers each subscription's callback, so the fuzzer can call it directly."""

    def __init__(self):
        self.bus = open_bus("memq://")
        self.callbacks: dict[str, object] = {}

    def subscribe(self, channel, callback):
        self.callbacks[channel] = callback
        return self.bus.subscribe(channel, callback)

    def __getattr__(self, name):
        return getattr(self.bus, name)


def test_the_twin_clock_handlers():
    from ecs_runtime.clock import TwinClock
    tap = TapBus()
    TwinClock(tap, "ecs-runtime", 0.005, 1.0)
    feed({c: tap.callbacks[c] for c in (channels.TWIN_CLOCK, channels.TWIN_HOLD, channels.HEARTBEAT)})


def test_the_arm_client_handlers():
    from ecs_runtime.arm_client import ArmClient
    tap = TapBus()
    client = ArmClient(tap, 0.01, 0.05, raw_wrenches=True)
    feed({c: tap.callbacks[c] for c in (channels.ROBOT_STATE, channels.FAULT, channels.WRENCH_RAW,
                                         channels.CAMERA_CLOUD)}, after=client.mirror.latest)
    assert client.mirror.malformed.total > 0


def test_the_ft_node_handlers():
    from ecs_runtime.config import EcsConfig, load_config
    from ecs_runtime.ft_filter import FtCalibration
    from ecs_runtime.ft_node import FtNode
    tap = TapBus()
    calib = FtCalibration(np.zeros(3), np.zeros(3), 0.2, np.array([0.0, 0.0, 0.09]))
    cfg = load_config(EcsConfig, None, ["lcm.url=memq://"])
    FtNode(cfg.ft_node, cfg.cell.sensor_in_ee_m(), calib, tap)
    feed({c: tap.callbacks[c] for c in (channels.ROBOT_STATE, channels.WRENCH_RAW)})


def test_the_runtime_input_handlers(tmp_path):
    import logging

    from ecs_runtime.clock import WallClock
    from ecs_runtime.mirror import BusMirror
    from ecs_runtime.recorder import Recorder
    from ecs_runtime.runtime import Inputs
    tap = TapBus()
    clock = WallClock()
    recorder = Recorder(tmp_path / "run.lcmlog", clock)
    mirror = BusMirror(tap, clock, channels.MalformedReport(logging.getLogger("fuzz")))
    inputs = Inputs(mirror, recorder)
    followed = (channels.WRENCH_FILTERED, channels.SCANNER_CLOUD, channels.TWIN_SCENE)
    feed({c: tap.callbacks[c] for c in followed}, count=INPUTS_PER_HANDLER // 4,
         after=lambda c: (mirror.latest(c), inputs.scene, inputs.wrench_time))
    catch_all = tap.callbacks[".*"]
    feed({c: catch_all for c in (*followed, channels.FAULT)}, count=INPUTS_PER_HANDLER // 4)


def test_the_twin_handlers():
    pytest.importorskip("mujoco")
    from ecs_runtime.config import EcsConfig, load_config
    from ecs_twin.process import SimProcess
    tap = TapBus()
    process = SimProcess(load_config(EcsConfig, None, ["lcm.url=memq://"]), tap, netft_port=0)
    try:
        before = np.array(process.twin.ee_pose())
        feed({c: tap.callbacks[c] for c in (channels.TWIN_ARM_SETPOINT, channels.SCANNER_REQUEST,
                                             channels.CAMERA_REQUEST, channels.TWIN_HOLD, channels.HEARTBEAT)})
        assert process.malformed.total > 0
        np.testing.assert_allclose(process.twin.ee_pose(), before)
    finally:
        process.close()
