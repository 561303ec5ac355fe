#!/usr/bin/env python3
"""Prints every acceptance figure of the F/T filter and the calibrations next to its target.

    .venv/bin/python tools/bench/calibration_acceptance.py

Runs `ecs-calibrate ft` and `ecs-calibrate camera` on the twin (through the bridge and LCM, to temporary files),
compares them with the twin's ground truth, checks the camera solver against the closed form on the same poses,
measures the filter on known signals, and shows that bad input writes nothing.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools" / "bench"))

from ecs_runtime import se3  # noqa: E402
from ecs_runtime.arm_client import ArmClient, tare_records  # noqa: E402
from ecs_runtime.calibration import procedure  # noqa: E402
from ecs_runtime.calibration.camera import solve_camera, solve_linear  # noqa: E402
from ecs_runtime.calibration.files import load_camera, load_ft, write_ft  # noqa: E402
from ecs_runtime.calibration.ft import CalibrationError, check_samples, solve_ft  # noqa: E402
from report import Report  # noqa: E402
from ecs_runtime.config import EcsConfig, default_config_path, load_config  # noqa: E402
from ecs_runtime.ft_node import make_pipeline  # noqa: E402
from ecs_runtime.launcher import Cell  # noqa: E402
from ecs_twin.camera import look_at  # noqa: E402
from ecs_twin.twin import Twin  # noqa: E402

_report = Report()
row = _report.row


def filter_figures(config):
    rng = np.random.default_rng(0)
    noise = np.array([config.sim.ft.force_noise_n] * 3 + [config.sim.ft.torque_noise_nm] * 3)
    wf = make_pipeline(config.ft_node, None, config.cell.sensor_in_ee_m()).filter
    out = np.array([wf.update(z) for z in rng.normal(size=(6000, 6)) * noise])[1000:]
    ratio = float(np.min(noise / np.std(out, axis=0)))
    wf = make_pipeline(config.ft_node, None, config.cell.sensor_in_ee_m()).filter
    step = np.zeros((300, 6))
    step[100:, 2] = 5.0
    resp = np.array([wf.update(z) for z in step])[:, 2]
    lag_ms = float(np.argmax(resp > 0.63 * 5.0) - 100) * 1e3 / config.sim.ft.rdt_rate_hz
    spikes = np.tile([0.0, 0.0, 2.0, 0.0, 0.0, 0.0], (300, 1))
    spikes[150, 2] = 40.0
    wf = make_pipeline(config.ft_node, None, config.cell.sensor_in_ee_m()).filter
    spike_err = float(np.max(np.abs(np.array([wf.update(z) for z in spikes])[:, 2] - 2.0)))
    return ratio, lag_ms, spike_err


def main() -> int:
    config = load_config(EcsConfig)
    config_path = default_config_path()
    print("F/T filter (known signals, 1 kHz)")
    ratio, lag_ms, spike_err = filter_figures(config)
    row("noise std reduction (worst axis)", f"{ratio:.2f}x", ">= 3x", ratio >= 3)
    row("step response, time to 63 %", f"{lag_ms:.0f} ms", "<= 20 ms", lag_ms <= 20)
    row("40 N one-sample spike: worst output error", f"{spike_err:.3f} N", "rejected (< 0.1)", spike_err < 0.1)

    truth_twin = Twin(config)
    T_tool = se3.make_pose(truth_twin.data.xmat[truth_twin.tool_body].reshape(3, 3),
                           truth_twin.data.xpos[truth_twin.tool_body])
    com_truth = se3.transform_points(se3.inverse(T_tool), truth_twin.data.subtree_com[truth_twin.tool_body][None])[0]
    mass_truth = truth_twin.tool_mass_kg
    bias_truth = np.array(config.sim.ft.force_bias_n)

    with tempfile.TemporaryDirectory() as tmp:
        print("ecs-calibrate ft on the twin (through firmware_bridge and LCM)")
        ft_file = Path(tmp) / "ft.toml"
        procedure.run("ft", config, config_path, [], ft_file, log=lambda *_: None)
        ft = load_ft(ft_file)
        mass_err = abs(ft.tool_mass_kg - mass_truth) / mass_truth
        row("tool mass error", f"{mass_err * 100:.2f} %", "<= 2 %", mass_err <= 0.02)
        com_err = float(np.linalg.norm(ft.tool_com_m - com_truth))
        row("centre of mass error", f"{com_err * 1e3:.2f} mm", "<= 3 mm", com_err <= 0.003)
        bias_err = float(np.max(np.abs(ft.force_bias_n - bias_truth)))
        row("force bias error (worst axis)", f"{bias_err:.4f} N", "<= 0.05 N", bias_err <= 0.05)

        print("ecs-calibrate camera on the twin (sphere on the flange, through firmware_bridge and LCM)")
        g = config.bridge.guard
        with Cell(config, config_path, [], need=("sim", "bridge"), extra_overrides=["sim.tool=sphere"],
                  process="calibration_acceptance") as cell:
            client = ArmClient(cell.bus, g.max_step_translation_m, g.max_step_rotation_rad, clock=cell.clock,
                               check=cell.check, key=cell.auth_key, tare_records=tare_records(config.bridge))
            client.arm()
            centers, poses, rejected = procedure.collect_camera(client, config, log=lambda *_: None)
            client.disarm()
        sol = solve_camera(centers, poses)
        truth = look_at(config.sim.camera.position_m, config.sim.camera.look_at_m)
        pos_err = float(np.linalg.norm(sol.T_base_camera[:3, 3] - truth[:3, 3]))
        rot_err = float(np.degrees(se3.rotation_angle(sol.T_base_camera[:3, :3].T @ truth[:3, :3])))
        row("usable poses / rejected", f"{len(centers)} / {len(rejected)}", ">= 12", len(centers) >= 12)
        row("camera position error", f"{pos_err * 1e3:.2f} mm", "<= 2 mm", pos_err <= 0.002)
        row("camera rotation error", f"{rot_err:.3f} deg", "<= 0.3 deg", rot_err <= 0.3)
        row("residual rms", f"{sol.residual_rms_m * 1e3:.2f} mm", "-", None)
        T_lin, s_lin = solve_linear(centers, poses)
        peer = float(np.linalg.norm(T_lin[:3, 3] - sol.T_base_camera[:3, 3]))
        row("nonlinear vs closed form (camera position)", f"{peer * 1e3:.3f} mm", "<= 1 mm", peer <= 0.001)
        row("nonlinear vs closed form (sphere offset)", f"{np.linalg.norm(s_lin - sol.sphere_in_ee_m) * 1e3:.3f} mm",
            "<= 1 mm", np.linalg.norm(s_lin - sol.sphere_in_ee_m) <= 0.001)

        print("Bad input: a clear error and no file written (an existing one is kept)")
        keep = Path(tmp) / "keep.toml"
        keep.write_text(ft_file.read_text())
        before = keep.read_text()
        cases = {
            "degenerate F/T poses (one orientation)":
                lambda: solve_ft(np.stack([np.eye(3)] * 10), np.tile([0, 0, -2.0, 0, 0, 0], (10, 1))),
            "camera poses about one axis only":
                lambda: solve_camera(centers, np.stack([se3.make_pose(se3.rotvec_to_matrix([0, 0, 0.1 * i]),
                                                                      poses[i, :3, 3]) for i in range(len(poses))])),
            "NaN wrench samples": lambda: check_samples(np.full((50, 6), np.nan), 0, 1e-9),
            "frozen wrench samples": lambda: check_samples(np.ones((50, 6)), 0, 1e-9),
        }
        for name, fn in cases.items():
            try:
                write_ft(keep, fn(), "should not happen", "train_a")
                row(name, "no error", "clear error", False)
            except CalibrationError as exc:
                row(name, str(exc)[:20] + "...", "clear error", keep.read_text() == before)
        try:
            load_camera(Path(tmp) / "missing.toml")
        except Exception as exc:  # noqa: BLE001 - shown, not handled
            row("missing camera file names the command", "yes" if "ecs-calibrate camera" in str(exc) else "no",
                "yes", "ecs-calibrate camera" in str(exc))
    return _report.summary()


if __name__ == "__main__":
    sys.exit(main())
