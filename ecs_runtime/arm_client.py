"""Driving the arm through firmware_bridge over LCM: arm a session, send targets in steps the guard accepts,
wait for them to be reached and settled, read the F/T and clouds. Used by calibration and the runtime.

Every wait and time stamp is on the clock it is given (clock.py): twin time on the twin, so a loaded host slows it
down and never times it out."""
from __future__ import annotations

import collections
import logging
import random

import numpy as np

from ecs_runtime import auth, channels, ecs_lcm, se3
from ecs_runtime.clock import WallClock
from ecs_runtime.messages import cloud_points
from ecs_runtime.mirror import BusMirror, Received

log = logging.getLogger("ecs-arm-client")


class ArmClientError(RuntimeError):
    pass


def tare_records(bridge) -> int:
    """The raw F/T records the bridge publishes while it fills its force tare's window (config.bridge: tare_samples
    records, one in wrench_decimation published)."""
    return -(-bridge.tare_samples // bridge.wrench_decimation)


class ArmClient:
    def __init__(self, bus, max_step_m: float, max_step_rad: float, max_age_s: float = 0.3, clock=None,
                 check=None, key: bytes | None = None, mirror: BusMirror | None = None, raw_wrenches: bool = False,
                 tare_records: int = 1):
        """mirror: the process's view of the bus, shared with what else it reads (a new one if None).
        raw_wrenches: keep every raw F/T record (F/T calibration); nothing else reads them here.
        tare_records: raw F/T records to hear before arming (tare_records(config.bridge)): the bridge arms on the
        mean of its last ones, its force tare."""
        self.bus = bus
        self.key = key  # the arm key (auth.py): the bridge drops targets and requests not signed with it
        self.clock = clock or WallClock()
        self.check = check  # runs between waits; raises to end them (a process of the cell died, say)
        self.max_step_m, self.max_step_rad, self.max_age_s = max_step_m, max_step_rad, max_age_s
        self.session_id = random.randint(1, 2**62)
        self.seq = 0
        self.armed_before = False
        self.faults: list[ecs_lcm.fault_t] = []
        self.wrenches: collections.deque = collections.deque(maxlen=5000)  # (arrival s, wrench_t), raw_wrenches
        self.raw_wrenches, self.tare_records = raw_wrenches, tare_records
        self.raw_heard = 0  # raw F/T records heard while following them
        self.mirror = mirror or BusMirror(bus, self.clock, channels.MalformedReport(log))
        # Faults come from several processes, so only the present counts, not the order.
        self.mirror.follow(channels.FAULT, keep=lambda r: self.faults.append(r.msg), stamps="present",
                           queue_capacity=5000)
        self.mirror.follow(channels.ROBOT_STATE, queue_capacity=5000)
        self.mirror.follow(channels.CAMERA_CLOUD, queue_capacity=5000)
        if raw_wrenches:
            self.mirror.follow(channels.WRENCH_RAW, keep=self._keep_wrench, queue_capacity=5000)

    def _keep_wrench(self, r: Received) -> None:
        self.wrenches.append((r.arrived_s, r.msg))
        self._count_raw(r)

    def _count_raw(self, _r: Received) -> None:
        self.raw_heard += 1

    def _hear_tare_window(self) -> None:
        """Until the bridge's force tare has its records: tare_records raw records heard from now on. A twin that has
        just started publishes its first on its first ticks; a sensor streaming at 1 kHz fills 50 in 0.05 s."""
        following = self.raw_wrenches
        if not following:
            self.mirror.follow(channels.WRENCH_RAW, keep=self._count_raw, queue_capacity=5000)
        start = self.raw_heard
        try:
            if self.mirror.wait_for(lambda: self.raw_heard - start >= self.tare_records, 5.0, check=self.check) is None:
                raise ArmClientError(f"no force tare: {self.raw_heard - start} of the {self.tare_records} raw F/T "
                                     "records it needs came from firmware_bridge in 5 s (is the F/T sensor streaming?)")
        finally:
            if not following:
                self.mirror.unfollow(channels.WRENCH_RAW)

    @property
    def state(self) -> ecs_lcm.robot_state_t | None:
        """The bridge's newest robot state."""
        return self.mirror.latest(channels.ROBOT_STATE)

    @property
    def state_time(self) -> float | None:
        """When it came, on the clock."""
        return self.mirror.arrived_s(channels.ROBOT_STATE)

    @property
    def cloud(self) -> ecs_lcm.point_cloud_t | None:
        """The newest camera cloud."""
        return self.mirror.latest(channels.CAMERA_CLOUD)

    def spin(self, seconds: float) -> None:
        self.mirror.wait_for(lambda: False, seconds, check=self.check)

    def wait_for(self, predicate, timeout_s: float, what: str):
        value = self.mirror.wait_for(predicate, timeout_s, check=self.check)
        if value is None:
            raise ArmClientError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        return value

    def pose(self) -> np.ndarray:
        if self.state is None:
            raise ArmClientError("no robot state")
        return se3.pose_from_pq(self.state.ee_position_m, self.state.ee_quaternion_wxyz)

    def arm(self) -> None:
        # Held in place on a twin: the bridge's start-up, however long it takes, is not twin time (seeded runs repeat).
        if self.clock.wait_in_place(self.bus, lambda: self.state is not None, 10.0, check=self.check) is None:
            raise ArmClientError("timed out after 10 s waiting for robot state from firmware_bridge")
        self._hear_tare_window()
        if self.armed_before:
            self.session_id, self.seq = random.randint(1, 2**62), 0  # the bridge arms a session once
        self.armed_before = True
        req = ecs_lcm.bridge_request_t()
        req.utime, req.session_id, req.request, req.reason = self.clock.now_utime(), self.session_id, req.REQUEST_ARM, "ecs"
        self.bus.publish(channels.BRIDGE_REQUEST, self._signed(req).encode())
        self.wait_for(lambda: self.state.session_id == self.session_id and
                      self.state.guard_state == ecs_lcm.robot_state_t.GUARD_ARMED, 5.0, "the bridge to arm")

    def disarm(self, wait: bool = True) -> None:
        req = ecs_lcm.bridge_request_t()
        req.utime, req.session_id, req.request, req.reason = self.clock.now_utime(), self.session_id, req.REQUEST_DISARM, "done"
        self.bus.publish(channels.BRIDGE_REQUEST, self._signed(req).encode())
        if wait:
            self.spin(0.05)

    def send(self, T: np.ndarray) -> int:
        p, q = se3.pose_to_pq(T)
        self.seq += 1
        msg = ecs_lcm.ee_target_t()
        msg.utime, msg.session_id, msg.seq = self.clock.now_utime(), self.session_id, self.seq
        msg.position_m, msg.quaternion_wxyz, msg.max_age_s = list(p), list(q), self.max_age_s
        self.bus.publish(channels.EE_TARGET, self._signed(msg).encode())
        return self.seq

    def answered(self, seq: int) -> bool:
        """The bridge has accepted or rejected our target seq (not merely someone's target: unsigned and replayed
        ones are rejected too)."""
        s = self.state
        return s.session_id == self.session_id and (s.last_accepted_seq >= seq or s.last_rejected_seq >= seq)

    def send_and_confirm(self, T: np.ndarray, timeout_s: float = 2.0) -> int:
        """Sends one target; its seq once the guard has accepted it, ArmClientError if it rejected it."""
        seq = self.send(T)
        self.wait_for(lambda: self.answered(seq), timeout_s, f"the bridge to answer target {seq}")
        if self.state.last_accepted_seq < seq:
            raise ArmClientError(f"bridge rejected target {seq} (robot_state_t reject code "
                                 f"{self.state.last_rejection})")
        return seq

    def _signed(self, msg):
        if self.key is None:
            raise ArmClientError("no arm key: the bridge would drop an unsigned target or request (auth.py)")
        return auth.sign(msg, self.key)

    def _check(self):
        s = self.state
        if s.guard_state == ecs_lcm.robot_state_t.GUARD_FAULT:
            raise ArmClientError(f"bridge fault: {self.latched_fault_reason()}")

    def latched_fault(self) -> str | None:
        """What latched the guard: the newest latched fault heard, not what came after it (e.g. "arm link back")."""
        latched = [f for f in self.faults if f.latched and f.code != ecs_lcm.fault_t.FAULT_CLEARED]
        return latched[-1].message if latched else None

    def latched_fault_reason(self) -> str:
        latched = self.latched_fault()
        if latched is not None:
            return latched
        return self.faults[-1].message if self.faults else "no fault message received"

    def move_to(self, T_goal: np.ndarray, settle_s: float, timeout_s: float = 30.0,
                tolerance_m: float = 0.003, tolerance_rad: float = 0.02) -> None:
        """Steps toward T_goal from the measured pose (each step within the guard's limits), then settles."""
        deadline = self.clock.now_s() + timeout_s
        while True:
            self._check()
            T = self.pose()
            delta = se3.log6(se3.inverse(T) @ T_goal)
            dist, angle = np.linalg.norm(T_goal[:3, 3] - T[:3, 3]), np.linalg.norm(delta[3:])
            if dist < tolerance_m and angle < tolerance_rad:
                break
            scale = min(1.0, 0.8 * self.max_step_m / max(dist, 1e-9), 0.8 * self.max_step_rad / max(angle, 1e-9))
            step = T.copy()
            step[:3, 3] = T[:3, 3] + scale * (T_goal[:3, 3] - T[:3, 3])
            step[:3, :3] = T[:3, :3] @ se3.rotvec_to_matrix(scale * delta[3:])
            self.send_and_confirm(step if scale < 1.0 else T_goal)
            if not self.reached(10.0):
                raise ArmClientError("timed out after 10 s waiting for the setpoint to reach the target")
            self.spin(0.05)
            if self.clock.now_s() > deadline:
                raise ArmClientError("could not reach the pose (controller error or a blocked path)")
            if scale >= 1.0:
                # Last step sent: the impedance controller stops short under load, so accept what it reaches.
                if not self.stopped(0.002, 10.0):
                    raise ArmClientError("timed out after 10 s waiting for the arm to stop")
                break
        self.spin(settle_s)

    def reached(self, timeout_s: float) -> bool:
        """The bridge's setpoint has reached the accepted target (within timeout_s)."""
        return self.mirror.wait_for(lambda: self.state.setpoint_at_target, timeout_s, check=self.check) is not None

    def stopped(self, speed_m_per_s: float, timeout_s: float) -> bool:
        """The arm moves slower than speed_m_per_s (within timeout_s)."""
        return self.mirror.wait_for(lambda: np.linalg.norm(self.state.ee_twist[:3]) < speed_m_per_s, timeout_s,
                                    check=self.check) is not None

    def raw_wrenches_since(self, t_s: float) -> tuple[np.ndarray, list]:
        """(n, 6) raw F/T records that came at t_s (clock) or later, and the messages (needs raw_wrenches)."""
        rows = [(m, t) for t, m in self.wrenches if t >= t_s]
        return np.array([list(m.force_n) + list(m.torque_nm) for m, _ in rows]).reshape(-1, 6), [m for m, _ in rows]

    def cloud_after(self, t_s: float, timeout_s: float = 3.0) -> np.ndarray:
        """The points of the first camera cloud to come after t_s (clock)."""
        self.wait_for(lambda: (self.mirror.arrived_s(channels.CAMERA_CLOUD) or -np.inf) > t_s, timeout_s,
                      "a camera cloud")
        return cloud_points(self.cloud)


def rotation_about_base(T: np.ndarray, rotvec_deg) -> np.ndarray:
    """T with its orientation turned by rotvec (deg, base frame) about its own origin."""
    out = T.copy()
    out[:3, :3] = se3.rotvec_to_matrix(np.radians(rotvec_deg)) @ T[:3, :3]
    return out

