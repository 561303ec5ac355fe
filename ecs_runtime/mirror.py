"""The bus as one process follows it: for each channel, the newest message stamped in this clock's present and when
it came (on the clock), every such message to a keeper where a process needs them all, and waits on the clock.

The one way an ecs process reads the bus. Every message of every type starts with its int64 `utime` (the lcmtypes
keep it first; tests/test_mirror.py checks), so a message is judged by its stamp before it is decoded: a channel
whose newest message is all that matters (the robot state at 200 Hz, camera clouds) is decoded only when read, once.
Only what is stamped in the clock's present is taken (clock.StampGate): a log replayed onto the bus is not this
arm, its F/T or its camera. A malformed message is dropped and reported (channels.MalformedReport), never raised.
"""
from __future__ import annotations

import dataclasses
import struct
from typing import Callable

from ecs_runtime import channels
from ecs_runtime.clock import StampGate

_HEADER = struct.Struct(">8sq")  # LCM's packed type fingerprint, then the message's first field: its utime


@dataclasses.dataclass
class Received:
    msg: object  # the decoded message
    arrived_s: float  # when it came, on the mirror's clock


class _Channel:
    def __init__(self, name: str, msg_type, gate: StampGate | None, in_order: bool, keep):
        self.name, self.msg_type, self.gate, self.in_order, self.keep = name, msg_type, gate, in_order, keep
        self.fingerprint = msg_type._get_packed_fingerprint()
        self.latest: Received | None = None
        self.pending: tuple[bytes, float] | None = None  # the newest taken, not read yet: it supersedes the one before
        self.dropped = 0  # out of the present, out of order, or malformed


class BusMirror:
    def __init__(self, bus, clock, malformed: channels.MalformedReport):
        self.bus, self.clock, self.malformed = bus, clock, malformed
        self._channels: dict[str, _Channel] = {}

    def follow(self, channel: str, keep: Callable[[Received], None] | None = None, stamps: str = "ordered",
               queue_capacity: int | None = None) -> None:
        """Follows `channel` (its type from channels.MESSAGE_TYPES). stamps: "ordered" takes a message stamped in the
        present and not before the last one taken (one publisher's stream), "present" any in the present (several
        publishers: faults), "any" every one (heartbeats of processes on clocks of their own). keep(received) gets
        each message taken, decoded at once; without it only the newest is kept, decoded when read."""
        if stamps not in ("ordered", "present", "any"):
            raise ValueError(f"stamps: {stamps!r}")
        gate = None if stamps == "any" else StampGate(self.clock)
        if channel in self._channels:
            raise ValueError(f"{channel} is followed already")
        state = _Channel(channel, channels.MESSAGE_TYPES[channel], gate, stamps == "ordered", keep)
        self._channels[channel] = state
        state.subscription = self.bus.subscribe(channel, lambda _c, data: self._on_data(state, data))
        if queue_capacity is not None:
            state.subscription.set_queue_capacity(queue_capacity)

    def unfollow(self, channel: str) -> None:
        self.bus.unsubscribe(self._channels.pop(channel).subscription)

    def _on_data(self, ch: _Channel, data: bytes) -> None:
        try:
            fingerprint, utime = _HEADER.unpack_from(data)
        except struct.error:
            return self._drop(ch, ValueError(f"malformed {ch.msg_type.__name__} on {ch.name}: {len(data)} bytes"))
        if fingerprint != ch.fingerprint:
            return self._drop(ch, ValueError(f"malformed {ch.msg_type.__name__} on {ch.name}: wrong type "
                                             f"fingerprint"))
        if ch.gate is not None:
            taken = ch.gate.accept(utime) if ch.in_order else ch.gate.of_now(utime)
            if not taken:
                ch.dropped += 1
                return
        now = self.clock.now_s()
        if ch.keep is None:
            ch.pending = (data, now)
            return
        try:
            msg = channels.decode_as(ch.msg_type, data, ch.name)
        except ValueError as exc:
            return self._drop(ch, exc)
        ch.latest = Received(msg, now)
        ch.keep(ch.latest)

    def _drop(self, ch: _Channel, error: ValueError) -> None:
        ch.dropped += 1
        self.malformed(ch.name, error)

    def _newest(self, channel: str) -> Received | None:
        ch = self._channels[channel]
        if ch.pending is not None:
            data, arrived_s = ch.pending
            ch.pending = None
            try:
                ch.latest = Received(channels.decode_as(ch.msg_type, data, ch.name), arrived_s)
            except ValueError as exc:  # the newest decoded before it stays
                self._drop(ch, exc)
        return ch.latest

    def latest(self, channel: str):
        """The newest message taken on channel, or None."""
        received = self._newest(channel)
        return None if received is None else received.msg

    def arrived_s(self, channel: str) -> float | None:
        """When the newest message taken on channel came, on the clock."""
        received = self._newest(channel)
        return None if received is None else received.arrived_s

    def dropped(self, channel: str) -> int:
        return self._channels[channel].dropped

    def wait_for(self, predicate, timeout_s: float, check=None):
        """predicate()'s value once true, handling the bus meanwhile; None after timeout_s of the clock."""
        return self.clock.wait_until(self.bus, predicate, timeout_s, check=check)
