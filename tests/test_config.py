import dataclasses
import subprocess
import sys
from typing import Literal, Optional

import pytest

from conftest import REPO
from ecs_runtime.config import ConfigError, EcsConfig, build, default_config_path, load_config


def test_default_config_targets_the_twin_with_ttl0():
    cfg = load_config(EcsConfig)
    assert cfg.target == "twin"
    assert "ttl=0" in cfg.lcm.url


def test_configs_are_frozen():
    cfg = load_config(EcsConfig)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.lcm.url = "memq://"


def test_set_overrides_value():
    cfg = load_config(EcsConfig, None, ["lcm.url=memq://", "heartbeat.rate_hz=5"])
    assert cfg.lcm.url == "memq://"
    assert cfg.heartbeat.rate_hz == 5.0 and isinstance(cfg.heartbeat.rate_hz, float)


@pytest.mark.parametrize("override, message", [
    ("lcm.urll=memq://", "unknown key 'lcm.urll'"),
    ("bogus.key=1", "unknown key 'bogus'"),
    ("heartbeat.rate_hz=fast", "bad value for 'heartbeat.rate_hz'"),
    ("heartbeat.rate_hz=true", "bad value for 'heartbeat.rate_hz'"),
    ("heartbeat.rate_hz=-1", "heartbeat.rate_hz: must be > 0"),
    ("target=robot", "bad value for 'target'"),
    ("lcm.url=udpm://239.255.76.67:7667?ttl=1", "ttl=1"),
    ("lcm=3", "lcm: expected a section"),
    ("novalue", "expected key=value"),
    ("sim.realtime_factor=-0.5", "sim.realtime_factor: must be >= 0"),
    ("sim.clock_rate_hz=300", "sim.clock_rate_hz: must divide the 1 kHz control tick"),
    ("sim.liveness_timeout_s=0", "sim.liveness_timeout_s: must be > 0"),
    ("bridge.twin_link_timeout_s=0", "bridge.twin_link_timeout_s: must be > 0"),
    ("dataset.labeler.edge_band_m=0", "dataset.labeler.edge_band_m: must be > 0"),
    ("dataset.labeler.min_height_m=0.01", r"dataset.labeler: min_height_m \(0.01\) must be below max_height_m"),
    ("dataset.labeler.edge_bandd_m=0.01", "unknown key 'dataset.labeler.edge_bandd_m'"),
])
def test_bad_overrides_name_the_key(override, message):
    with pytest.raises(ConfigError, match=message.replace("?", r"\?")):
        load_config(EcsConfig, None, [override])


def test_unknown_and_missing_keys_in_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('target = "twin"\n[lcm]\nurl = "memq://"\nport = 1\n[heartbeat]\nrate_hz = 1.0\n')
    with pytest.raises(ConfigError, match="unknown key 'lcm.port'"):
        load_config(EcsConfig, bad)
    bad.write_text('target = "twin"\n[lcm]\nurl = "memq://"\n')
    with pytest.raises(ConfigError, match="missing key 'heartbeat'"):
        load_config(EcsConfig, bad)


def test_extends_takes_base_values(tmp_path):
    child = tmp_path / "child.toml"
    child.write_text(f'extends = "{default_config_path()}"\n[heartbeat]\nrate_hz = 4.0\n')
    cfg = load_config(EcsConfig, child)
    assert cfg.heartbeat.rate_hz == 4.0
    assert cfg.lcm == load_config(EcsConfig).lcm


def test_extends_loop_and_missing_file(tmp_path):
    a = tmp_path / "a.toml"
    a.write_text('extends = "a.toml"\n')
    with pytest.raises(ConfigError, match="loops"):
        load_config(EcsConfig, a)
    with pytest.raises(ConfigError, match="not found"):
        load_config(EcsConfig, tmp_path / "none.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("target = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(EcsConfig, broken)


@dataclasses.dataclass(frozen=True)
class Kinds:
    count: int
    flag: bool
    box_m: tuple[float, float, float]
    gains: tuple[float, ...]
    mode: Literal["a", "b"]
    name: Optional[str] = None


@pytest.mark.parametrize("key, value, ok", [
    ("count", 3, True), ("count", 3.5, False), ("count", True, False),
    ("flag", False, True), ("flag", 1, False),
    ("box_m", [1, 2, 3], True), ("box_m", [1, 2], False), ("box_m", [1, "x", 3], False),
    ("gains", [], True), ("gains", [1.0, 2], True), ("gains", 1.0, False),
    ("mode", "b", True), ("mode", "c", False),
    ("name", None, True), ("name", 4, False),
])
def test_types_are_checked(key, value, ok):
    data = {"count": 1, "flag": True, "box_m": [0, 0, 0], "gains": [1.0], "mode": "a"}
    data[key] = value
    if ok:
        assert build(Kinds, data, "") is not None
    else:
        with pytest.raises(ConfigError, match=f"'{key}"):
            build(Kinds, data, "")


@pytest.mark.parametrize("override", ["lcm.urll=memq://", "heartbeat.rate_hz=abc"])
def test_cli_prints_one_line_and_exits_2(override):
    proc = subprocess.run([sys.executable, "-m", "ecs_runtime.doctor", "--set", override],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert override.split("=")[0] in lines[0]
    assert "Traceback" not in proc.stderr


# Limits without limits: each value was once accepted silently (or killed the bridge). The loader refuses each with
# a line naming the key, and so ecs-bridge does before the bridge starts (asked about the keys the bridge reads).
OUT_OF_BOUNDS = [
    ("bridge.guard.max_force_n=1e9", True),
    ("bridge.guard.max_step_translation_m=10.0", True),
    ("bridge.guard.max_step_rotation_rad=3.0", True),
    ("bridge.guard.workspace_min_m=[-100.0, -100.0, -100.0]", True),
    ("bridge.guard.workspace_max_m=[100.0, 100.0, 100.0]", True),
    ("bridge.guard.workspace_min_m=[nan, 0.0, 0.1]", True),
    ("bridge.motion.max_speed_m_per_s=5.0", True),
    ("bridge.wrench_decimation=4294967296", True),
    ("bridge.tare_samples=2147483648", True),
    ("bridge.netft.port=70000", True),
    ("bridge.netft.port=-1", True),
    ("sim.ft.rdt_port=-1", False),
    ("runtime.approach_depth_m=0.5", False),
    ("runtime.contact_recovery_max_m=0.5", False),
    ("runtime.contact_recoveries=-1", False),
    ("runtime.mppi.num_samples=100000000", False),
    ("runtime.mppi.horizon=1000", False),
]


@pytest.mark.parametrize("override, bridge_reads", OUT_OF_BOUNDS)
def test_a_limit_beyond_its_physical_bound_is_refused_before_anything_starts(override, bridge_reads):
    key = override.split("=")[0]
    with pytest.raises(ConfigError, match=key.replace("[", r"\[")):
        load_config(EcsConfig, None, [override])
    if not bridge_reads:
        return
    proc = subprocess.run([sys.executable, "-m", "ecs_runtime.bridge_process", "--set", override],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and key in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


HARDWARE = REPO / "ecs_runtime" / "configs" / "hardware.toml"


def test_the_netft_calibration_is_the_boxs_and_an_override_sets_both():
    assert load_config(EcsConfig).bridge.netft.counts_per_force is None  # the bridge reads the box's page
    assert load_config(EcsConfig, HARDWARE).bridge.netft.counts_per_force is None
    both = load_config(EcsConfig, None, ["bridge.netft.counts_per_force=5.0", "bridge.netft.counts_per_torque=7.0"])
    assert (both.bridge.netft.counts_per_force, both.bridge.netft.counts_per_torque) == (5.0, 7.0)
    with pytest.raises(ConfigError, match="bridge.netft: set both counts_per_force and counts_per_torque"):
        load_config(EcsConfig, None, ["bridge.netft.counts_per_force=5.0"])
    with pytest.raises(ConfigError, match="bridge.netft.counts_per_torque: must be > 0"):
        load_config(EcsConfig, None, ["bridge.netft.counts_per_force=5.0", "bridge.netft.counts_per_torque=0.0"])


def test_hardware_builds_on_the_cell_and_has_nothing_of_the_twin():
    hardware, twin = load_config(EcsConfig, HARDWARE), load_config(EcsConfig)
    assert hardware.sim is None and hardware.collect is None
    assert hardware.cell == twin.cell  # one cell, simulated or real
    with pytest.raises(ConfigError, match="unexpected section 'sim' in a hardware config"):
        load_config(EcsConfig, HARDWARE, ["sim.seed=3"])


def test_a_twin_config_needs_the_twins_sections(tmp_path):
    path = tmp_path / "no_sim.toml"
    path.write_text(f'extends = "{default_config_path().parent / "cell.toml"}"\ntarget = "twin"\n'
                    + (HARDWARE.read_text().split('target = "hardware"', 1)[1]))
    with pytest.raises(ConfigError, match="missing key 'sim'"):
        load_config(EcsConfig, path)


def test_one_key_changes_the_held_tool_on_hardware(tmp_path):
    path = tmp_path / "my_cell.toml"
    path.write_text(f'extends = "{HARDWARE}"\n[cell]\ntool = "unseen"\n')
    config = load_config(EcsConfig, path)
    assert config.cell.tool == "unseen" and config.target == "hardware"


def test_each_physical_fact_of_the_cell_is_written_once():
    """The tool, the sensor stack, the table and the arm's impedance: in [cell] of cell.toml and nowhere else among
    the config files (a second copy is how the twin's values reached the real cell)."""
    configs = sorted((REPO / "ecs_runtime" / "configs").glob("*.toml"))
    for key in ("flange_to_tool_m", "table_height_m", "translational_stiffness_n_per_m",
                "rotational_stiffness_nm_per_rad", "sensor_in_ee_m", "compensation_stiffness", "spatula"):
        homes = [(p.name, line) for p in configs for line in p.read_text().splitlines()
                 if line.split("=")[0].strip() == key]
        assert len(homes) <= 1 and all(name == "cell.toml" for name, _ in homes), (key, homes)


def test_a_path_is_relative_to_the_file_that_writes_it(tmp_path, monkeypatch):
    """A relative path written in a file means that file's folder, also when a file elsewhere extends it (the
    packaged model stays found from /etc/ecs/my.toml); one given with --set means the working directory."""
    packaged = default_config_path().parent
    mine = tmp_path / "etc" / "my.toml"
    mine.parent.mkdir()
    mine.write_text(f'extends = "{packaged / "twin.toml"}"\n[calibration]\nft_file = "ft.toml"\n')
    monkeypatch.chdir(tmp_path)
    config = load_config(EcsConfig, mine, ["calibration.camera_file=cam/camera.toml"])
    assert config.runtime.model.onnx_dir == str((packaged.parent / "models" / "full").resolve())
    assert config.calibration.ft_file == str(mine.parent / "ft.toml")
    assert config.calibration.camera_file == str(tmp_path / "cam" / "camera.toml")
    assert config.cell.tool == "train_a"  # a shipped name is a name
    assert load_config(EcsConfig, mine, ["cell.tool=tools/mine.json"]).cell.tool == str(tmp_path / "tools/mine.json")
    assert load_config(EcsConfig).bridge.auth_key_file == ""  # none set
