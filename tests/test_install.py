"""Installed, not only editable: a wheel of this tree, installed in a fresh venv, carries its configs, calibration,
model and spatulas as package data, finds the bridge by its documented rule (here: on PATH), and runs ecs-doctor and
a servoing run on the twin from a folder outside the checkout. The venv borrows the dependencies of this one (a path
in a .pth, so none of this venv's editable hooks run): no index is needed, and only the wheel's files are ecs."""
import importlib.util
import json
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

from bridge_harness import free_udp_port, private_lcm_url, stack_sets  # noqa: E402
from conftest import REPO  # noqa: E402
from ecs_runtime.bridge_process import CHECKOUT_BUILDS  # noqa: E402

PACKAGE_DATA = ["ecs_runtime/configs/cell.toml", "ecs_runtime/configs/twin.toml", "ecs_runtime/configs/hardware.toml",
                "ecs_runtime/configs/calib/twin_ft.toml", "ecs_runtime/configs/calib/twin_camera.toml",
                "ecs_runtime/models/full/metadata.json", "ecs_runtime/models/full/encoder.onnx",
                "ecs_runtime/models/full/rollout_T3.onnx", "ecs_runtime/spatulas/train_a.json",
                "ecs_runtime/spatulas/unseen.json", "ecs_train/configs/full.toml"]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    if not CHECKOUT_BUILDS["twin"].is_file():
        pytest.skip("firmware_bridge is not built (make setup)")
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO, capture_output=True,
                           text=True, check=True).stdout.split()
    for name in files:
        if (REPO / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    "--disable-pip-version-check", "-w", str(tmp / "dist"), str(src)], check=True, timeout=300)
    wheel = next((tmp / "dist").glob("ecs-*.whl"))
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
                    "--disable-pip-version-check", str(wheel)], check=True, timeout=300)
    site = Path(subprocess.run([str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    (site / "borrowed_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    elsewhere = tmp / "elsewhere"
    elsewhere.mkdir()
    env = {"PATH": f"{venv / 'bin'}:{CHECKOUT_BUILDS['twin'].parent}:/usr/bin:/bin", "HOME": str(tmp)}
    return {"wheel": wheel, "venv": venv, "site": site, "cwd": elsewhere, "env": env}


def load_tool_test(name: str):
    spec = importlib.util.spec_from_file_location(f"ecs_install_{name}", REPO / "tests" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run(installed, *args, timeout=300):
    return subprocess.run([str(installed["venv"] / "bin" / args[0]), *args[1:]], cwd=installed["cwd"],
                          env=installed["env"], capture_output=True, text=True, timeout=timeout)


def test_the_wheel_carries_what_the_robot_pc_and_the_twin_read(installed):
    names = set(zipfile.ZipFile(installed["wheel"]).namelist())
    assert [n for n in PACKAGE_DATA if n not in names] == []
    assert not any(n.startswith("ecs_train/family/") for n in names)  # training data stays in the checkout
    assert not any(n.startswith(("tests/", "tools/")) for n in names)


def test_ecs_runs_from_the_wheel_not_the_checkout(installed):
    code = "import ecs_runtime, ecs_twin; print(ecs_runtime.__file__); print(ecs_twin.__file__)"
    out = run(installed, "python", "-c", code).stdout.split()
    assert out and all(Path(p).is_relative_to(installed["site"]) for p in out), out


def test_the_installed_robot_pc_package_imports_nothing_of_the_twin_or_training(installed):
    """Every module of the installed ecs_runtime, with mujoco, torch, onnx, ecs_twin and ecs_train made unimportable
    (this venv could reach them through its borrowed dependencies; the robot PC has none of them)."""
    layout = load_tool_test("test_layout")
    code = layout.BLOCKER.format(blocked=set(layout.NOT_ON_THE_ROBOT_PC))
    proc = run(installed, "python", "-c", code)
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout.split()[-1]) >= len([n for n in zipfile.ZipFile(installed["wheel"]).namelist()
                                                if n.startswith("ecs_runtime/") and n.endswith(".py")]) - 1


def test_ecs_doctor_from_the_wheel(installed):
    proc = run(installed, "ecs-doctor")
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_the_readme_run_from_the_wheel(installed):
    """`ecs-runtime --goal goals/straight.json` (a copy of the goal beside the run; the rest is the wheel's)."""
    goal = installed["cwd"] / "goals" / "straight.json"
    goal.parent.mkdir()
    shutil.copy(REPO / "goals" / "straight.json", goal)
    port = free_udp_port()
    sets = [*stack_sets(private_lcm_url(), port), "sim.realtime_factor=0", "runtime.out_dir=runs"]
    proc = run(installed, "ecs-runtime", "--goal", "goals/straight.json", *[a for s in sets for a in ("--set", s)])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads(next((installed["cwd"] / "runs").glob("*/summary.json")).read_text())
    assert summary["exit_reason"] == "goal reached" and summary["steps"] >= 1
