import importlib.util
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def load_tool(name: str):
    """Imports tools/<name>.py (tools/ is scripts, not a package)."""
    spec = importlib.util.spec_from_file_location(f"ecs_tools_{name}", REPO / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def assert_study_refuses(tool: str, tmp_path: Path, args: list[str], message: str) -> None:
    """tools/<tool>.py (a study command) exits 2 on args with one line holding message, before any run."""
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, str(REPO / "tools" / f"{tool}.py"), "--runs-dir", str(tmp_path),
                           "--out", str(tmp_path / "report"), *args], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert not (tmp_path / "runs.jsonl").exists()


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO
