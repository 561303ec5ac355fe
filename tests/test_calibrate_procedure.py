"""ecs-calibrate end to end on the twin: ecs-sim and firmware_bridge as real processes, LCM on loopback."""
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("mujoco")

from bridge_harness import free_udp_port, private_lcm_url, stack_sets  # noqa: E402
from ecs_runtime.calibration.files import load_camera, load_ft  # noqa: E402
from ecs_runtime.config import EcsConfig, load_config  # noqa: E402
from ecs_twin.camera import look_at  # noqa: E402

QUICK = ["sim.realtime_factor=0", "calibrate.settle_s=0.5", "calibrate.ft_samples_per_pose=150", "calibrate.camera_clouds_per_pose=1"]


def calibrate(kind, out, extra=()):
    port = free_udp_port()
    sets = [*stack_sets(private_lcm_url(), port), *QUICK, *extra]
    args = [sys.executable, "-m", "ecs_runtime.calibration.procedure", kind, "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    return subprocess.run(args, capture_output=True, text=True, timeout=400)


def test_ft_calibration_on_the_twin(tmp_path):
    proc = calibrate("ft", tmp_path / "ft.toml", ["calibrate.ft_poses_deg=[[0,0,0],[35,0,0],[-35,0,0],[0,35,0],"
                                                  "[0,-35,0],[25,25,0],[-25,-25,0],[0,0,60],[30,0,60]]"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    cfg = load_config(EcsConfig)
    ft = load_ft(tmp_path / "ft.toml")
    assert ft.tool_mass_kg == pytest.approx(0.2, rel=0.02)
    np.testing.assert_allclose(ft.force_bias_n, cfg.sim.ft.force_bias_n, atol=0.05)


def test_camera_calibration_on_the_twin(tmp_path):
    proc = calibrate("camera", tmp_path / "cam.toml")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    cfg = load_config(EcsConfig)
    T = load_camera(tmp_path / "cam.toml")
    truth = look_at(cfg.sim.camera.position_m, cfg.sim.camera.look_at_m)
    assert np.linalg.norm(T[:3, 3] - truth[:3, 3]) < 0.002


def test_no_sphere_means_no_file_and_the_old_one_is_kept(tmp_path):
    out = tmp_path / "cam.toml"
    out.write_text("previous calibration\n")
    # The spatula is mounted instead of the sphere: every pose is rejected.
    twelve = "[" + ",".join(["[0.45,0.0,0.3]"] * 12) + "]"
    proc = calibrate("camera", out, ["sim.tool=spatula", f"calibrate.camera_positions_m={twelve}"])
    assert proc.returncode == 1
    assert "no calibration written" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert out.read_text() == "previous calibration\n"
