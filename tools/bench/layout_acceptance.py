#!/usr/bin/env python3
"""Every acceptance figure of the layout (three packages, one home per physical fact, one config loader, one bus
mirror, installed not only editable), each next to its target.

    .venv/bin/python tools/bench/layout_acceptance.py [--base REV]

--base: the revision before the layout, for the line counts and `duplicates` (default 06859d2). Runs the layout's
tests (tests/test_layout.py, test_install.py, test_bridge_flags.py, test_config.py) once, about two minutes.
Not a test.
"""
from __future__ import annotations

import argparse
import ast
import importlib.util
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tools" / "bench"))
sys.path.insert(0, str(REPO / "tests"))

from report import Report  # noqa: E402

CHANGED = ["ecs_runtime/config.py", "ecs_runtime/bridge_process.py", "ecs_runtime/launcher.py", "ecs_runtime/runtime.py",
           "ecs_runtime/ft_node.py", "ecs_runtime/spatula.py", "ecs_runtime/configs/cell.toml",
           "ecs_runtime/configs/twin.toml", "ecs_runtime/configs/hardware.toml", "firmware_bridge/src/config.cpp",
           "firmware_bridge/include/ecs_bridge/config.hpp", "firmware_bridge/src/main.cpp",
           "firmware_bridge/test/test_config.cpp"]
MIRROR_USERS = ("arm_client", "runtime", "launcher", "ft_node", "doctor")
# The cell's physical facts as config keys: each may be set in cell.toml only (hardware.toml may choose the tool).
FACT_KEYS = ["flange_to_tool_m", "table_height_m", "translational_stiffness_n_per_m", "rotational_stiffness_nm_per_rad"]
# Their numbers, as code literals: none may appear in the packages' code.
# (30 N*m/rad is left out: 30.0 is also every 30 s timeout.)
FACT_LITERALS = {"flange_to_tool_m": r"\b0\.035\b", "translational stiffness": r"\b600\.0\b"}


def git(*args, cwd=REPO) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout


def load_test_module(name: str):
    spec = importlib.util.spec_from_file_location(f"ecs_layout_{name}", REPO / "tests" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def lines_at(rev: str, path: str) -> int | None:
    try:
        return git("show", f"{rev}:{path}").count("\n")
    except subprocess.CalledProcessError:
        return None


def duplicate_pairs(repo: Path) -> int:
    out = subprocess.run(["duplicates", "--repo", str(repo), "--most", "1"], capture_output=True, text=True,
                         cwd=tempfile.gettempdir()).stdout
    match = re.search(r"(\d+) pairs? of places", out)
    return int(match.group(1)) if match else 0


def stop_reasons(path: Path) -> set[str]:
    """The reasons class Runtime's Stop(code, message, reason) calls give (constants, or either side of an if); main()'s
    own ("cell": the stack did not start, "disk": the log failed) need processes and are test_runtime.py's."""
    out = set()
    runtime = next(n for n in ast.parse(path.read_text()).body if isinstance(n, ast.ClassDef) and n.name == "Runtime")
    for node in ast.walk(runtime):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "Stop" and len(node.args) == 3:
            reason = node.args[2]
            for value in (reason.body, reason.orelse) if isinstance(reason, ast.IfExp) else (reason,):
                if isinstance(value, ast.Constant) and isinstance(value.value, str):
                    out.add(value.value)
    return out


def pytest_outcome(*paths: str) -> tuple[bool, str]:
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *paths], cwd=REPO,
                          capture_output=True, text=True, timeout=1200)
    last = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr.strip()[-200:]
    return proc.returncode == 0, last


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--base", default="06859d2")
    args = parser.parse_args(argv)
    rep = Report()

    print("packages and their import contract")
    layout = load_test_module("test_layout")
    kept = layout.lint_imports(REPO)
    rep.row("lint-imports on this tree", "3 kept" if "3 kept, 0 broken" in kept.stdout else "broken", "3 kept, 0 broken",
            kept.returncode == 0)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for package in layout.PACKAGES:
            shutil.copytree(REPO / package, tmp / package, ignore=shutil.ignore_patterns("__pycache__", "*.json"))
        shutil.copy(REPO / "setup.cfg", tmp)
        planted = tmp / "ecs_runtime" / "planning" / "iou.py"
        planted.write_text(planted.read_text() + "\nfrom ecs_train import train  # noqa: E402,F401\n")
        broken = layout.lint_imports(tmp)
    named = [line.strip() for line in broken.stdout.splitlines() if "BROKEN" in line or "->" in line]
    rep.row("a planted ecs_runtime.planning.iou -> ecs_train.train", "exit 1" if broken.returncode == 1 else
            f"exit {broken.returncode}", "broken, named", broken.returncode == 1 and any("ecs_train.train" in n
                                                                                      for n in named))
    for line in named:
        print(f"      {line}")
    ok, last = pytest_outcome("tests/test_layout.py")
    rep.row("every robot-PC module imports with twin, torch, onnx blocked", last[:22], "passes", ok)

    print("installed, not only editable (a wheel in a fresh venv, from a folder outside the checkout)")
    ok, last = pytest_outcome("tests/test_install.py")
    rep.row("package data, ecs-doctor, ecs-runtime --goal goals/straight.json", last[:22], "passes", ok)

    print("one home per physical fact")
    configs = sorted((REPO / "ecs_runtime" / "configs").glob("*.toml"))
    for key in FACT_KEYS:
        homes = [f"{p.name}:{n}" for p in configs for n, line in enumerate(p.read_text().splitlines(), 1)
                 if line.split("=")[0].strip() == key]
        rep.row(f"config files setting {key}", ", ".join(homes) or "none", "cell.toml only",
                len(homes) == 1 and homes[0].startswith("cell.toml"))
    code = [p for package in ("ecs_runtime", "ecs_twin", "ecs_train", "firmware_bridge")
            for p in (REPO / package).rglob("*") if p.suffix in (".py", ".cpp", ".hpp") and "ecs_lcm" not in p.parts]
    for fact, pattern in FACT_LITERALS.items():
        found = [f"{p.relative_to(REPO)}:{n}" for p in code for n, line in enumerate(p.read_text().splitlines(), 1)
                 if re.search(pattern, line.split("#")[0].split("//")[0])]
        rep.row(f"{fact} as a literal in the code", str(len(found)), "0", not found)
        for where in found[:5]:
            print(f"      {where}")
    ok, last = pytest_outcome("tests/test_config.py::test_one_key_changes_the_held_tool_on_hardware",
                              "tests/test_config.py::test_hardware_builds_on_the_cell_and_has_nothing_of_the_twin",
                              "tests/test_runtime.py::test_on_hardware_the_runtime_reads_nothing_of_the_twin")
    rep.row("hardware: one key changes the tool; no sim key read", last[:22], "passes", ok)

    print("one config loader")
    proc = subprocess.run(["git", "grep", "-n", "-i", "-e", "toml++", "-e", "toml::", "-e", "tomlplusplus", "--",
                           "firmware_bridge", "tools/install-system-deps.sh"], cwd=REPO, capture_output=True, text=True)
    toml_in_bridge = proc.stdout.splitlines()
    rep.row("TOML parsing in the bridge (toml++, toml::)", str(len(toml_in_bridge)), "0", not toml_in_bridge)
    ok, last = pytest_outcome("tests/test_bridge_flags.py", "tests/test_config.py")
    rep.row("flags checked once; one-line errors (bridge and loader)", last[:22], "passes", ok)

    print("the runtime tested without processes; one bus mirror")
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--durations=0",
                           "--durations-min=0", "tests/test_runtime_unit.py"], cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    calls = [float(m.group(1)) for m in re.finditer(r"([\d.]+)s call ", proc.stdout)]
    reasons = set(re.findall(r'\("([a-z ]+)", FAULT\.', (REPO / "tests/test_runtime_unit.py").read_text()))
    reasons |= set(re.findall(r'stop\.reason == "([a-z ]+)"', (REPO / "tests/test_runtime_unit.py").read_text()))
    rep.row("Runtime unit tests (memq bus, simulated clock, no process)", f"{len(calls)} pass" if proc.returncode == 0
            else "failing", "all pass", proc.returncode == 0)
    product = stop_reasons(REPO / "ecs_runtime" / "runtime.py")
    rep.row("  the runtime's stop reasons with a unit test", f"{len(reasons & product)} of {len(product)}",
            f"all {len(product)}", product <= reasons)
    for missing in sorted(product - reasons):
        print(f"      no unit test: {missing}")
    rep.row("  their time, all together (calls)", f"{sum(calls):.2f} s", "< 5 s", bool(calls) and sum(calls) < 5.0)
    readers = {name: (REPO / "ecs_runtime" / f"{name}.py").read_text() for name in MIRROR_USERS}
    users = [name for name, text in readers.items() if "BusMirror(" in text or "mirror=" in text]
    rep.row("readers of the bus through BusMirror", f"{len(users)} of {len(MIRROR_USERS)}", "all", users ==
            list(MIRROR_USERS))
    # Outside the mirror only the clocks read the bus (the mirror waits on them) and the run log takes everything.
    proc = subprocess.run(["git", "grep", "-n", "-e", r"\.subscribe(", "-e", "select\\.select", "--", "ecs_runtime",
                           ":!ecs_runtime/ecs_lcm", ":!ecs_runtime/mirror.py", ":!ecs_runtime/clock.py",
                           ":!ecs_runtime/bus.py"], cwd=REPO, capture_output=True, text=True)
    other = [line for line in proc.stdout.splitlines() if 'subscribe(".*"' not in line]
    rep.row("other subscriptions and select loops in ecs_runtime", str(len(other)), "0", not other)
    for line in other:
        print(f"      {line}")

    print(f"size, before ({args.base}) and after")
    for path in CHANGED:
        before, after = lines_at(args.base, path), (REPO / path).read_text().count("\n") if (REPO / path).exists() \
            else None
        rep.row(path, f"{before if before is not None else '-'} -> {after if after is not None else '-'}", "(figure)",
                None)
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(["git", "worktree", "add", "--detach", "-q", tmp, args.base], cwd=REPO, check=True)
        try:
            before = duplicate_pairs(Path(tmp))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", tmp], cwd=REPO, check=False)
    rep.row("duplicates: pairs of places in the tree", f"{before} -> {duplicate_pairs(REPO)}", "(figure)", None)
    return rep.summary()


if __name__ == "__main__":
    sys.exit(main())
