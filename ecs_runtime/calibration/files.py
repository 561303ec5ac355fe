"""Calibration files: small TOML files that say what they were made from. Written atomically, so a failed
calibration never replaces a good file."""
from __future__ import annotations

import datetime
import os
import tempfile
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ecs_runtime import se3
from ecs_runtime.files import InputFileError, read_text
from ecs_runtime.ft_filter import FtCalibration

if TYPE_CHECKING:  # the solvers' result types only: reading a file (ecs-ft, the runtime) never imports scipy
    from ecs_runtime.calibration.camera import CameraSolution
    from ecs_runtime.calibration.ft import FtSolution


class CalibrationFileError(RuntimeError):
    """A calibration file is missing or malformed; the message names the file and the command that makes it."""


def _vec(values) -> str:
    return "[" + ", ".join(f"{float(v):.9g}" for v in values) + "]"


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def write_ft(path: Path, sol: FtSolution, made_with: str, tool: str) -> None:
    """tool: the held spatula's name; the mass and centre of mass are that tool's (load_ft refuses another)."""
    c = sol.calibration
    _atomic_write(Path(path), f"""# F/T calibration: bias, tool mass and centre of mass, sensor frame.
kind = "ft"
made_utc = "{_now()}"
made_with = "{made_with}"
tool = "{tool}"
poses = {sol.poses}
force_bias_n = {_vec(c.force_bias_n)}
torque_bias_nm = {_vec(c.torque_bias_nm)}
tool_mass_kg = {c.tool_mass_kg:.9g}
tool_com_m = {_vec(c.tool_com_m)}
residual_force_rms_n = {sol.residual_force_rms_n:.6g}
residual_torque_rms_nm = {sol.residual_torque_rms_nm:.6g}
condition_number = {sol.condition_number:.6g}
""")


def write_camera(path: Path, sol: CameraSolution, made_with: str, rejected_poses: int) -> None:
    p, q = se3.pose_to_pq(sol.T_base_camera)
    _atomic_write(Path(path), f"""# Camera calibration: the camera's optical frame (x right, y down, z forward) in the robot base frame.
kind = "camera"
made_utc = "{_now()}"
made_with = "{made_with}"
poses = {sol.poses}
rejected_poses = {rejected_poses}
position_m = {_vec(p)}
quaternion_wxyz = {_vec(q)}
sphere_in_ee_m = {_vec(sol.sphere_in_ee_m)}
residual_rms_m = {sol.residual_rms_m:.6g}
residual_max_m = {sol.residual_max_m:.6g}
condition_number = {sol.condition_number:.6g}
""")


def _read(path: Path, kind: str, command: str) -> dict:
    try:
        data = tomllib.loads(read_text(path, f"{kind} calibration"))
    except InputFileError as exc:
        if not exc.not_found:
            raise CalibrationFileError(str(exc)) from None
        raise CalibrationFileError(f"no {kind} calibration at {path}: run `{command}` to make one") from None
    except RecursionError:
        raise CalibrationFileError(f"{path}: not valid TOML (nested too deeply); re-run `{command}`") from None
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationFileError(f"{path}: not valid TOML ({exc}); re-run `{command}`") from None
    if data.get("kind") != kind:
        raise CalibrationFileError(f"{path}: not a {kind} calibration file (kind = {data.get('kind')!r})")
    return data


def _array(data: dict, key: str, n: int, path: Path) -> np.ndarray:
    try:
        a = np.asarray(data[key], float)
    except (KeyError, TypeError, ValueError):
        raise CalibrationFileError(f"{path}: missing or bad '{key}'") from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise CalibrationFileError(f"{path}: '{key}' must be {n} finite numbers")
    return a


def load_ft(path: Path, tool: str | None = None) -> FtCalibration:
    """The F/T calibration; given tool (the held spatula's name), one made with another tool is refused: its mass and
    centre of mass would be compensated in every wrench, off by the difference (a 30 g lighter tool with its centre
    3 cm further out moved the learned contact 2 cm along the blade). A file from before calibrations named their
    tool is not checked."""
    path = Path(path)
    data = _read(path, "ft", "ecs-calibrate ft")
    calibrated_tool = _tool_of(data, path)
    if tool is not None and calibrated_tool is not None and calibrated_tool != tool:
        raise CalibrationFileError(f"{path}: the F/T calibration was made with the tool {calibrated_tool!r}, the cell "
                                   f"holds {tool!r} (cell.tool): calibrate F/T with this tool (`ecs-calibrate ft`) "
                                   "and point calibration.ft_file at that file")
    force_bias, torque_bias = _array(data, "force_bias_n", 3, path), _array(data, "torque_bias_nm", 3, path)
    mass = _array({"tool_mass_kg": [data.get("tool_mass_kg")]}, "tool_mass_kg", 1, path)[0]
    if mass <= 0:
        raise CalibrationFileError(f"{path}: tool_mass_kg must be > 0")
    return FtCalibration(force_bias, torque_bias, float(mass), _array(data, "tool_com_m", 3, path))


def ft_tool(path: Path) -> str | None:
    """The spatula an F/T calibration was made with (None: a file from before calibrations named their tool)."""
    return _tool_of(_read(Path(path), "ft", "ecs-calibrate ft"), path)


def _tool_of(data: dict, path: Path) -> str | None:
    """The file's `tool` (its `made_with` is how it was made, not with what)."""
    tool = data.get("tool")
    if tool is not None and not isinstance(tool, str):
        raise CalibrationFileError(f"{path}: 'tool' must be a spatula name")
    return tool


def load_camera(path: Path) -> np.ndarray:
    """T_base_camera (4, 4)."""
    path = Path(path)
    data = _read(path, "camera", "ecs-calibrate camera")
    q = _array(data, "quaternion_wxyz", 4, path)
    if abs(np.linalg.norm(q) - 1.0) > 1e-6:
        raise CalibrationFileError(f"{path}: quaternion_wxyz is not a unit quaternion")
    return se3.pose_from_pq(_array(data, "position_m", 3, path), q)
