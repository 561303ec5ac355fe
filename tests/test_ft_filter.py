import numpy as np
import pytest

from ecs_runtime import se3
from ecs_runtime.ft_filter import (FtCalibration, FtPipeline, WrenchFilter, WrenchHistory, gravity_compensate)

R_STD = np.array([0.06] * 3 + [0.003] * 3)


def make_filter(gate=6.0, consecutive=5):
    return WrenchFilter(0.16 * R_STD, R_STD, gate, consecutive)


def run(f, signal):
    return np.array([f.update(z) for z in signal])


def test_noise_is_reduced_at_least_3x():
    rng = np.random.default_rng(0)
    truth = np.array([1.0, -2.0, 5.0, 0.1, 0.0, -0.05])
    out = run(make_filter(), truth + rng.normal(size=(5000, 6)) * R_STD)[500:]
    ratio = np.std(out - truth, axis=0) / R_STD
    assert np.all(ratio < 1 / 3), ratio


def test_step_response_is_fast_and_exact():
    f = make_filter()
    signal = np.zeros((200, 6))
    signal[50:, 2] = 5.0  # a 5 N contact onset at sample 50 (1 kHz)
    out = run(f, signal)
    reached = np.argmax(out[:, 2] > 0.63 * 5.0) - 50
    assert 0 < reached <= 20  # <= 20 ms to 63 %
    assert out[-1, 2] == pytest.approx(5.0, abs=1e-3)


def test_isolated_spikes_are_rejected():
    f = make_filter()
    signal = np.tile([0.0, 0.0, 2.0, 0.0, 0.0, 0.0], (300, 1))
    signal[100, 2] = 40.0  # a one-sample 38 N spike
    signal[200:202, 0] = -25.0  # a two-sample spike
    out = run(f, signal)
    assert np.max(np.abs(out[:, 2] - 2.0)) < 0.05
    assert np.max(np.abs(out[:, 0])) < 0.05
    assert f.rejected == 3


def test_non_finite_samples_are_errors():
    with pytest.raises(ValueError, match="6 finite numbers"):
        make_filter().update([0, 0, np.nan, 0, 0, 0])


def test_gravity_compensation_known_numbers():
    calib = FtCalibration(np.array([0.1, 0.2, 0.3]), np.array([0.01, 0.02, 0.03]), 0.5, np.array([0.0, 0.0, 0.1]))
    R = se3.rotvec_to_matrix([np.pi, 0, 0])  # sensor z points down, so gravity is +z in the sensor frame
    weight = np.array([0.0, 0.0, 0.5 * 9.81])
    reading = np.concatenate([calib.force_bias_n + weight, calib.torque_bias_nm])  # COM on the axis: no torque
    np.testing.assert_allclose(gravity_compensate(reading, R, calib, np.zeros(3)), 0, atol=1e-12)
    R = se3.rotvec_to_matrix([0, np.pi / 2, 0])  # tool horizontal
    g_s = R.T @ [0, 0, -9.81]
    weight = 0.5 * g_s
    reading = np.concatenate([calib.force_bias_n + weight + [0, 0, 3.0],
                              calib.torque_bias_nm + np.cross(calib.tool_com_m, weight)])
    out = gravity_compensate(reading, R, calib, np.array([0, 0, 0.035]))
    np.testing.assert_allclose(out[:3], [0, 0, 3.0], atol=1e-12)
    np.testing.assert_allclose(out[3:], np.cross([0, 0, 0.035], [0, 0, 3.0]), atol=1e-12)


def test_history_after_is_the_one_definition():
    h = WrenchHistory(16)
    for k in range(10):
        h.append(1000 * k, np.full(6, k))
    got = h.after(5000, 4)
    np.testing.assert_array_equal(got[:, 0], [6, 7, 8, 9])
    with pytest.raises(LookupError, match="only 2 filtered wrenches"):
        h.after(8000, 4)
    with pytest.raises(ValueError, match="time order"):
        h.append(0, np.zeros(6))


def test_pipeline_publishes_at_a_fixed_rate():
    calib = FtCalibration(np.zeros(3), np.zeros(3), 0.0, np.zeros(3))
    pipe = FtPipeline(make_filter(), calib, np.zeros(3), publish_period_us=10_000)
    published = [u for u in range(0, 100_000, 1000) if pipe.push(u, np.zeros(6), np.eye(3)) is not None]
    assert published == list(range(0, 100_000, 10_000))
    assert len(pipe.history) == 10


def test_matches_filterpy_kalman_filter_sample_for_sample():
    """The six scalar filters are filterpy's six-state KalmanFilter (F = H = I, diagonal Q, R), spikes and restarts
    included."""
    from filterpy.kalman import KalmanFilter
    gate, consecutive = 6.0, 5
    ref = KalmanFilter(dim_x=6, dim_z=6)
    ref.F, ref.H = np.eye(6), np.eye(6)
    ref.Q, ref.R = np.diag((0.16 * R_STD) ** 2), np.diag(R_STD ** 2)
    rng = np.random.default_rng(3)
    signal = np.array([1.0, -2.0, 5.0, 0.1, 0.0, -0.05]) + rng.normal(size=(3000, 6)) * R_STD
    signal[500, 2] += 40.0  # an isolated spike
    signal[1500:, 0] += 8.0  # a contact onset: rejected, then taken as real after `consecutive` samples
    f = make_filter(gate, consecutive)
    started, run_of_rejects, rejected = False, 0, 0
    for z in signal:
        got = f.update(z)
        if not started:
            ref.x, ref.P, started = z.reshape(6, 1).copy(), ref.R.copy(), True
        else:
            ref.predict()
            sigma = np.sqrt(np.diag(ref.P) + np.diag(ref.R))
            if np.any(np.abs(z - ref.x[:, 0]) > gate * sigma):
                run_of_rejects += 1
                rejected += 1
                if run_of_rejects > consecutive:
                    ref.x, ref.P, run_of_rejects = z.reshape(6, 1).copy(), ref.R.copy(), 0
            else:
                run_of_rejects = 0
                ref.update(z)
        np.testing.assert_allclose(got, ref.x[:, 0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(f.p, np.diag(ref.P), rtol=1e-12, atol=1e-15)
    assert f.rejected == rejected > consecutive
