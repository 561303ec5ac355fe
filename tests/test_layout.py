"""One package per place the code runs: the import contracts (setup.cfg [importlinter]) hold, they catch a broken one,
and every robot-PC module imports with the twin, training and their dependencies absent."""
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import REPO

PACKAGES = ("ecs_runtime", "ecs_twin", "ecs_train")
NOT_ON_THE_ROBOT_PC = ("mujoco", "torch", "onnx", "ecs_twin", "ecs_train")
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def lint_imports(root: Path) -> subprocess.CompletedProcess:
    # PYTHONPATH first, so a copied tree is analysed instead of the installed one.
    return subprocess.run([str(LINT_IMPORTS), "--no-cache", "--config", str(root / "setup.cfg")], cwd=root,
                          env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(root)}, capture_output=True, text=True,
                          timeout=120)


def test_the_import_contracts_hold():
    proc = lint_imports(REPO)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "3 kept, 0 broken" in proc.stdout


def test_a_robot_pc_module_that_reaches_training_breaks_the_contract(tmp_path):
    for package in PACKAGES:
        shutil.copytree(REPO / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__", "*.json"))
    shutil.copy(REPO / "setup.cfg", tmp_path)
    # Indirect: the planner reaches the torch training loop through a helper that looks harmless.
    helper = tmp_path / "ecs_runtime" / "planning" / "iou.py"
    helper.write_text(helper.read_text() + "\nfrom ecs_train import train  # noqa: E402,F401\n")
    proc = lint_imports(tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "The robot PC (ecs_runtime) imports neither the twin nor training BROKEN" in proc.stdout
    assert "ecs_runtime.planning.iou -> ecs_train.train" in proc.stdout
    assert "2 kept, 1 broken" in proc.stdout


BLOCKER = """
import importlib, importlib.abc, pkgutil, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {blocked!r}:
            raise ImportError('not on the robot PC: ' + name)
sys.meta_path.insert(0, Block())
import ecs_runtime
names = [m.name for m in pkgutil.walk_packages(ecs_runtime.__path__, 'ecs_runtime.')]
for name in names:
    importlib.import_module(name)
print('imported', len(names))
"""


def test_every_robot_pc_module_imports_without_the_twin_or_training():
    code = BLOCKER.format(blocked=set(NOT_ON_THE_ROBOT_PC))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    count = int(proc.stdout.split()[-1])
    assert count >= len(list((REPO / "ecs_runtime").rglob("*.py"))) - 1  # every module, __init__ of the root aside


def test_the_runtime_starts_without_scipy():
    """Nor at its first measured contact: scipy.spatial's hull in the labeler cost ecs-runtime ~0.3 s and ~28 MB."""
    code = ("import sys, numpy as np, ecs_runtime.runtime\n"
            "from ecs_runtime.geometry import furthest_pair\n"
            "furthest_pair(np.random.default_rng(0).normal(size=(50, 3)))\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0 and proc.stdout.strip() == "[]", proc.stdout[-500:] + proc.stderr[-500:]


def test_open3d_is_imported_beside_the_start_up_not_before_it():
    """open3d's import (~0.8 s) runs on a thread while the job waits for the stack and the approach: importing the
    runtime does not import it, import_early does, and a use while that import runs waits for it."""
    code = ("import sys, ecs_runtime.runtime, numpy as np\n"
            "assert 'open3d' not in sys.modules, 'imported with the runtime'\n"
            "from ecs_runtime.perception import import_early\n"
            "from ecs_runtime.perception.cloud import prepare_cloud\n"
            "thread = import_early('open3d')\n"
            "from ecs_runtime.config import EcsConfig, load_config\n"
            "cfg = load_config(EcsConfig, None, []).dataset.cloud\n"
            "points = np.random.default_rng(0).uniform(cfg.box_min_m, cfg.box_max_m, (4000, 3))\n"
            "out = prepare_cloud(points, np.eye(4), np.eye(4), cfg)\n"
            "thread.join()\n"
            "print('open3d' in sys.modules, out.shape == (cfg.num_points, 3))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-500:] + proc.stderr[-500:]
    assert proc.stdout.strip() == "True True", proc.stdout
