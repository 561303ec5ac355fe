"""Held up or gone: how a process on the twin tells a peer that is slow from one that is not there.

Silence alone cannot tell them apart on a loaded host: a twin rendering a camera frame beside three other stacks is
silent as long as a dead one. The kernel can: a process that is alive and working either used CPU time, was
waiting for a CPU (state R) or for the disk (D), or woke up (its main thread's context switches: a loop that polls
every 10 ms uses too little CPU for the 10 ms accounting ticks, but wakes 100 times a second). So a silent peer is judged gone only once it has also shown no
such sign for the liveness limit: it died, it was stopped (SIGSTOP), or it blocks forever. One that keeps running
but stays silent (a busy loop) is judged hung after a longer limit. All peers of a twin stack share this host (TTL
0), so their /proc entries are readable; a pid the bus never told us gets the plain silence rule.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

PROC = Path("/proc")
# Silence shorter than this is the normal wait for an answer: /proc is not read for it.
WATCH_AFTER_S = 0.1


def watch_after(limit_s: float) -> float:
    """When to start reading /proc in a silence: early enough for a verdict at limit_s to rest on samples."""
    return min(WATCH_AFTER_S, 0.5 * limit_s)


@dataclass(frozen=True)
class ProcSample:
    state: str  # the kernel's one-letter state: R running, S/I sleeping, D disk, T/t stopped, Z/X dead
    cpu_ticks: int  # user + system time of all its threads
    start_ticks: int  # when it started: a pid reused by a new process reads differently
    switches: int = 0  # context switches of its main thread, voluntary and not


def read_proc(pid: int, proc: Path = PROC) -> ProcSample | None:
    """/proc/<pid>/stat's state and times, or None when there is no such process."""
    try:
        text = (proc / str(pid) / "stat").read_text()
    except (OSError, ValueError):
        return None
    # The command name is in parentheses and may itself hold spaces or parentheses.
    fields = text[text.rfind(")") + 2:].split()
    switches = 0
    try:
        for line in (proc / str(pid) / "status").read_text().splitlines():
            if "ctxt_switches:" in line:
                switches += int(line.split(":")[1])
    except (OSError, ValueError):
        pass
    try:
        return ProcSample(fields[0], int(fields[11]) + int(fields[12]), int(fields[19]), switches)
    except (IndexError, ValueError):
        return None


class ProcessWatch:
    """The last wall time one process showed a sign of running; `verdict()` says whether silence means gone."""

    def __init__(self, name: str, read=read_proc):
        self.name, self._read = name, read
        self.pid: int | None = None
        self._first: ProcSample | None = None
        self._cpu_ticks: int | None = None
        self._switches: int | None = None
        self.last_sign_s: float | None = None
        self.exited = False

    def set_pid(self, pid: int) -> None:
        if pid > 0 and pid != self.pid:
            self.pid, self._first, self._cpu_ticks, self.last_sign_s, self.exited = pid, None, None, None, False
            self._switches = None

    def quiet(self) -> None:
        """The peer spoke: the next silence starts afresh."""
        self.last_sign_s = None

    def sample(self, now_s: float) -> None:
        if self.pid is None or self.exited:
            return
        got = self._read(self.pid)
        if got is None or got.state in "ZX" or (self._first is not None and got.start_ticks != self._first.start_ticks):
            self.exited = True
            return
        if self._first is None:
            self._first = got
        if self.last_sign_s is None:
            self.last_sign_s = now_s  # the silence began with the benefit of the doubt
        if got.state in "RD" or (self._cpu_ticks is not None and got.cpu_ticks != self._cpu_ticks) or \
                (self._switches is not None and got.switches != self._switches):
            self.last_sign_s = now_s
        self._cpu_ticks, self._switches = got.cpu_ticks, got.switches

    def judge(self, silent_s: float, limit_s: float, busy_limit_s: float) -> str | None:
        """Samples /proc once the silence is past watch_after(limit_s), on the silence's own time (only time the
        watcher ran counts), and returns the verdict: None while the silence may be load, else why it is gone."""
        if silent_s > watch_after(limit_s):
            self.sample(silent_s)
        return self.verdict(silent_s, silent_s, limit_s, busy_limit_s)

    def verdict(self, silent_s: float, now_s: float, limit_s: float, busy_limit_s: float) -> str | None:
        """None while the silence may be load; else why the peer counts as gone. Call sample() before."""
        if silent_s <= limit_s:
            return None
        if self.pid is None:
            return "silent"
        if self.exited:
            return f"pid {self.pid} has exited"
        if silent_s > busy_limit_s:
            return f"pid {self.pid} runs but has said nothing for {busy_limit_s:.0f} s (hung)"
        if self.last_sign_s is not None and now_s - self.last_sign_s <= limit_s:
            return None
        got = self._read(self.pid)
        stopped = got is not None and got.state in "Tt"
        return f"pid {self.pid} is {'stopped' if stopped else 'not running'}"
