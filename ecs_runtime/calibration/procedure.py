"""ecs-calibrate: the install-time procedures, driving the arm through firmware_bridge over LCM.

    ecs-calibrate ft      [--config FILE] [--set k=v] [--out FILE]   F/T bias, tool mass, centre of mass
    ecs-calibrate camera  [--config FILE] [--set k=v] [--out FILE]   camera pose in the base frame

On the twin the processes are brought up as needed (for `camera`, ecs-sim with the calibration sphere on the
flange); on hardware they must be running and the sphere (or the tool, for `ft`) mounted. A calibration that fails
a check writes nothing, and an existing file is kept.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ecs_runtime import se3
from ecs_runtime.arm_client import ArmClient, ArmClientError, rotation_about_base, tare_records
from ecs_runtime.bus import BusError
from ecs_runtime.clock import ClockStalled
from ecs_runtime.calibration.camera import solve_camera
from ecs_runtime.calibration.files import write_camera, write_ft
from ecs_runtime.calibration.ft import CalibrationError, check_samples, solve_ft
from ecs_runtime.calibration.sphere import find_sphere
from ecs_runtime.config import EcsConfig, add_config_args, config_from_args, default_config_path
from ecs_runtime.launcher import Cell, CellError
from ecs_runtime.spatula import load_spatula

FROZEN_STD = 1e-9  # a live sensor never repeats one value exactly for hundreds of samples


def collect_ft(client: ArmClient, config: EcsConfig, log=print):
    cal = config.calibrate
    start = client.pose()
    center = start.copy()
    center[:3, 3] = cal.ft_center_m
    rotations, means = [], []
    for i, rv in enumerate(cal.ft_poses_deg):
        client.move_to(rotation_about_base(center, rv), cal.settle_s)
        t0 = client.clock.now_s()
        client.spin(cal.ft_samples_per_pose / config.bridge.control_rate_hz * 1.2 + 0.05)
        samples, _ = client.raw_wrenches_since(t0)
        check_samples(samples, i, FROZEN_STD)
        if len(samples) < cal.ft_samples_per_pose:
            raise CalibrationError(f"pose {i}: {len(samples)} wrench samples, need {cal.ft_samples_per_pose}")
        rotations.append(client.pose()[:3, :3])
        means.append(samples[-cal.ft_samples_per_pose:].mean(axis=0))
        log(f"  pose {i + 1}/{len(cal.ft_poses_deg)}: rotation {rv} deg, |F| = {np.linalg.norm(means[-1][:3]):.3f} N")
    return np.array(rotations), np.array(means)


def collect_camera(client: ArmClient, config: EcsConfig, log=print):
    cal = config.calibrate
    start = client.pose()
    centers, poses, rejected = [], [], []
    for i, pos in enumerate(cal.camera_positions_m):
        T = start.copy()
        T[:3, 3] = pos
        T = rotation_about_base(T, cal.camera_rotations_deg[i % len(cal.camera_rotations_deg)])
        client.move_to(T, cal.settle_s)
        found = []
        for _ in range(cal.camera_clouds_per_pose):
            cloud = client.cloud_after(client.clock.now_s())
            try:
                found.append(find_sphere(cloud, cal.sphere_radius_m).center)
            except CalibrationError as exc:
                reason = str(exc)
        if not found:
            rejected.append(f"pose {i}: {reason}")
            log(f"  pose {i + 1}/{len(cal.camera_positions_m)}: rejected ({reason})")
            continue
        centers.append(np.mean(found, axis=0))
        poses.append(client.pose())
        log(f"  pose {i + 1}/{len(cal.camera_positions_m)}: sphere at {np.round(centers[-1], 4)} m (camera frame)")
    return np.array(centers), np.array(poses), rejected


def run(kind: str, config: EcsConfig, config_path: Path, overrides: list[str], out: Path, log=print,
        attach: bool = False) -> Path:
    extra = ["sim.tool=sphere"] if kind == "camera" and config.target == "twin" else []
    g = config.bridge.guard
    with Cell(config, config_path, overrides, need=("sim", "bridge"), extra_overrides=extra,
              process="ecs-calibrate", attach=attach) as cell:
        client = ArmClient(cell.bus, g.max_step_translation_m, g.max_step_rotation_rad, clock=cell.clock,
                           check=cell.check, key=cell.auth_key, raw_wrenches=kind == "ft",
                           tare_records=tare_records(config.bridge))
        client.arm()
        try:
            if kind == "ft":
                rotations, means = collect_ft(client, config, log)
                sol = solve_ft(rotations, means, config.calibrate.ft_max_condition)
                write_ft(out, sol, made_with=f"ecs-calibrate ft on the {config.target}, {sol.poses} poses",
                         tool=load_spatula(config.cell.tool).name)
                log(f"mass {sol.calibration.tool_mass_kg:.4f} kg, COM {np.round(sol.calibration.tool_com_m, 4)} m, "
                    f"bias {np.round(sol.calibration.force_bias_n, 3)} N; residual "
                    f"{sol.residual_force_rms_n:.4f} N / {sol.residual_torque_rms_nm:.5f} N*m rms")
            else:
                centers, poses, rejected = collect_camera(client, config, log)
                sol = solve_camera(centers, poses, max_condition=config.calibrate.camera_max_condition,
                                   max_residual_m=config.calibrate.camera_max_residual_m)
                write_camera(out, sol, f"ecs-calibrate camera on the {config.target}, {sol.poses} poses",
                             len(rejected))
                p, q = se3.pose_to_pq(sol.T_base_camera)
                log(f"camera at {np.round(p, 4)} m, quaternion {np.round(q, 5)}; residual "
                    f"{sol.residual_rms_m * 1e3:.2f} mm rms; {len(rejected)} poses rejected")
        finally:
            client.disarm()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ecs-calibrate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("kind", choices=["ft", "camera"])
    add_config_args(parser)
    parser.add_argument("--out", type=Path, default=None, help="calibration file to write (default: the config's)")
    parser.add_argument("--attach", action="store_true",
                        help="use the ecs-sim / firmware_bridge already running on the bus (same config, checked)")
    args = parser.parse_args(argv)
    config = config_from_args(args, EcsConfig, "ecs-calibrate")
    config_path = args.config or default_config_path()
    rel = config.calibration.ft_file if args.kind == "ft" else config.calibration.camera_file
    out = args.out or Path(rel)
    try:
        print(f"ecs-calibrate {args.kind}: writing {out}")
        run(args.kind, config, config_path, args.overrides, out, attach=args.attach)
    except (CalibrationError, ArmClientError, CellError, BusError, ClockStalled) as exc:
        print(f"ecs-calibrate {args.kind}: {exc}; no calibration written", file=sys.stderr)
        return 1
    print(f"ecs-calibrate {args.kind}: wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
