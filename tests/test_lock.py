"""The dependency locks match setup.cfg, and a dependency changed in setup.cfg without a new lock fails the check
with a line naming it (offline: nothing is resolved)."""
import subprocess
import sys

import pytest

from conftest import REPO

sys.path.insert(0, str(REPO / "tools"))
import lock  # noqa: E402


def run_check(*args):
    return subprocess.run([sys.executable, str(REPO / "tools" / "lock.py"), "check", *args], capture_output=True,
                          text=True, timeout=60)


def test_the_checked_in_locks_match_setup_cfg():
    proc = run_check()
    assert proc.returncode == 0, proc.stderr
    assert "robot-pc, twin, training: match setup.cfg" in proc.stdout


@pytest.mark.parametrize("edit, says", [
    (("numpy>=1.26", "numpy>=1.26,<1.27"), "robot-pc: numpy<1.27,>=1.26 is declared but the lock pins numpy=="),
    (("filterpy>=1.4.5", "filterpy>=1.4.5\n    rich>=13"), "robot-pc: rich>=13 is declared but not in the lock"),
    (("mujoco>=4.0,<5", "mujoco>=4.0,<4.1"), "twin: setup.cfg's requirements changed since the lock was made"),
])
def test_a_dependency_changed_without_a_new_lock_fails_naming_it(tmp_path, edit, says):
    text = (REPO / "setup.cfg").read_text()
    assert edit[0] in text
    changed = tmp_path / "setup.cfg"
    changed.write_text(text.replace(edit[0], edit[1], 1))
    proc = run_check("--setup-cfg", str(changed))
    assert proc.returncode == 1 and says in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_missing_or_unhashed_lock_is_named(tmp_path):
    (tmp_path / "twin.txt").write_text((REPO / "requirements" / "twin.txt").read_text().replace("--hash=sha256:", ""))
    proc = run_check("robot-pc", "twin", "--lock-dir", str(tmp_path))
    assert proc.returncode == 1
    assert "robot-pc: no lock at" in proc.stderr and "twin: the lock has no hashes" in proc.stderr


def test_pins_and_markers_are_read_as_pip_reads_them():
    assert lock.pins("numpy==2.1.0 \\\n    --hash=sha256:ab\nOpen3D_CPU==0.20.0 ; sys_platform == 'linux'\n") == {
        "numpy": "2.1.0", "open3d-cpu": "0.20.0"}
    reqs = lock.declared(REPO / "setup.cfg", "robot-pc")
    open3d = [r for r in reqs if r.name in ("open3d", "open3d-cpu")]
    assert [r.name for r in open3d if r.marker.evaluate(lock.MARKER_ENV)] == ["open3d-cpu"]  # the robot PC's
