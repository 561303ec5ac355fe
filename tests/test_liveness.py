"""Held up or gone: a silent peer that runs (or waits for a CPU) is load; one that is stopped, blocked or dead is
gone after the limit; one that runs silent past the busy limit is hung. The bridge's ProcessWatch has the same
cases in firmware_bridge/test/test_process_watch.cpp."""
import signal
import subprocess
import sys
import time

from ecs_runtime.liveness import ProcessWatch, ProcSample, read_proc

LIMIT, BUSY = 1.0, 30.0


class FakeProc:
    def __init__(self, state="S", cpu=100, start=7):
        self.now = ProcSample(state, cpu, start)

    def __call__(self, _pid):
        return self.now

    def set(self, **kw):
        self.now = ProcSample(kw.get("state", self.now.state), kw.get("cpu", self.now.cpu_ticks),
                              kw.get("start", self.now.start_ticks))


def test_a_peer_never_named_gets_the_plain_silence_rule():
    watch = ProcessWatch("ecs-sim", read=lambda _pid: None)
    assert watch.verdict(0.9, 0.9, LIMIT, BUSY) is None
    assert watch.verdict(1.1, 1.1, LIMIT, BUSY) == "silent"


def test_a_running_peer_is_held_up_until_the_busy_limit():
    proc = FakeProc()
    watch = ProcessWatch("ecs-sim", read=proc)
    watch.set_pid(42)
    t = 0.1
    while t < 29.9:
        proc.set(cpu=proc.now.cpu_ticks + 1)  # it renders, say
        watch.sample(t)
        assert watch.verdict(t, t, LIMIT, BUSY) is None, t
        t += 0.1
    watch.sample(30.5)
    assert "hung" in watch.verdict(30.5, 30.5, LIMIT, BUSY)


def test_waiting_for_a_cpu_or_the_disk_is_a_sign_of_life():
    for state in "RD":
        proc = FakeProc(state=state)
        watch = ProcessWatch("ecs-sim", read=proc)
        watch.set_pid(42)
        for i in range(1, 50):
            watch.sample(i * 0.1)
        assert watch.verdict(5.0, 5.0, LIMIT, BUSY) is None


def test_a_stopped_or_blocked_peer_is_gone_after_the_limit():
    proc = FakeProc(state="T")
    watch = ProcessWatch("ecs-sim", read=proc)
    watch.set_pid(42)
    watch.sample(0.1)
    watch.sample(0.9)
    assert watch.verdict(1.05, 1.05, LIMIT, BUSY) is None  # the silence began with the benefit of the doubt
    watch.sample(1.2)
    assert watch.verdict(1.2, 1.2, LIMIT, BUSY) == "pid 42 is stopped"
    proc.set(state="S")  # asleep and never answering: a deadlock
    assert watch.verdict(1.2, 1.2, LIMIT, BUSY) == "pid 42 is not running"


def test_a_dead_or_replaced_peer_has_exited():
    proc = FakeProc()
    watch = ProcessWatch("ecs-sim", read=proc)
    watch.set_pid(42)
    watch.sample(0.1)
    proc.set(start=8)  # the pid now names another process
    watch.sample(0.2)
    assert watch.verdict(1.1, 1.1, LIMIT, BUSY) == "pid 42 has exited"
    zombie = ProcessWatch("ecs-sim", read=lambda _pid: ProcSample("Z", 5, 1))
    zombie.set_pid(43)
    zombie.sample(0.1)
    assert zombie.verdict(1.1, 1.1, LIMIT, BUSY) == "pid 43 has exited"


def test_speaking_starts_the_next_silence_afresh():
    watch = ProcessWatch("ecs-sim", read=FakeProc())
    watch.set_pid(42)
    watch.sample(0.1)
    watch.quiet()
    watch.sample(5.0)
    assert watch.verdict(5.5, 5.5, LIMIT, BUSY) is None


def test_read_proc_sees_a_real_child_run_stop_and_die():
    child = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        first = read_proc(child.pid)
        time.sleep(0.3)
        running = read_proc(child.pid)
        assert running.start_ticks == first.start_ticks and running.cpu_ticks > first.cpu_ticks
        child.send_signal(signal.SIGSTOP)
        deadline = time.monotonic() + 5
        while read_proc(child.pid).state != "T" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert read_proc(child.pid).state == "T"
        watch = ProcessWatch("child")
        watch.set_pid(child.pid)
        for i in range(1, 13):
            watch.sample(i * 0.1)
        assert watch.verdict(1.2, 1.2, 0.5, BUSY) == f"pid {child.pid} is stopped"
    finally:
        child.kill()
        child.wait()
    assert read_proc(child.pid) is None


def test_waking_up_is_a_sign_of_life_and_sleeping_forever_is_not():
    proc = FakeProc()
    watch = ProcessWatch("firmware_bridge", read=proc)
    watch.set_pid(42)
    for i in range(1, 30):  # a loop that polls every 10 ms: too little CPU for a tick, but it wakes
        proc.now = ProcSample("S", 100, 7, switches=i * 10)
        watch.sample(i * 0.1)
    assert watch.verdict(2.9, 2.9, LIMIT, BUSY) is None


def test_a_real_poller_is_alive_and_a_real_sleeper_is_not():
    poller = subprocess.Popen([sys.executable, "-c", "import time\nwhile True: time.sleep(0.01)"])
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(1000)"])
    try:
        time.sleep(0.5)  # both past their start-up
        watches = {p.pid: ProcessWatch("child") for p in (poller, sleeper)}
        for pid, watch in watches.items():
            watch.set_pid(pid)
        for i in range(1, 13):
            for watch in watches.values():
                watch.sample(i * 0.1)
            time.sleep(0.1)
        assert watches[poller.pid].verdict(1.2, 1.2, 0.5, BUSY) is None
        assert watches[sleeper.pid].verdict(1.2, 1.2, 0.5, BUSY) == f"pid {sleeper.pid} is not running"
    finally:
        for p in (poller, sleeper):
            p.kill()
            p.wait()
