"""The one LCM log writer: a run's every message (ecs-runtime) or a collected trajectory's (ecs_twin.collection),
in the format lcm-logger writes and lcm-logplayer replays."""
from __future__ import annotations

import logging
from pathlib import Path

import lcm

log = logging.getLogger("ecs-recorder")


class Recorder:
    """Messages into one LCM log, stamped by the clock (or the stamp given). A write that fails (a full disk) stops
    the log, not the job: `error` says why, and what was written stays."""

    def __init__(self, path: Path, clock=None):
        self.path, self.clock = path, clock
        self.log = lcm.EventLog(str(path), "w", overwrite=True)
        self.count = 0
        self.error: str | None = None

    def write(self, channel: str, data: bytes, utime: int | None = None) -> None:
        if self.error is not None:
            return
        try:
            self.log.write_event(self.clock.now_utime() if utime is None else int(utime), channel, data)
        except (OSError, IOError) as exc:
            self.error = f"{self.path}: {getattr(exc, 'strerror', None) or exc}"
            log.error("the log stopped: %s", self.error)
            return
        self.count += 1

    def close(self) -> None:
        self.log.close()
