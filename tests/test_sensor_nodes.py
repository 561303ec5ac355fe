"""ecs-ft and ecs-camera as I/O shells over the pure pieces; calibration files."""
import subprocess
import sys
import threading
import types
from pathlib import Path

import numpy as np
import pytest

from ecs_runtime import channels, ecs_lcm, se3
from ecs_runtime.bus import open_bus
from ecs_runtime.calibration.camera import CameraSolution
from ecs_runtime.calibration.files import (CalibrationFileError, ft_tool, load_camera, load_ft,
                                          write_camera, write_ft)
from ecs_runtime.calibration.ft import FtSolution
from ecs_runtime.camera_node import depth_to_points, stream
from ecs_runtime.clock import WallClock
from ecs_runtime.config import EcsConfig, load_config
from ecs_runtime.ft_filter import FtCalibration
from ecs_runtime.ft_node import FtNode

CALIB = FtCalibration(np.array([0.8, -0.5, 1.2]), np.array([0.02, 0.03, -0.01]), 0.2, np.array([0.0, 0.0, 0.09]))
SENSOR_IN_EE_M = load_config(EcsConfig).cell.sensor_in_ee_m()


class StampedClock(WallClock):
    """The clock of the test's made-up stamps: its present is `utime`."""

    def __init__(self, utime: int):
        self.utime = utime

    def now_utime(self) -> int:
        return self.utime


def pump(bus):
    """Handles every message published so far (memq:// delivers in order): no wall-time window that a loaded host
    could let pass before the messages are handled."""
    while bus.handle_timeout(0) > 0:
        pass


def test_ft_node_filters_and_compensates_over_lcm():
    cfg = load_config(EcsConfig).ft_node
    bus = open_bus("memq://")
    node = FtNode(cfg, SENSOR_IN_EE_M, CALIB, bus, StampedClock(1_200_000))
    out = []
    bus.subscribe(channels.WRENCH_FILTERED, lambda c, d: out.append(ecs_lcm.wrench_t.decode(d)))
    R = se3.rotvec_to_matrix([0.3, -0.2, 0.1])
    state = ecs_lcm.robot_state_t()
    _, state.ee_quaternion_wxyz = se3.pose_to_pq(se3.make_pose(R, np.zeros(3)))
    state.utime = 1_000_000
    bus.publish(channels.ROBOT_STATE, state.encode())
    pump(bus)
    g_s = R.T @ [0, 0, -9.81]
    contact = np.array([0.0, 0.0, 4.0])
    rng = np.random.default_rng(0)
    for k in range(400):
        raw = ecs_lcm.wrench_t()
        raw.utime, raw.rdt_sequence = 1_000_000 + 1000 * k, k
        f = CALIB.force_bias_n + CALIB.tool_mass_kg * g_s + contact + rng.normal(size=3) * 0.06
        t = CALIB.torque_bias_nm + np.cross(CALIB.tool_com_m, CALIB.tool_mass_kg * g_s)
        raw.force_n, raw.torque_nm = list(f), list(t)
        if k == 200:
            raw.force_n = [float("nan"), 0.0, 0.0]  # counted and dropped
        bus.publish(channels.WRENCH_RAW, raw.encode())
        pump(bus)
        if k % 50 == 0:
            state.utime = raw.utime  # the bridge stamps both on one clock
            bus.publish(channels.ROBOT_STATE, state.encode())
    pump(bus)
    assert 35 <= len(out) <= 41  # 100 Hz over 0.4 s of samples
    last = out[-1]
    assert last.kind == ecs_lcm.wrench_t.KIND_FILTERED and last.frame == "ee"
    np.testing.assert_allclose(last.force_n, contact, atol=0.1)
    assert node.rejected == 1


def test_ft_node_publishes_nothing_without_a_fresh_ee_orientation():
    bus = open_bus("memq://")
    node = FtNode(load_config(EcsConfig).ft_node, SENSOR_IN_EE_M, CALIB, bus, StampedClock(0))
    out = []
    bus.subscribe(channels.WRENCH_FILTERED, lambda c, d: out.append(d))
    raw = ecs_lcm.wrench_t()
    for k in range(30):
        raw.utime = 1000 * k
        bus.publish(channels.WRENCH_RAW, raw.encode())
    pump(bus)
    assert out == [] and node.stale


def test_ft_node_filters_only_this_clocks_readings():
    """A log replayed onto the bus (another time's stamps) or a reading older than the last one never reaches the
    filter: the output is what the live stream alone gives."""
    cfg = load_config(EcsConfig).ft_node
    outs = []
    for replayed in (False, True):
        bus = open_bus("memq://")
        node = FtNode(cfg, SENSOR_IN_EE_M, CALIB, bus, StampedClock(100_200_000))
        out = []
        bus.subscribe(channels.WRENCH_FILTERED, lambda c, d, out=out: out.append(ecs_lcm.wrench_t.decode(d)))
        rng = np.random.default_rng(2)
        for k in range(300):
            t = 100_000_000 + 1000 * k
            if k % 10 == 0:
                state = ecs_lcm.robot_state_t()
                state.utime, state.ee_quaternion_wxyz = t, [1.0, 0.0, 0.0, 0.0]
                bus.publish(channels.ROBOT_STATE, state.encode())
            raw = ecs_lcm.wrench_t()
            raw.utime, raw.rdt_sequence = t, k
            raw.force_n, raw.torque_nm = list(rng.normal(size=3) + [0.0, 0.0, 5.0]), [0.0, 0.0, 0.0]
            bus.publish(channels.WRENCH_RAW, raw.encode())
            if replayed:
                for stamp in (t - 30_000_000, t - 1500):  # an earlier run's reading; one out of order
                    old = ecs_lcm.wrench_t()
                    old.utime, old.force_n = stamp, [40.0, -40.0, 40.0]
                    bus.publish(channels.WRENCH_RAW, old.encode())
                if k % 10 == 0:
                    state.utime, state.ee_quaternion_wxyz = t - 30_000_000, [0.0, 1.0, 0.0, 0.0]
                    bus.publish(channels.ROBOT_STATE, state.encode())
            pump(bus)
        outs.append([(m.utime, list(m.force_n)) for m in out])
        if replayed:
            dropped = node.mirror.dropped
            assert dropped(channels.WRENCH_RAW) == 2 * 300 and dropped(channels.ROBOT_STATE) == 30
    live, with_replay = outs
    assert live and with_replay == live


def test_depth_to_points_uses_the_intrinsics_decimation_and_roi():
    depth = np.full((8, 8), 2.0)
    depth[0, 0] = 0.0  # invalid
    pts = depth_to_points(depth, fx=4.0, fy=4.0, cx=3.5, cy=3.5, decimation=2, roi_min_m=[-10, -10, 0],
                          roi_max_m=[10, 10, 10])
    assert len(pts) == 15 and pts.dtype == np.float32
    np.testing.assert_allclose(sorted(set(np.round(pts[:, 0], 6))), [-1.5, -0.5, 0.5, 1.5])  # (u - cx) z / fx
    cropped = depth_to_points(depth, 4.0, 4.0, 3.5, 3.5, 2, [0.0, -10, 0], [10, 10, 10])
    assert np.all(cropped[:, 0] >= 0) and len(cropped) == 8


class FakeDepthCamera:
    """pyrealsense2's pipeline as stream() uses it: each wait_for_frames gives the device's next frame."""

    def __init__(self):
        self.frames = 0

    def wait_for_frames(self):
        self.frames += 1
        frame = types.SimpleNamespace(get_timestamp=lambda n=self.frames: 1000.0 * n,
                                      get_data=lambda: np.full((8, 8), 1000, np.uint16))
        return types.SimpleNamespace(get_depth_frame=lambda: frame)


def test_the_camera_node_answers_a_request_with_the_next_frame_not_the_next_period():
    config = load_config(EcsConfig, None, ["camera_node.rate_hz=0.001", "camera_node.decimation=1",
                                           "camera_node.roi_min_m=[-5, -5, 0]"])
    bus = open_bus("memq://")
    clouds = []

    def on_cloud(_channel, data):  # as the runtime does once the arm has settled: ask for the next frame
        clouds.append(ecs_lcm.point_cloud_t.decode(data))
        req = ecs_lcm.camera_request_t()
        req.utime, req.request_id = clouds[-1].utime, len(clouds)
        bus.publish(channels.CAMERA_REQUEST, req.encode())
    bus.subscribe(channels.CAMERA_CLOUD, on_cloud)
    bus.publish(channels.CAMERA_REQUEST, b"not a request")  # dropped with a line, not a frame
    intr = types.SimpleNamespace(fx=4.0, fy=4.0, ppx=3.5, ppy=3.5)
    # A period of 1000 s: only requests can make three frames come; the thread's join bounds a hang, nothing else.
    done = []
    worker = threading.Thread(target=lambda: done.append(stream(FakeDepthCamera(), 0.001, intr, config.camera_node,
                                                                bus, 3)), daemon=True)
    worker.start()
    worker.join(30.0)
    assert done == [3] and [c.seq for c in clouds] == [1, 2, 3]
    assert [c.utime for c in clouds] == [1_000_000, 2_000_000, 3_000_000]  # each frame's own capture time
    assert all(c.num_points == 64 for c in clouds)


def test_camera_node_without_a_device_says_so_and_exits_nonzero():
    proc = subprocess.run([sys.executable, "-m", "ecs_runtime.camera_node", "--set", "lcm.url=memq://"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert "pyrealsense2 is not installed" in proc.stderr or "no RealSense device" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_an_ft_calibration_names_its_tool_and_another_tool_is_refused(tmp_path):
    """The mass and centre of mass compensated are the tool's: a run holding another tool must not use them."""
    write_ft(tmp_path / "ft.toml", FtSolution(CALIB, 0.01, 0.001, 20.0, 12), "test", "train_b")
    assert ft_tool(tmp_path / "ft.toml") == "train_b"
    assert load_ft(tmp_path / "ft.toml", "train_b").tool_mass_kg > 0  # its own tool: accepted
    with pytest.raises(CalibrationFileError, match="made with the tool 'train_b', the cell holds 'unseen'"):
        load_ft(tmp_path / "ft.toml", "unseen")
    old = "\n".join(l for l in (tmp_path / "ft.toml").read_text().splitlines() if not l.startswith("tool ="))
    (tmp_path / "old.toml").write_text(old)  # made before calibrations named their tool: nothing to check against
    assert ft_tool(tmp_path / "old.toml") is None
    load_ft(tmp_path / "old.toml", "unseen")
    (tmp_path / "bad.toml").write_text(old + "\ntool = 3\n")
    for read in (ft_tool, load_ft):
        with pytest.raises(CalibrationFileError, match="'tool' must be a spatula name"):
            read(tmp_path / "bad.toml")


def test_calibration_files_round_trip_and_name_the_command(tmp_path):
    write_ft(tmp_path / "ft.toml", FtSolution(CALIB, 0.01, 0.001, 20.0, 12), "test", "train_a")
    got = load_ft(tmp_path / "ft.toml")
    np.testing.assert_allclose(got.force_bias_n, CALIB.force_bias_n)
    assert got.tool_mass_kg == pytest.approx(0.2)
    assert "made_utc" in (tmp_path / "ft.toml").read_text()
    T = se3.make_pose(se3.rotvec_to_matrix([1.0, 2.0, 0.5]), [1.0, 0.2, 0.4])
    write_camera(tmp_path / "cam.toml", CameraSolution(T, np.zeros(3), 2e-4, 5e-4, 3.0, 16), "test", 1)
    np.testing.assert_allclose(load_camera(tmp_path / "cam.toml"), T, atol=1e-8)
    with pytest.raises(CalibrationFileError, match="ecs-calibrate ft"):
        load_ft(tmp_path / "none.toml")
    (tmp_path / "bad.toml").write_text('kind = "ft"\nforce_bias_n = [1, 2]\n')
    with pytest.raises(CalibrationFileError, match="force_bias_n"):
        load_ft(tmp_path / "bad.toml")
    with pytest.raises(CalibrationFileError, match="not a camera calibration"):
        load_camera(tmp_path / "ft.toml")


def test_shipped_twin_calibrations_load(repo):
    cfg = load_config(EcsConfig)
    ft = load_ft(Path(cfg.calibration.ft_file))
    T = load_camera(Path(cfg.calibration.camera_file))
    assert ft.tool_mass_kg > 0 and T.shape == (4, 4)
    assert "ecs-calibrate ft on the twin" in (repo / "ecs_runtime" / "configs" / "calib" / "twin_ft.toml").read_text()


def test_ft_output_does_not_depend_on_when_the_orientation_first_came():
    """The filter and its output schedule run from the first raw sample: a node that sees the EE orientation 5 ms
    later puts out the same wrenches at the same stamps from then on (seeded twin runs rely on it)."""
    cfg = load_config(EcsConfig).ft_node
    outs = []
    for first_state in (0, 5):
        bus = open_bus("memq://")
        FtNode(cfg, SENSOR_IN_EE_M, CALIB, bus, StampedClock(1_050_000))
        out = []
        bus.subscribe(channels.WRENCH_FILTERED, lambda c, d, out=out: out.append(ecs_lcm.wrench_t.decode(d)))
        rng = np.random.default_rng(1)
        for k in range(100):
            if k >= first_state and k % 5 == 0:
                state = ecs_lcm.robot_state_t()
                state.utime, state.ee_quaternion_wxyz = 1_000_000 + 1000 * k, [1.0, 0.0, 0.0, 0.0]
                bus.publish(channels.ROBOT_STATE, state.encode())
            raw = ecs_lcm.wrench_t()
            raw.utime, raw.rdt_sequence = 1_000_000 + 1000 * k, k
            raw.force_n, raw.torque_nm = list(rng.normal(size=3)), [0.0, 0.0, 0.0]
            bus.publish(channels.WRENCH_RAW, raw.encode())
        pump(bus)
        outs.append({m.utime: list(m.force_n) for m in out})
    early, late = outs
    assert late and set(late) <= set(early)
    assert all(late[t] == early[t] for t in late)
