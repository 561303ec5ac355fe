"""One config loader: ecs-bridge checks the config and hands firmware_bridge its settings as flags; the bridge parses
no file, refuses anything but its flags with one line naming the problem, and a hardware config reaches it whole."""
import dataclasses
import subprocess
import sys

import pytest

from conftest import REPO
from ecs_runtime.bridge_process import bridge_binary, bridge_flags
from ecs_runtime.config import EcsConfig, load_config

HARDWARE = REPO / "ecs_runtime" / "configs" / "hardware.toml"


def leaves(section) -> int:
    """The settings set in a section (an optional one left unset, None, is no flag)."""
    return sum(leaves(value) if dataclasses.is_dataclass(value) else value is not None
               for value in (getattr(section, f.name) for f in dataclasses.fields(section)))


def flags_of(path=None, overrides=()) -> dict:
    proc = subprocess.run([sys.executable, "-m", "ecs_runtime.bridge_process", "--print-flags",
                           *(["--config", str(path)] if path else []), *[a for o in overrides for a in ("--set", o)]],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return dict(line[2:].split("=", 1) for line in proc.stdout.splitlines())


def run_bridge(flags: list[str]) -> subprocess.CompletedProcess:
    try:
        binary = bridge_binary()
    except RuntimeError as exc:
        pytest.skip(str(exc))
    return subprocess.run([str(binary), *flags], capture_output=True, text=True, timeout=10)


def test_every_setting_the_bridge_reads_is_one_flag():
    config = load_config(EcsConfig)
    flags = bridge_flags(config, "f" * 64)
    assert len(flags) == len(set(f.split("=")[0] for f in flags))
    assert len(flags) == 2 + leaves(config.bridge) + leaves(config.cell.arm)  # + lcm.url, fingerprint
    overridden = bridge_flags(load_config(EcsConfig, None, ["bridge.netft.counts_per_force=5.0",
                                                             "bridge.netft.counts_per_torque=7.0"]), "f" * 64)
    assert set(overridden) - set(flags) == {"--bridge.netft.counts_per_force=5.0", "--bridge.netft.counts_per_torque=7.0"}


def test_the_bridge_takes_the_twin_flags_and_stops_only_at_the_missing_key_file():
    # auth_key_file is "" in twin.toml (the launcher makes one per stack): every flag parsed, then the key refused.
    proc = run_bridge(bridge_flags(load_config(EcsConfig), "f" * 64))
    assert proc.returncode == 2
    assert proc.stderr.strip() == proc.stderr.strip().splitlines()[0]
    assert "bridge.auth_key_file is required" in proc.stderr, proc.stderr


@pytest.mark.parametrize("args, named", [
    (["--config", "ecs_runtime/configs/twin.toml"], "bad argument '--config'"),
    ([], "missing flag --lcm.url"),
])
def test_the_bridge_reads_no_config_file(args, named):
    proc = run_bridge(args)
    assert proc.returncode == 2 and named in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_a_bad_flag_is_named_on_one_line():
    flags = [f if not f.startswith("--bridge.guard.max_force_n=") else "--bridge.guard.max_force_n=thirty"
             for f in bridge_flags(load_config(EcsConfig), "f" * 64)]
    proc = run_bridge(flags)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "--bridge.guard.max_force_n" in proc.stderr and "'thirty'" in proc.stderr


def test_a_hardware_config_reaches_the_bridge_from_the_cell_not_the_twin():
    flags = flags_of(HARDWARE, ["cell.arm.translational_stiffness_n_per_m=450.0"])
    assert flags["bridge.backend"] == "franka" and flags["bridge.realtime_priority"] == "20"
    assert flags["cell.arm.translational_stiffness_n_per_m"] == "450.0"  # the Panda renders the cell's impedance
    assert not any(key.startswith("sim.") for key in flags)


def test_ecs_bridge_names_a_missing_binary(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ecs_runtime.bridge_process"], capture_output=True, text=True,
                          timeout=60, env={"PATH": "/usr/bin:/bin", "ECS_BRIDGE_BIN": str(tmp_path / "none")})
    assert proc.returncode == 1 and "firmware_bridge not found" in proc.stderr and "Traceback" not in proc.stderr
