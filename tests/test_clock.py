"""The injected clock: the twin's time held one period at a time, and who is named when it stops (memq:// bus)."""
import pytest

from ecs_runtime import channels, ecs_lcm
from ecs_runtime.bus import open_bus
from ecs_runtime.clock import ClockStalled, SilenceTimer, StampGate, TwinClock, WallClock

EPOCH = 1_800_000_000_000_000
PERIOD_US = 5000


def clock_msg(tick, waiting_for="", epoch=EPOCH):
    msg = ecs_lcm.twin_clock_t()
    msg.utime, msg.sim_time_s, msg.tick, msg.waiting_for = epoch + 1000 * tick, tick * 1e-3, tick, waiting_for
    return msg.encode()


def hold_msg(process, processed_tick, until_tick):
    msg = ecs_lcm.twin_hold_t()
    msg.utime, msg.process, msg.pid = EPOCH + 1000 * processed_tick, process, 1
    msg.until_utime = EPOCH + 1000 * until_tick
    return msg.encode()


@pytest.fixture()
def bus():
    return open_bus("memq://")


def holds_on(bus):
    got = []
    bus.subscribe(channels.TWIN_HOLD, lambda _c, d: got.append(ecs_lcm.twin_hold_t.decode(d)))
    return got


def make_clock(bus, check=None, follow=()):
    return TwinClock(bus, "ecs-runtime", PERIOD_US * 1e-6, liveness_timeout_s=0.2, owner=True, follow=follow,
                     check=check)


def test_silence_counts_only_time_the_listener_was_running():
    timer = SilenceTimer(max_counted_gap_s=0.1)
    timer.heard(10.0)
    assert timer.check(10.05) == pytest.approx(0.05)
    assert timer.check(15.0) == pytest.approx(0.15)  # a 5 s gap: the listener was stopped too
    timer.heard(15.0)
    assert timer.check(15.01) == pytest.approx(0.01)


def test_the_clock_lets_the_twin_run_one_period_at_a_time(bus):
    holds = holds_on(bus)
    clock = make_clock(bus, check=lambda: bus.publish(channels.TWIN_CLOCK, clock_msg(5)))
    bus.publish(channels.TWIN_CLOCK, clock_msg(0))
    clock.start()
    assert clock.now_utime() == EPOCH
    clock.step()
    assert clock.now_utime() == EPOCH + PERIOD_US and clock.boundary_utime == EPOCH + PERIOD_US
    ours = [(h.utime - EPOCH, h.until_utime - EPOCH) for h in holds if h.process == "ecs-runtime"]
    assert ours[0] == (0, 0)  # at start: not one tick further
    assert (0, PERIOD_US) in ours and all(h.owner for h in holds)
    clock.release()
    while bus.handle_timeout(0) > 0:
        pass
    assert holds[-1].until_utime == ecs_lcm.twin_hold_t.RELEASE


def test_a_period_ends_only_when_a_followed_holder_is_through_it(bus):
    published = []

    def twin_and_ft():
        if not published:
            bus.publish(channels.TWIN_CLOCK, clock_msg(5))
        elif len(published) == 3:
            bus.publish(channels.TWIN_HOLD, hold_msg("ecs-ft", 5, 10))
        published.append(1)
    clock = make_clock(bus, check=twin_and_ft, follow=("ecs-ft",))
    bus.publish(channels.TWIN_CLOCK, clock_msg(0))
    bus.publish(channels.TWIN_HOLD, hold_msg("ecs-ft", 0, 5))
    clock.start()
    clock.step()
    assert len(published) >= 4  # it waited for ecs-ft after the twin's clock had reached the period's end
    assert clock.boundary_utime == EPOCH + PERIOD_US


def test_periods_end_on_the_twins_grid_even_from_a_clock_repeated_off_it(bus):
    """The twin stood at tick 7 (waiting for the bridge) and repeated its clock there when this process started; the
    follower's periods end at ticks 5, 10, 15. Counted from 7, this one's first period would end at 12, which the
    follower reports only once it is through 15, which the twin reaches only after this period ends."""
    reported = []

    def twin_and_ft():
        # The follower is through each of its periods once the twin's clock has passed it.
        if clock.clock is not None and clock.clock.tick >= 10 and not reported:
            bus.publish(channels.TWIN_HOLD, hold_msg("ecs-ft", 10, 15))
            reported.append(10)
        elif clock.boundary_utime is not None and not reported:
            bus.publish(channels.TWIN_CLOCK, clock_msg(10))  # the twin runs to this holder's until
    clock = make_clock(bus, check=twin_and_ft, follow=("ecs-ft",))
    bus.publish(channels.TWIN_HOLD, hold_msg("ecs-ft", 5, 10))
    bus.publish(channels.TWIN_CLOCK, clock_msg(7, waiting_for="firmware_bridge"))
    clock.start()
    assert clock.boundary_utime == EPOCH + 5000  # tick 5: the grid's, not the repeated clock's tick 7
    clock.step()
    assert clock.boundary_utime == EPOCH + 10000 and reported == [10]


@pytest.mark.parametrize("case, named", [("silent", "ecs-sim"), ("waiting", "firmware_bridge"),
                                         ("lagging", "ecs-ft")])
def test_a_stopped_process_is_named(bus, case, named):

    def fake():
        if case == "waiting":  # a paused twin repeats its clock, naming what it waits for
            bus.publish(channels.TWIN_CLOCK, clock_msg(0, waiting_for="firmware_bridge"))
        elif case == "lagging":
            bus.publish(channels.TWIN_CLOCK, clock_msg(5))
    clock = make_clock(bus, check=fake, follow=("ecs-ft",))
    bus.publish(channels.TWIN_CLOCK, clock_msg(0))
    bus.publish(channels.TWIN_HOLD, hold_msg("ecs-ft", 0, 5))
    clock.start()
    with pytest.raises(ClockStalled) as stalled:
        clock.step()
    assert stalled.value.process == named and named in str(stalled.value)
    assert "1.0 s" not in str(stalled.value) and "0.2 s of wall time" in str(stalled.value)


def test_another_twins_clock_does_not_move_time(bus):
    clock = make_clock(bus)
    bus.publish(channels.TWIN_CLOCK, clock_msg(0))
    clock.start()
    bus.publish(channels.TWIN_CLOCK, clock_msg(50, epoch=EPOCH + 7_000_000))  # a log replayed onto the bus
    with pytest.raises(ClockStalled):
        clock.step()
    assert clock.now_utime() == EPOCH


def test_the_wall_clock_waits_on_the_wall():
    clock = WallClock()
    bus = open_bus("memq://")
    assert clock.wait_until(bus, lambda: 7, 1.0) == 7
    assert clock.wait_until(bus, lambda: False, 0.05) is None


def test_a_stamp_gate_takes_this_twins_present_in_order(bus):
    clock = make_clock(bus)
    gate = StampGate(clock, window_s=1.0)
    assert gate.accept(EPOCH - 30_000_000)  # before the twin is heard, only the order counts
    assert not gate.accept(EPOCH - 31_000_000)
    bus.publish(channels.TWIN_CLOCK, clock_msg(2000))  # now: EPOCH + 2 s
    bus.handle_timeout(0)
    gate = StampGate(clock, window_s=1.0)
    assert not gate.accept(EPOCH + 900_000)  # 1.1 s old: another twin's, or a replay
    assert not gate.accept(EPOCH + 3_100_000)  # 1.1 s ahead
    assert gate.accept(EPOCH + 1_000_000) and gate.accept(EPOCH + 3_000_000)  # the window's edges
    assert gate.accept(EPOCH + 3_000_000)  # the same stamp again (a repeated state)
    assert not gate.accept(EPOCH + 2_999_999)  # out of order
    assert gate.dropped == 3 and gate.last_utime == EPOCH + 3_000_000


def test_waiting_in_place_holds_the_twin_where_it_is(bus):
    """For the bridge's first state: the twin repeats its paused tick meanwhile; no hold lets it run further, and
    the wait ends on the predicate (or on the wall after its timeout: None)."""
    holds = holds_on(bus)
    heard = []
    bus.subscribe(channels.ROBOT_STATE, lambda _c, d: heard.append(d))
    polls = []

    def twin_repeats_its_tick():
        polls.append(1)
        bus.publish(channels.TWIN_CLOCK, clock_msg(0))  # paused on tick 0, said again
        if len(polls) == 5:
            bus.publish(channels.ROBOT_STATE, b"the bridge's state")

    clock = make_clock(bus, check=twin_repeats_its_tick)
    bus.publish(channels.TWIN_CLOCK, clock_msg(0))
    assert clock.wait_in_place(bus, lambda: len(heard) > 0, 5.0) is True
    assert clock.now_utime() == EPOCH and len(polls) >= 5
    assert all(h.until_utime == EPOCH for h in holds if h.process == "ecs-runtime")  # never a tick further
    assert clock.wait_in_place(bus, lambda: False, 0.05) is None
    assert clock.now_utime() == EPOCH


def test_the_wall_clock_waits_in_place_as_it_waits():
    bus = open_bus("memq://")
    assert WallClock().wait_in_place(bus, lambda: "there", 1.0) == "there"
    assert WallClock().wait_in_place(bus, lambda: False, 0.05) is None
