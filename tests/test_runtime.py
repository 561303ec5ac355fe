"""ecs-runtime end to end on the twin (ecs-sim, firmware_bridge, ecs-ft as real processes, LCM on a private port on
loopback): a short goal to the end, and every way a run must stop — with one line, a non-zero exit, and a complete
log up to the stop."""
import json
import subprocess
import sys

import lcm
import numpy as np
import pytest

pytest.importorskip("mujoco")

from bridge_harness import free_udp_port, private_lcm_url, stack_sets  # noqa: E402
from conftest import REPO  # noqa: E402
from ecs_runtime import channels, ecs_lcm  # noqa: E402

FAULT = ecs_lcm.fault_t


def short_goal(tmp_path, lines=3, **extra):
    data = {"name": "short", "frame": "world", "epsilon_m": 0.008,
            "lines": [[[0.55 + 0.01 * i, -0.04, 0.0], [0.55 + 0.01 * i, 0.04, 0.0]] for i in range(lines)], **extra}
    path = tmp_path / "short.json"
    path.write_text(json.dumps(data))
    return path


def run_runtime(tmp_path, goal, *sets, timeout=240, flags=()):
    port = free_udp_port()
    args = [sys.executable, "-m", "ecs_runtime.runtime", "--goal", str(goal), *flags]
    for s in (*stack_sets(private_lcm_url(), port), f'runtime.out_dir="{tmp_path / "runs"}"', "sim.realtime_factor=0", *sets):
        args += ["--set", s]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=timeout, cwd=tmp_path)
    runs = sorted((tmp_path / "runs").glob("*")) if (tmp_path / "runs").exists() else []
    return proc, (runs[-1] if runs else None)


def events(log_path):
    out = []
    for ev in lcm.EventLog(str(log_path), "r"):
        out.append((ev.channel, channels.decode(ev.channel, ev.data)))  # every event decodes with the ecs types
    return out


def assert_stopped(proc, run, reason, code, text):
    assert proc.returncode == 1, proc.stdout + proc.stderr
    lines = [l for l in proc.stderr.splitlines() if l.startswith("ecs-runtime:")]
    assert len(lines) == 1 and text in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    summary = json.loads((run / "summary.json").read_text())
    assert summary["exit_reason"] == reason and summary["faults"][0]["message"]
    log = events(run / "run.lcmlog")
    ours = [m for c, m in log if c == channels.FAULT and m.source == "ecs-runtime"]
    assert [m.code for m in ours] == [code]
    statuses = [m for c, m in log if c == channels.PLANNER_STATUS]
    assert statuses and statuses[-1].safety_state == ecs_lcm.planner_status_t.SAFETY_FAULT
    # Complete up to the stop: every planned action's status is in the log, and the streams ran to the end.
    assert len(statuses) == summary["steps"] + 1
    assert {channels.ROBOT_STATE, channels.WRENCH_FILTERED, channels.CAMERA_CLOUD} <= {c for c, _ in log}
    return summary, log


def test_a_short_goal_runs_to_the_end(tmp_path):
    proc, run = run_runtime(tmp_path, short_goal(tmp_path), "runtime.model.kind=rigid")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "IoU" in proc.stdout and "summary.json" in proc.stdout and "swept.png" in proc.stdout
    summary = json.loads((run / "summary.json").read_text())
    assert summary["goal_reached"] and summary["model"] == "rigid" and 0.0 < summary["iou"] <= 1.0
    assert (run / "swept.png").stat().st_size > 10000
    log = events(run / "run.lcmlog")
    targets = [m for c, m in log if c == channels.EE_TARGET]
    statuses = [m for c, m in log if c == channels.PLANNER_STATUS]
    assert len(statuses) == summary["steps"] + 1 and summary["steps"] >= 2
    assert [m.seq for m in targets] == sorted(m.seq for m in targets)  # sequence numbers only go up
    measured = [m for c, m in log if c == channels.CONTACT_MEASURED]
    assert len(measured) == summary["steps"] + 1 and measured[0].producer == "labeler"
    # The stack's own logs and what the planner saw stay with the run.
    assert all((run / f"{name}.log").is_file() for name in ("ecs-sim", "firmware_bridge", "ecs-ft"))
    assert "firmware_bridge: running" in (run / "firmware_bridge.log").read_text()
    with np.load(run / "planner_inputs.npz") as inputs:
        assert len(inputs["action"]) == summary["steps"]
    assert summary["actions_per_s"] > 0 and "plan" in summary["action_phases_ms_median"]
    # Each action's cloud was asked for once the arm had settled: one request per cloud the runtime used.
    requests = [m for c, m in log if c == channels.CAMERA_REQUEST]
    assert len(requests) == summary["steps"] + 1


def test_malformed_goal_exits_2_and_nothing_moves(tmp_path):
    bad = short_goal(tmp_path, lines=1)
    data = json.loads(bad.read_text())
    data["lines"].append([[0.6, 0.0, 0.0], [0.6, 0.0, 0.0]])
    bad.write_text(json.dumps(data))
    proc, run = run_runtime(tmp_path, bad, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "line 1: length 0.0 mm" in proc.stderr
    assert run is None  # refused before a run folder, a process or a message existed


def test_a_scrape_run_scores_the_paste_and_pictures_its_footprint(tmp_path):
    """The first actions of scrape_obstacles: the twin's scene figures reach the summary, the masks footprint.png."""
    proc, run = run_runtime(tmp_path, REPO / "goals" / "scrape_obstacles.json", "runtime.max_steps=12")
    assert "Traceback" not in proc.stderr, proc.stderr
    summary = json.loads((run / "summary.json").read_text())
    scrape = summary["scrape"]
    assert summary["scene"] == "target_obstacles" and summary["steps"] == 12
    assert 0.0 < scrape["mass_removed_pct"] <= 100.0 and 0.0 < scrape["footprint_removed_pct"] <= 100.0
    assert scrape["obstacle_peak_force_n"] >= 0.0
    assert scrape["obstacle_touched"] == (scrape["obstacle_peak_force_n"] > 0)
    assert (run / "footprint.png").stat().st_size > 0


def test_a_goal_the_edge_cannot_make_exits_2_and_nothing_moves(tmp_path):
    bad = short_goal(tmp_path, lines=1)
    data = json.loads(bad.read_text())
    data["lines"].append([[0.6, -0.06, 0.0], [0.6, 0.06, 0.0]])  # 12 cm on the 8 cm edge of train_a
    bad.write_text(json.dumps(data))
    proc, run = run_runtime(tmp_path, bad, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "line 1: 12.0 cm long, more than the tool's 8.0 cm edge" in proc.stderr
    assert run is None


def test_stale_cloud_stops_the_run(tmp_path):
    proc, run = run_runtime(tmp_path, short_goal(tmp_path), "sim.camera.rate_hz=0.5",
                            "sim.camera.answers_requests=false", "runtime.max_cloud_age_s=0.5")
    assert_stopped(proc, run, "stale input", FAULT.FAULT_STALE_INPUT, "no camera cloud since the arm settled")


def test_stale_wrench_stops_the_run(tmp_path):
    proc, run = run_runtime(tmp_path, short_goal(tmp_path), "runtime.max_wrench_age_s=0.0005")
    assert_stopped(proc, run, "stale input", FAULT.FAULT_STALE_INPUT, "filtered wrench")


def test_stale_robot_state_stops_the_run(tmp_path):
    proc, run = run_runtime(tmp_path, short_goal(tmp_path), "runtime.max_state_age_s=0.0001")
    assert_stopped(proc, run, "stale input", FAULT.FAULT_STALE_INPUT, "robot state is")


def test_no_contact_for_n_steps_stops_the_run(tmp_path):
    # The approach stops 2 cm above the table: the scanner + labeler see no contact, and N = 1 allows none.
    proc, run = run_runtime(tmp_path, short_goal(tmp_path), "runtime.model.kind=rigid",
                            "runtime.approach_depth_m=-0.02", "runtime.max_steps_without_contact=1")
    summary, log = assert_stopped(proc, run, "contact lost", FAULT.FAULT_CONTACT_LOST, "no measured contact for 1")
    assert summary["steps"] == 0 and not summary["measurements"][0]["in_contact"]
    assert not any(c == channels.PLANNER_STATUS and m.safety_state == ecs_lcm.planner_status_t.SAFETY_OK
                   for c, m in log)  # no action was planned or sent


def test_bridge_fault_stops_the_run(tmp_path):
    # A force limit below the approach's press: the bridge latches a force fault.
    proc, run = run_runtime(tmp_path, short_goal(tmp_path), "bridge.guard.max_force_n=0.8")
    summary, log = assert_stopped(proc, run, "bridge fault", FAULT.FAULT_FORCE_LIMIT, "firmware_bridge fault")
    assert any(c == channels.FAULT and m.source == "firmware_bridge" and m.code == FAULT.FAULT_FORCE_LIMIT
               for c, m in log)


def test_nan_from_the_model_stops_the_run(tmp_path):
    torch = pytest.importorskip("torch")
    from ecs_runtime.config import load_config
    from ecs_runtime.model.metadata import read_metadata
    from ecs_train.config import TrainConfig, variant_path
    from ecs_train.export import export_model
    from ecs_train.network import ContactDynamics
    shipped = read_metadata(REPO / "ecs_runtime/models/full/metadata.json")
    net = ContactDynamics(load_config(TrainConfig, variant_path("full")).network)
    with torch.no_grad():
        for p in net.wrench_head.parameters():
            p.fill_(float("nan"))
        for p in net.line_head.parameters():
            p.fill_(float("nan"))
    export_model(net, tmp_path / "nan_model", variant="nan", num_points=shipped.num_points, trained_horizon=3,
                 horizons=(3,), normalization=shipped.normalization, cloud=shipped.cloud, manifest_sha256="0")
    proc, run = run_runtime(tmp_path, short_goal(tmp_path), f'runtime.model.onnx_dir="{tmp_path / "nan_model"}"')
    assert_stopped(proc, run, "model not finite", FAULT.FAULT_MODEL_NOT_FINITE, "non-finite")


def test_hardware_config_refuses_to_start_without_calibration(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ecs_runtime.runtime", "--goal", str(REPO / "goals/straight.json"),
                           "--config", str(REPO / "ecs_runtime/configs/hardware.toml"),
                           "--set", f'runtime.out_dir="{tmp_path / "runs"}"'],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 2 and "run `ecs-calibrate" in proc.stderr and proc.stderr.count("\n") == 1
    assert not (tmp_path / "runs").exists()


def test_a_tool_the_ft_calibration_was_not_made_with_is_refused(tmp_path):
    """The twin's F/T calibration is train_a's: held with another tool, every wrench would carry the difference in
    mass and centre of mass, so the run is refused in one line before anything starts."""
    proc = subprocess.run([sys.executable, "-m", "ecs_runtime.runtime", "--goal", str(REPO / "goals/straight.json"),
                           "--set", 'cell.tool="train_c"', "--set", f'runtime.out_dir="{tmp_path / "runs"}"'],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "made with the tool 'train_a', the cell holds 'train_c'" in proc.stderr
    assert not (tmp_path / "runs").exists()


def test_on_hardware_the_runtime_reads_nothing_of_the_twin(tmp_path):
    """hardware.toml has no [sim]: a seeded run with calibration in place gets as far as asking for the hardware's
    processes (none on this bus) and says so, without touching a twin key on the way."""
    calib = REPO / "ecs_runtime" / "configs" / "calib"
    proc = subprocess.run([sys.executable, "-m", "ecs_runtime.runtime", "--goal", str(REPO / "goals/scrape_target.json"),
                           "--config", str(REPO / "ecs_runtime/configs/hardware.toml"), "--seed", "3",
                           "--set", "lcm.url=memq://", "--set", f'runtime.out_dir="{tmp_path / "runs"}"',
                           "--set", f'calibration.ft_file="{calib / "twin_ft.toml"}"',
                           "--set", f'calibration.camera_file="{calib / "twin_camera.toml"}"'],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode != 0 and "not running: firmware_bridge, ecs-ft" in proc.stderr, proc.stderr
