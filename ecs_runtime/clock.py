"""Time, injected: every ecs process reads it from a Clock it is given, never from the OS directly.

- WallClock: the steady clock for ages and timeouts, the system clock for message stamps. Hardware.
- TwinClock: the twin's simulated time, from ecs-sim's twin_clock_t (as ROS nodes with use_sim_time read /clock).
  A TwinClock also *holds* the twin (twin_hold_t): it lets the world run one clock period at a time, and only once
  it has handled every message up to the end of the last one. So every decision is taken at an exact twin time,
  whatever the host's load: a slow host slows the run, and the same inputs give the same run.

A process that is gone must still be caught: a TwinClock that sees the twin (or a process it follows) make no
progress for `liveness_timeout_s` of wall time, while the process it waits for shows no sign of running, raises
ClockStalled naming who stopped (ecs_runtime/liveness.py: one that runs on silent has `busy_timeout_s`). Only wall
time this process was itself running counts (SilenceTimer), so a stall of the whole host is not a dead process.
"""
from __future__ import annotations

import os
import select
import time

from ecs_runtime import channels, ecs_lcm
from ecs_runtime.liveness import ProcessWatch, watch_after

# A gap between two checks longer than this means the checking process was not running either.
MAX_COUNTED_CHECK_GAP_S = 0.1
# How long one wait for messages lasts at most, in wall time: the watchdogs run between waits.
POLL_S = 0.02


class ClockStalled(RuntimeError):
    """Time stopped advancing: the message names the process that stopped answering."""

    def __init__(self, message: str, process: str):
        super().__init__(message)
        self.process = process


class SilenceTimer:
    """How long a source has been silent while this process was listening (as the bridge's silence_timer.hpp)."""

    def __init__(self, max_counted_gap_s: float = MAX_COUNTED_CHECK_GAP_S):
        self.max_counted_gap_s = max_counted_gap_s
        self.silent_s = 0.0
        self._last_check = None

    def heard(self, now_s: float) -> None:
        self.silent_s, self._last_check = 0.0, now_s

    def check(self, now_s: float) -> float:
        if self._last_check is not None:
            self.silent_s += min(max(now_s - self._last_check, 0.0), self.max_counted_gap_s)
        self._last_check = now_s
        return self.silent_s


def handle_pending(bus, wait_s: float) -> bool:
    """Handles every message that arrives within wait_s (wall) and whatever is queued; True if any came."""
    got = False
    while select.select([bus.fileno()], [], [], wait_s)[0]:
        bus.handle_timeout(0)
        got, wait_s = True, 0.0
    return got


def poll_until(predicate, checks, expired, advance):
    """predicate()'s value once true; None once expired(). Between tries the checks run (each may raise), then
    advance() lets time or messages go on."""
    while True:
        value = predicate()
        if value:
            return value
        for check in checks:
            if check is not None:
                check()
        if expired():
            return None
        advance()


class WallClock:
    """The hardware clock."""

    twin = False

    def knows_time(self) -> bool:
        return True

    def now_s(self) -> float:
        return time.monotonic()

    def now_utime(self) -> int:
        return time.time_ns() // 1000

    def start(self, bus) -> None:
        pass

    def step(self, bus) -> None:
        handle_pending(bus, POLL_S / 2)

    def release(self, bus) -> None:
        pass

    def wait_until(self, bus, predicate, timeout_s: float, check=None):
        """predicate() once true (its value), or None after timeout_s of this clock; check() runs between steps."""
        deadline = self.now_s() + timeout_s
        return poll_until(predicate, (check,), lambda: self.now_s() >= deadline, lambda: self.step(bus))

    def wait_in_place(self, bus, predicate, timeout_wall_s: float, check=None):
        """As wait_until, but a held twin stays where it is meanwhile (for a process of the stack to come up: how
        long it takes in wall time must not become twin time); on hardware time passes anyway."""
        return self.wait_until(bus, predicate, timeout_wall_s, check)


class TwinClock(WallClock):
    """The twin's time, held one clock period at a time. `follow` names processes that also hold the twin and whose
    output this one reads (the runtime follows ecs-ft): a period ends only when they, too, are through it."""

    twin = True

    def __init__(self, bus, process: str, period_s: float, liveness_timeout_s: float, owner: bool = False,
                 follow: tuple[str, ...] = (), check=None, busy_timeout_s: float | None = None,
                 pids: dict[str, int] | None = None):
        self.bus, self.process, self.pid = bus, process, os.getpid()
        self.check = check  # runs while waiting: raises to say a process is gone before the watchdog would
        self.period_us = int(round(period_s * 1e6))
        self.liveness_timeout_s = liveness_timeout_s
        self.busy_timeout_s = max(liveness_timeout_s, busy_timeout_s or 0.0)
        # process name -> pid (the launcher's children, then heartbeats and holds): who to watch when silent
        self.pids: dict[str, int] = dict(pids or {})
        self.watches: dict[str, ProcessWatch] = {}
        self.owner, self.follow, self.holding = owner, tuple(follow), True
        self.clock: ecs_lcm.twin_clock_t | None = None
        self.clocks_heard = 0
        self.followed: dict[str, int] = {}  # process -> twin utime it has handled everything up to
        self.boundary_utime: int | None = None
        self._subs = [bus.subscribe(channels.TWIN_CLOCK, self._on_clock),
                      bus.subscribe(channels.TWIN_HOLD, self._on_hold),
                      bus.subscribe(channels.HEARTBEAT, self._on_heartbeat)]
        for sub in self._subs:
            sub.set_queue_capacity(10000)

    # -- time
    def knows_time(self) -> bool:
        return self.clock is not None

    def now_s(self) -> float:
        return self.now_utime() * 1e-6

    def now_utime(self) -> int:
        # Before the twin's first clock message (a process starting up, the twin not yet there), the wall clock.
        return self.clock.utime if self.clock is not None else time.time_ns() // 1000

    # -- messages
    def _on_clock(self, _channel, data) -> None:
        try:
            msg = channels.decode_as(ecs_lcm.twin_clock_t, data, _channel)
        except ValueError:
            return
        epoch = msg.utime - msg.tick * 1000
        if self.clock is not None and epoch != self.clock.utime - self.clock.tick * 1000:
            return  # another twin's clock (a log replayed onto the bus)
        if self.clock is None or msg.utime >= self.clock.utime:
            self.clock = msg
        self.clocks_heard += 1
        if self.holding and self.boundary_utime is not None:
            # Re-sent on every clock message (a paused twin repeats its clock): a lost hold cannot stop the world.
            self._publish_hold(self.boundary_utime, self._until)

    def _on_hold(self, _channel, data) -> None:
        try:
            msg = channels.decode_as(ecs_lcm.twin_hold_t, data, _channel)
        except ValueError:
            return
        if msg.process in self.follow and msg.until_utime != msg.RELEASE and self._of_this_twin(msg.utime):
            self.followed[msg.process] = max(self.followed.get(msg.process, msg.utime), msg.utime)
        if msg.pid != self.pid and self._of_this_twin(msg.utime):
            self.pids[msg.process] = msg.pid

    def _on_heartbeat(self, _channel, data) -> None:
        try:
            msg = channels.decode_as(ecs_lcm.heartbeat_t, data, _channel)
        except ValueError:
            return
        if msg.pid != self.pid and self._of_this_twin(msg.utime):
            self.pids[msg.process] = msg.pid

    def _of_this_twin(self, utime: int) -> bool:
        # Stamped within a second of this twin's time: a replayed log's messages are not of it.
        return self.clock is None or abs(utime - self.clock.utime) <= 1_000_000

    def _on_grid(self, utime: int) -> int:
        """The period boundary at or before utime, counted from this twin's tick 0, where the twin publishes its
        clock: every holder's periods end on the same instants. A twin that waits (for the bridge, say) repeats its
        clock at whatever tick it stands on; a period counted from there ended where no follower's ever would, and
        the owner waited for a follower that waited for the owner (30 s, then 'hung')."""
        epoch = self.clock.utime - self.clock.tick * 1000
        return epoch + (utime - epoch) // self.period_us * self.period_us

    def _publish_hold(self, processed_utime: int, until_utime: int) -> None:
        msg = ecs_lcm.twin_hold_t()
        msg.utime, msg.process, msg.pid = processed_utime, self.process, self.pid
        msg.until_utime, msg.owner = until_utime, self.owner
        self.bus.publish(channels.TWIN_HOLD, msg.encode())

    # -- holding
    def start(self, bus=None) -> None:
        """Waits for the twin's clock (and for the followed processes to hold it); from here time is held."""
        self._wait(lambda: self.clock is not None and all(p in self.followed for p in self.follow),
                   self._stall_message(None))
        self.boundary_utime = self._on_grid(self.clock.utime)
        self._until = self.boundary_utime
        if self.holding:
            self._publish_hold(self.boundary_utime, self._until)

    def step(self, bus=None) -> None:
        """Lets the twin run one clock period; returns once everything up to its end has been handled."""
        if self.boundary_utime is None:
            self.start()
        target = self.boundary_utime + self.period_us
        self._until = target
        if self.holding:
            self._publish_hold(self.boundary_utime, target)
        self._wait(lambda: self._through(target), self._stall_message(target))
        through = min([self.clock.utime] + [self.followed[p] for p in self.follow])
        self.boundary_utime = max(target, self._on_grid(through))

    def wait_in_place(self, bus, predicate, timeout_wall_s: float, check=None):
        if self.boundary_utime is None:
            self.start()
        deadline = time.monotonic() + timeout_wall_s
        # self.check too: a process of the stack that is gone is named here as in a step. Meanwhile the twin repeats
        # its paused tick, the bridge its state.
        return poll_until(predicate, (check, self.check), lambda: time.monotonic() >= deadline,
                          lambda: handle_pending(self.bus, POLL_S))

    def _through(self, target: int) -> bool:
        return self.clock.utime >= target and all(self.followed.get(p, -1) >= target for p in self.follow)

    def release(self, bus=None) -> None:
        """Lets the twin run on without this process (at exit)."""
        if self.holding and self.boundary_utime is not None:
            self._publish_hold(self.boundary_utime, ecs_lcm.twin_hold_t.RELEASE)
        self.holding = False

    def _progress(self):
        return (self.clock.utime if self.clock else None, self.clocks_heard > 0,
                tuple(self.followed.get(p) for p in self.follow))

    def _wait(self, done, stall_message) -> None:
        """Handles messages until done(); ClockStalled once nothing has progressed for liveness_timeout_s and the
        process waited for shows no sign of running (or for busy_timeout_s while it runs)."""
        timer = SilenceTimer()
        timer.heard(time.monotonic())
        progress = self._progress()
        clocks_before = self.clocks_heard
        while not done():
            handle_pending(self.bus, POLL_S)
            if self.check is not None:
                self.check()
            progress_now = self._progress()
            if progress_now != progress:
                progress = progress_now
                timer.heard(time.monotonic())
                for watch in self.watches.values():
                    watch.quiet()
                continue
            silent_s = timer.check(time.monotonic())
            if silent_s <= watch_after(self.liveness_timeout_s):
                continue
            message, who = stall_message(self.clocks_heard > clocks_before)
            if who == self.process:
                # The twin waits for this very process: our hold has not reached it (a lost datagram). Say it again;
                # whether the twin is still there to hear it is what counts now.
                if self.holding and self.boundary_utime is not None:
                    self._publish_hold(self.boundary_utime, self._until)
                who = "ecs-sim"
                message = (f"ecs-sim stopped: twin time has stood at {self.clock.sim_time_s:.3f} s for "
                           f"{self.liveness_timeout_s:.1f} s of wall time (it waited for {self.process}'s hold)")
            watch = self.watches.setdefault(who, ProcessWatch(who))
            if who in self.pids:
                watch.set_pid(self.pids[who])
            why = watch.judge(silent_s, self.liveness_timeout_s, self.busy_timeout_s)
            if why is not None:
                raise ClockStalled(message if why == "silent" else f"{message}: {why}", who)

    def _stall_message(self, target):
        def message(clock_heard: bool):
            limit = f"{self.liveness_timeout_s:.1f} s of wall time"
            if self.clock is None:
                return f"ecs-sim is not running: no twin clock for {limit}", "ecs-sim"
            if not clock_heard:
                return (f"ecs-sim stopped: no twin clock for {limit} (twin time stands at "
                        f"{self.clock.sim_time_s:.3f} s)"), "ecs-sim"
            if target is not None and self.clock.utime >= target:
                lagging = [p for p in self.follow if self.followed.get(p, -1) < target]
                if lagging:
                    return (f"{lagging[0]} stopped: it has not handled twin time {self.clock.sim_time_s:.3f} s "
                            f"for {limit}"), lagging[0]
            if target is None and self.clock is not None:
                missing = [p for p in self.follow if p not in self.followed]
                if missing:
                    return f"{missing[0]} does not hold the twin clock (waited {limit})", missing[0]
            waiting = self.clock.waiting_for or "ecs-sim"
            who = waiting.split(", ")[0]
            return (f"{waiting} stopped answering: twin time has stood at {self.clock.sim_time_s:.3f} s for "
                    f"{limit} (ecs-sim waits for it)"), who
        return message


class StampGate:
    """One input stream's filter against a log replayed onto the bus (or a stray duplicate): a message is taken only
    if it is stamped in this clock's present (within window_s of now: twin time on the twin, so another twin's
    stamps are not) and not before the last one taken. Until a TwinClock has heard its twin, only the order counts."""

    def __init__(self, clock, window_s: float = 1.0):
        self.clock, self.window_us = clock, int(window_s * 1e6)
        self.last_utime: int | None = None
        self.dropped = 0

    def of_now(self, utime: int) -> bool:
        return not self.clock.knows_time() or abs(utime - self.clock.now_utime()) <= self.window_us

    def accept(self, utime: int) -> bool:
        if not self.of_now(utime) or (self.last_utime is not None and utime < self.last_utime):
            self.dropped += 1
            return False
        self.last_utime = utime
        return True


def clock_for(config, bus, process: str, owner: bool = False, follow: tuple[str, ...] = (), check=None,
              pids: dict[str, int] | None = None) -> WallClock:
    """The clock a process runs on: the twin's on the twin, the wall clock on hardware."""
    if config.target != "twin":
        return WallClock()
    sim = config.sim
    return TwinClock(bus, process, 1.0 / sim.clock_rate_hz, sim.liveness_timeout_s, owner=owner, follow=follow,
                     check=check, busy_timeout_s=sim.busy_timeout_s, pids=pids)
