"""The robot PC runs with the base install only: nothing outside ecs_runtime.sim may import mujoco or torch."""
import ast
import subprocess
import sys

from conftest import REPO

TRAINING_OR_SIM_ONLY = ("mujoco", "torch")
PACKAGE = REPO / "ecs_runtime"


def runtime_modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(REPO).with_suffix("")
        if rel.parts[:2] == ("ecs_runtime", "sim"):
            continue
        yield path, ".".join(p for p in rel.parts if p != "__init__")


def test_no_runtime_module_imports_mujoco_or_torch_statically():
    offenders = []
    for path, module in runtime_modules():
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            offenders += [f"{module}: {n}" for n in names if n.split(".")[0] in TRAINING_OR_SIM_ONLY]
    assert not offenders


BLOCKER = """
import importlib, importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {blocked!r}:
            raise ImportError('blocked in the base-install check: ' + name)
sys.meta_path.insert(0, Block())
for m in {modules!r}:
    importlib.import_module(m)
print('imported', len({modules!r}))
"""


def test_every_runtime_module_imports_without_mujoco_or_torch():
    modules = [m for _, m in runtime_modules()]
    code = BLOCKER.format(blocked=set(TRAINING_OR_SIM_ONLY), modules=modules)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert f"imported {len(modules)}" in proc.stdout
