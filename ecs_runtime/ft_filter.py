"""F/T filtering and gravity compensation (pure), and the wrench history the model reads.

Filter: a Kalman filter per axis over a random-walk wrench, measurement = the raw sample. With
measurement std r and process std q the steady-state gain K solves K^2 / (1 - K) = (q / r)^2; q = 0.16 r gives
K ~ 0.15: noise std down ~3.5x with a ~6 ms time constant at 1 kHz (tools/bench/calibration_acceptance.py prints both).
F = H = I and diagonal Q, R keep P diagonal, so the six-state filter is six scalar filters: they are written out here
(filterpy's KalmanFilter, the reference tests/test_ft_filter.py holds them to, took ~150 us a sample for the 6x6
matrix algebra: 15 % of a core at 1 kHz, and most of data collection's time).

Spike rejection: a sample whose innovation exceeds spike_gate_sigma standard deviations on any axis is dropped
(predict only). After spike_max_consecutive dropped samples in a row the change is taken as real (contact onset,
not a spike) and the filter restarts from the measurement.

Gravity compensation: the sensor axes are the EE axes (the sensor sits on the flange axis, cell.flange_to_tool_m from
the flange). With g_s the gravity vector in the sensor frame, the tool's weight reads F = m g_s, tau = c x m g_s.
The compensated wrench is the raw one minus bias minus that weight, moved to the EE origin.
"""
from __future__ import annotations

import collections
import dataclasses

import numpy as np

GRAVITY_BASE = np.array([0.0, 0.0, -9.81])
MODEL_WRENCH_HISTORY = 4  # the model's wrench input: the last 4 filtered readings after the action completed


@dataclasses.dataclass(frozen=True)
class FtCalibration:
    force_bias_n: np.ndarray  # (3,) sensor frame
    torque_bias_nm: np.ndarray  # (3,)
    tool_mass_kg: float
    tool_com_m: np.ndarray  # (3,) tool centre of mass, sensor frame


class WrenchFilter:
    def __init__(self, process_std: np.ndarray, measurement_std: np.ndarray, spike_gate_sigma: float,
                 spike_max_consecutive: int):
        self.q = np.asarray(process_std, float) ** 2  # per-axis process and measurement variances
        self.r = np.asarray(measurement_std, float) ** 2
        if self.q.shape != (6,) or self.r.shape != (6,):
            raise ValueError("process_std and measurement_std need 6 values each (force xyz, torque xyz)")
        self.x = np.zeros(6)
        self.p = self.r.copy()
        self.gate = spike_gate_sigma
        self.max_consecutive = spike_max_consecutive
        self.initialised = False
        self.consecutive_rejected = 0
        self.rejected = 0

    def update(self, z: np.ndarray) -> np.ndarray:
        """Feeds one raw sample (6,); returns the filtered estimate. Raises ValueError on a non-finite sample."""
        z = np.asarray(z, float)
        if z.shape != (6,) or not np.isfinite(z).all():
            raise ValueError(f"wrench sample must be 6 finite numbers, got {z!r}")
        if not self.initialised:
            self._restart(z)
            return self.estimate
        p = self.p + self.q  # predict: x stays, the random walk widens P
        innovation = z - self.x
        s = p + self.r
        if (innovation * innovation > self.gate * self.gate * s).any():
            self.p = p
            self.consecutive_rejected += 1
            self.rejected += 1
            if self.consecutive_rejected > self.max_consecutive:
                self._restart(z)
            return self.estimate
        self.consecutive_rejected = 0
        k = p / s
        self.x = self.x + k * innovation
        self.p = (1.0 - k) ** 2 * p + k * k * self.r  # Joseph form, as filterpy's update
        return self.estimate

    def _restart(self, z):
        self.x = z.copy()
        self.p = self.r.copy()
        self.initialised = True
        self.consecutive_rejected = 0

    @property
    def estimate(self) -> np.ndarray:
        return self.x.copy()


def gravity_compensate(wrench_sensor: np.ndarray, R_base_ee: np.ndarray, calib: FtCalibration,
                       sensor_in_ee_m: np.ndarray) -> np.ndarray:
    """(6,) sensor-frame reading -> (6,) external wrench on the tool, EE frame, about the EE origin."""
    g_s = np.asarray(R_base_ee).T @ GRAVITY_BASE
    weight = calib.tool_mass_kg * g_s
    force = wrench_sensor[:3] - calib.force_bias_n - weight
    torque = wrench_sensor[3:] - calib.torque_bias_nm - _cross(calib.tool_com_m, weight)
    return np.concatenate([force, torque + _cross(sensor_in_ee_m, force)])


def _cross(a, b) -> np.ndarray:
    # np.cross costs ~40 us on 3-vectors (axis handling); this runs for every published wrench
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


class WrenchHistory:
    """Timestamped filtered wrenches; `after(t, n)` is the one definition of "n readings after t"."""

    def __init__(self, maxlen: int):
        self._times = collections.deque(maxlen=maxlen)
        self._wrenches = collections.deque(maxlen=maxlen)

    def append(self, utime: int, wrench: np.ndarray) -> None:
        if self._times and utime < self._times[-1]:
            raise ValueError(f"wrench history must be in time order: {utime} after {self._times[-1]}")
        self._times.append(int(utime))
        self._wrenches.append(np.asarray(wrench, float))

    def __len__(self) -> int:
        return len(self._times)

    def latest_utime(self) -> int | None:
        return self._times[-1] if self._times else None

    def after(self, utime: int, n: int = MODEL_WRENCH_HISTORY) -> np.ndarray:
        """(n, 6): the n most recent readings stamped at or after utime. LookupError if fewer exist."""
        times = np.fromiter(self._times, np.int64, len(self._times))
        idx = np.nonzero(times >= utime)[0]
        if len(idx) < n:
            raise LookupError(f"only {len(idx)} filtered wrenches since t={utime}, need {n}")
        return np.stack([self._wrenches[i] for i in idx[-n:]])


class FtPipeline:
    """Raw samples in, filtered + compensated samples out at a fixed rate. Used by ecs-ft and by data collection."""

    def __init__(self, wrench_filter: WrenchFilter, calib: FtCalibration, sensor_in_ee_m, publish_period_us: int,
                 history_len: int = 256):
        self.filter = wrench_filter
        self.calib = calib
        self.sensor_in_ee_m = np.asarray(sensor_in_ee_m, float)
        self.period_us = int(publish_period_us)
        self.next_publish_us: int | None = None
        self.history = WrenchHistory(history_len)

    def push(self, utime: int, raw: np.ndarray, R_base_ee: np.ndarray | None) -> np.ndarray | None:
        """Feeds one raw reading; returns the compensated wrench when one is due (and records it), else None.

        Without an EE orientation (R_base_ee None) the reading is still filtered and the output schedule still runs,
        but nothing is put out: the filter's state and phase depend only on the raw stream, not on when the
        orientation first came."""
        filtered = self.filter.update(raw)
        if self.next_publish_us is None:
            self.next_publish_us = utime
        if utime < self.next_publish_us:
            return None
        self.next_publish_us += self.period_us * max(1, (utime - self.next_publish_us) // self.period_us + 1)
        if R_base_ee is None:
            return None
        out = gravity_compensate(filtered, R_base_ee, self.calib, self.sensor_in_ee_m)
        self.history.append(utime, out)
        return out
