"""Labeler, collection logs, data set builder and augmentation."""
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import lcm
import numpy as np
import pytest

from bridge_harness import lcm_tool
from conftest import REPO
from ecs_runtime import channels, se3
from ecs_runtime.config import EcsConfig, load_config
from ecs_train import builder
from ecs_train.augment import hidden_by_ellipsoids, occlude
from ecs_runtime.perception.cloud import EmptyCloudError, prepare_cloud
from ecs_runtime.perception.labeler import endpoint_error, label_scan

rng = np.random.default_rng(0)
LABELER = load_config(EcsConfig).dataset.labeler


def blade_scan(x0=0.5, width=0.08, tilt_deg=0.0, lift_m=0.0):
    """Top surface of a blade tip resting on the table, rising at 30 deg behind its edge, plus a table."""
    u, v = np.meshgrid(np.linspace(-width / 2, width / 2, 160), np.linspace(0, 0.02, 40))
    x = x0 - v * np.cos(np.radians(30))
    z = 0.0017 + lift_m + v * np.sin(np.radians(30)) + np.tan(np.radians(tilt_deg)) * (u + width / 2)
    blade = np.column_stack([x.ravel(), u.ravel(), z.ravel()])
    tx, ty = np.meshgrid(np.linspace(0.3, 0.7, 100), np.linspace(-0.2, 0.2, 100))
    table = np.column_stack([tx.ravel(), ty.ravel(), np.zeros(tx.size)])
    return np.concatenate([blade, table, rng.uniform([0.3, -0.2, 0.001], [0.7, 0.2, 0.003], (5, 3))])


def test_labeler_finds_the_edge_line_on_the_table():
    label = label_scan(blade_scan(), np.array([0.45, 0.0, 0.2]), 3.0, LABELER, 0.0)
    assert label.in_contact
    truth = np.array([[0.5, -0.04, 0.0], [0.5, 0.04, 0.0]])
    assert endpoint_error(label.line_world_m, truth) < 1e-3
    assert np.all(label.line_world_m[:, 2] == 0.0)


def test_labeler_binary_needs_both_the_scan_and_the_force():
    ee = np.array([0.45, 0.0, 0.2])
    assert not label_scan(blade_scan(), ee, 0.02, LABELER, 0.0).in_contact  # touching the scan, no force
    assert not label_scan(blade_scan(lift_m=0.01), ee, 3.0, LABELER, 0.0).in_contact  # force from elsewhere, no scan
    far = label_scan(blade_scan(x0=0.5), np.array([0.0, 0.0, 0.2]), 3.0, LABELER, 0.0)
    assert not far.in_contact  # outside the region around the EE


def test_labeler_tilted_blade_gives_a_shorter_line():
    flat = label_scan(blade_scan(), np.array([0.45, 0, 0.2]), 3.0, LABELER, 0.0)
    tilted = label_scan(blade_scan(tilt_deg=4.0), np.array([0.45, 0, 0.2]), 3.0, LABELER, 0.0)
    assert length(tilted) < 0.5 * length(flat)


def length(label):
    return float(np.linalg.norm(label.line_world_m[1] - label.line_world_m[0]))


def test_labeler_measures_heights_from_the_table_it_is_given():
    """cell.table_height_m, not a default: the same blade on a table 5 cm higher gives the same line, 5 cm up."""
    ee = np.array([0.45, 0.0, 0.25])
    raised = blade_scan() + [0.0, 0.0, 0.05]
    on_it = label_scan(raised, ee, 3.0, LABELER, 0.05)
    level = label_scan(blade_scan(), ee - [0.0, 0.0, 0.05], 3.0, LABELER, 0.0)
    assert on_it.in_contact and np.all(on_it.line_world_m[:, 2] == 0.05)
    np.testing.assert_allclose(on_it.line_world_m[:, :2], level.line_world_m[:, :2])
    assert not label_scan(raised, ee, 3.0, LABELER, 0.0).in_contact  # 5 cm above a table at 0: no contact


def test_the_contact_edge_is_as_thick_as_the_configs_edge_band():
    ee, tilted = np.array([0.45, 0, 0.2]), blade_scan(tilt_deg=4.0)
    thin = label_scan(tilted, ee, 3.0, LABELER, 0.0)
    thick = label_scan(tilted, ee, 3.0, dataclasses.replace(LABELER, edge_band_m=3 * LABELER.edge_band_m), 0.0)
    assert length(thick) > 2 * length(thin)


def test_endpoint_error_matches_endpoints_either_way():
    a = np.array([[0, 0, 0], [1, 0, 0]], float)
    assert endpoint_error(a, a[::-1]) == 0.0
    assert endpoint_error(a, a + [0, 0.002, 0]) == pytest.approx(0.002)


def test_prepare_cloud_gives_p_points_in_the_ee_frame():
    cfg = load_config(EcsConfig).dataset.cloud
    T_bc = se3.make_pose(se3.rotvec_to_matrix([2.0, 0, 0]), [1.0, 0.0, 0.5])
    T_be = se3.make_pose(np.eye(3), [0.5, 0.0, 0.2])
    world = rng.uniform([0.2, -0.3, 0.0], [0.8, 0.3, 0.3], (20000, 3))
    cam = se3.transform_points(se3.inverse(T_bc), world)
    out = prepare_cloud(cam, T_bc, T_be, cfg)
    assert out.shape == (cfg.num_points, 3) and out.dtype == np.float32
    assert np.all(out >= np.array(cfg.box_min_m) - 1e-6) and np.all(out <= np.array(cfg.box_max_m) + 1e-6)
    in_box = np.all((world - T_be[:3, 3] >= cfg.box_min_m) & (world - T_be[:3, 3] <= cfg.box_max_m), axis=1)
    few = prepare_cloud(cam[in_box][:10], T_bc, T_be, cfg)
    assert few.shape == (cfg.num_points, 3) and len(np.unique(few, axis=0)) == 10
    with pytest.raises(EmptyCloudError):
        prepare_cloud(cam + 100.0, T_bc, T_be, cfg)


def test_an_ellipsoid_hides_what_lies_behind_it_from_the_camera_and_its_own_far_side():
    camera, sphere, r = np.zeros(3), np.array([[0.0, 0.0, 0.5]]), np.array([[0.01, 0.01, 0.01]])
    points = np.array([[0.0, 0.0, 0.6],     # straight behind it
                       [0.05, 0.0, 0.6],    # behind it, beside the shadow
                       [0.0, 0.0, 0.45],    # in front of it
                       [0.0, 0.0, 0.49],    # its near pole, facing the camera
                       [0.0, 0.0, 0.51],    # its far pole
                       [0.0, 0.0, 0.5],     # inside it
                       [0.03, 0.0, 1.0]])   # its ray passes 15 mm beside the centre
    np.testing.assert_array_equal(hidden_by_ellipsoids(points, camera, sphere, r),
                                  [True, False, False, False, True, True, False])
    wide = np.array([[0.04, 0.01, 0.01]])  # 4 cm across x: now that ray passes through it
    assert hidden_by_ellipsoids(points[-1:], camera, sphere, wide)[0]
    assert not hidden_by_ellipsoids(points, sphere[0], sphere, r).any()  # a camera inside it: nothing hidden


def test_occlusion_hides_what_is_behind_an_ellipsoid():
    x, y = np.meshgrid(np.linspace(-0.1, 0.1, 60), np.linspace(-0.1, 0.1, 60))
    wall = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 1.0)])
    out = occlude(wall, np.zeros(3), np.random.default_rng(3), num_ellipsoids=3, radius_range_m=(0.03, 0.05))
    wall_left = np.sum(np.isclose(out[:, 2], 1.0))
    assert wall_left < len(wall)  # part of the wall is hidden
    assert len(out) > wall_left  # the ellipsoids' visible faces are in


def test_split_is_deterministic_by_trajectory():
    names = [f"traj_{k}" for k in range(400)]
    splits = [builder.split_of(n, (0.8, 0.1, 0.1)) for n in names]
    assert splits == [builder.split_of(n, (0.8, 0.1, 0.1)) for n in names]
    assert 0.7 < splits.count("train") / 400 < 0.9


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    pytest.importorskip("mujoco")
    out = tmp_path_factory.mktemp("raw")
    args = [sys.executable, str(REPO / "tools" / "collect.py"), "--set", f"collect.out_dir={out}",
            "--set", "collect.spatulas=[\"train_a\"]", "--set", "collect.trajectories_per_spatula=2",
            "--set", "collect.heldout_trajectories=0", "--set", "collect.family_trajectories_per_spatula=0",
            "--set", "collect.actions_per_trajectory=8",
            "--set", "collect.workers=1"]
    first = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stdout + first.stderr
    second = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert "0 trajectories to do" in second.stdout  # resumable: nothing is redone
    return out


def test_collected_logs_decode_and_have_sidecars(collected):
    logs = sorted(collected.glob("train_a/traj_*.lcmlog"))
    assert len(logs) == 2
    seen = set()
    for event in lcm.EventLog(str(logs[0]), "r"):
        channels.decode(event.channel, event.data)
        seen.add(event.channel)
    assert seen == builder.STEP_CHANNELS
    side = json.loads(logs[0].with_suffix(".json").read_text())
    assert side["spatula"] == "train_a" and side["status"] == "complete" and side["actions"] == 8
    proc = subprocess.run([lcm_tool("lcm-logplayer"), "--lcm-url=memq://", str(logs[0])], capture_output=True,
                          timeout=60)
    assert proc.returncode == 0


def test_builder_turns_a_log_into_steps(collected):
    cfg = load_config(EcsConfig)
    from ecs_runtime.calibration.files import load_camera
    T_bc = load_camera(Path(cfg.calibration.camera_file))
    log = sorted(collected.glob("train_a/traj_*.lcmlog"))[0]
    arrays = builder.process_trajectory(builder.read_trajectory(log), T_bc, cfg.dataset, cfg.cell.table_height_m)
    n = int(arrays["num_steps"])
    assert n == 8
    assert arrays["cloud"].shape == (n, cfg.dataset.cloud.num_points, 3)
    assert arrays["wrench"].shape == (n, 4, 6) and arrays["line"].shape == (n, 2, 3)
    np.testing.assert_array_equal(arrays["offset"][0], 0)
    assert np.any(arrays["offset"][1:] != 0)  # the impedance controller does not execute commands exactly


def test_bad_logs_are_skipped_with_a_reason(collected, tmp_path):
    log = sorted(collected.glob("train_a/traj_*.lcmlog"))[0]
    data = log.read_bytes()
    truncated = tmp_path / "truncated.lcmlog"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(builder.TrajectoryError, match="truncated|incomplete"):
        builder.read_trajectory(truncated)
    foreign = tmp_path / "foreign.lcmlog"
    w = lcm.EventLog(str(foreign), "w", overwrite=True)
    for event in lcm.EventLog(str(log), "r"):
        w.write_event(event.timestamp, event.channel, event.data)
    w.write_event(0, "SOMEONE_ELSES", b"\x00" * 8)
    w.close()
    with pytest.raises(builder.TrajectoryError, match="foreign channel 'SOMEONE_ELSES'"):
        builder.read_trajectory(foreign)
    steps = builder.read_trajectory(log)
    for s in steps:
        s.scan = s.scan[:0]  # the scanner saw nothing: no contact ever
    cfg = load_config(EcsConfig)
    from ecs_runtime.calibration.files import load_camera
    T_bc = load_camera(Path(cfg.calibration.camera_file))
    with pytest.raises(builder.TrajectoryError, match="never touched"):
        builder.process_trajectory(steps, T_bc, cfg.dataset, cfg.cell.table_height_m)


def test_a_generated_tool_is_collected_from_its_file(tmp_path):
    """collect.py hands a generated tool to its worker as a file (ecs_train/family/), not a shipped name; the
    trajectory is that tool's (collection once looked the tool up by name for its second reset, and every trajectory
    of the family failed with "spatula 'family_00' not found")."""
    pytest.importorskip("mujoco")
    from ecs_train.tool_family import family_spatulas
    from ecs_twin.collection import collect_in_worker
    config = load_config(EcsConfig, None, ["collect.actions_per_trajectory=2"])
    tool = family_spatulas()[0]
    side = collect_in_worker(config, tool.stem, str(tool), 7, tmp_path / "traj_7.lcmlog")
    assert side["status"] == "complete" and side["spatula"] == tool.stem, side
    assert (tmp_path / "traj_7.lcmlog").stat().st_size > 0
