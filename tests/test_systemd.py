"""The robot PC's systemd units (deploy/systemd/) pass `systemd-analyze verify` against this install, start in order
(bridge, then ecs-ft, then the camera), and restart a crashed process; that a restarted bridge comes back disarmed is
tests/test_bridge_integration.py's."""
import configparser
import shutil
import subprocess

from conftest import REPO

UNITS = REPO / "deploy" / "systemd"
INSTALLED_VENV = "/opt/ecs/venv"


def units():
    return sorted(UNITS.glob("*.service")) + sorted(UNITS.glob("*.target"))


def read_unit(path):
    parser = configparser.ConfigParser(strict=False, interpolation=None)
    parser.optionxform = str
    parser.read(path)
    return parser


def systemd_analyze() -> str:
    found = shutil.which("systemd-analyze")
    assert found, "systemd-analyze missing: make setup installs it (tools/install-system-deps.sh, package systemd)"
    return found


def test_the_units_verify_clean(tmp_path):
    # The units name the robot PC's venv; here the executables are this checkout's.
    for unit in units():
        (tmp_path / unit.name).write_text(unit.read_text().replace(INSTALLED_VENV, str(REPO / ".venv")))
    proc = subprocess.run([systemd_analyze(), "verify", *sorted(str(p) for p in tmp_path.iterdir())],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and not proc.stderr.strip(), proc.stderr  # a bad value is only a warning


def test_a_unit_with_a_bad_value_or_a_missing_executable_does_not_verify(tmp_path):
    text = (UNITS / "ecs-ft.service").read_text()
    (tmp_path / "bad-value.service").write_text(text.replace(INSTALLED_VENV, str(REPO / ".venv"))
                                                .replace("Restart=on-failure", "Restart=sometimes"))
    (tmp_path / "bad-path.service").write_text(text)  # /opt/ecs/venv is not on this host
    for name, says in (("bad-value.service", "restart specifier"), ("bad-path.service", "is not executable")):
        proc = subprocess.run([systemd_analyze(), "verify", str(tmp_path / name)], capture_output=True, text=True,
                              timeout=60)
        assert says in proc.stderr, proc.stderr


def test_the_processes_start_in_order_and_restart_on_a_crash():
    bridge, ft, camera = (read_unit(UNITS / f"ecs-{n}.service") for n in ("bridge", "ft", "camera"))
    assert "ecs-bridge.service" in ft["Unit"]["After"] and "ecs-ft.service" in camera["Unit"]["After"]
    target = read_unit(UNITS / "ecs.target")
    assert set(target["Unit"]["Wants"].split()) == {"ecs-bridge.service", "ecs-ft.service", "ecs-camera.service"}
    for unit, command in ((bridge, "ecs-bridge"), (ft, "ecs-ft"), (camera, "ecs-camera")):
        service = unit["Service"]
        assert service["Restart"] == "on-failure" and unit["Unit"]["PartOf"] == "ecs.target"
        assert service["ExecStart"].split()[0] == f"{INSTALLED_VENV}/bin/{command}"
        assert "--config /etc/ecs/hardware.toml" in service["ExecStart"]
        assert "ExecStartPost" not in service  # nothing arms the arm on start: the runtime does, each run
