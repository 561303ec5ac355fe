"""One config loader for every ecs process.

A config is a tree of frozen dataclasses, filled from a TOML file and `--set section.key=value` overrides. Unknown
keys, missing keys and values of the wrong type are errors that name the key. A file may start with
`extends = "other.toml"` (relative to itself) to take every value from another file and change a few.

Paths (ConfigPath) mean what they say where they are written: a relative path in a file is relative to that file's
folder (also when another file extends it), one given with --set is relative to the working directory. After
loading, every ConfigPath is absolute (or "" where none is set). Output folders (runtime.out_dir) are plain strings,
relative to the working directory; the offline tools' data folders are relative to the checkout.

    cfg = load_config(EcsConfig, path, ["lcm.url=memq://"])
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import math
import sys
import tomllib
import types
import typing
from importlib import resources
from pathlib import Path
from typing import Any, Literal, Sequence, TypeVar

from ecs_runtime.bus import BusError, check_url
from ecs_runtime.files import InputFileError, read_text

T = TypeVar("T")

DEFAULT_CONFIG_NAME = "twin.toml"


# The twin's scenes (ecs_twin/model.py builds them; goal files name them).
SceneName = Literal["empty", "target", "target_obstacles"]
SCENES = typing.get_args(SceneName)


class ConfigError(ValueError):
    """A config file or override is wrong; the message names the key."""


# --------------------------------------------------------------------------------------------------------------------
# The schema. Each process reads its own section; later issues add sections here, one place for all of them.


@dataclasses.dataclass(frozen=True)
class LcmConfig:
    url: str

    def __post_init__(self):
        try:
            check_url(self.url)
        except BusError as exc:
            raise ConfigError(f"lcm.url: {exc}") from None


@dataclasses.dataclass(frozen=True)
class HeartbeatConfig:
    rate_hz: float

    def __post_init__(self):
        if not self.rate_hz > 0:
            raise ConfigError(f"heartbeat.rate_hz: must be > 0, got {self.rate_hz}")


# A file or folder (see the module docstring); "" for none.
ConfigPath = typing.NewType("ConfigPath", str)
# A shipped spatula's name ("train_a"), or a spatula file: a value ending in .json or holding a "/" is a ConfigPath.
ToolRef = typing.NewType("ToolRef", str)


class _FromFile(str):
    """A string read from a config file, carrying the file's folder: a relative ConfigPath is taken from there."""
    folder: Path


def _tag_strings(value, folder: Path):
    if isinstance(value, dict):
        return {k: _tag_strings(v, folder) for k, v in value.items()}
    if isinstance(value, list):
        return [_tag_strings(v, folder) for v in value]
    if isinstance(value, str):
        tagged = _FromFile(value)
        tagged.folder = folder
        return tagged
    return value


def _absolute(value: str) -> str:
    if value == "":
        return ""
    folder = value.folder if isinstance(value, _FromFile) else Path.cwd()
    return str((folder / Path(value).expanduser()).resolve())


Vec3 = tuple[float, float, float]
Vec6 = tuple[float, float, float, float, float, float]
Range = tuple[float, float]  # [low, high]


def _positive(section: str, obj, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not value > 0:
            raise ConfigError(f"{section}.{name}: must be > 0, got {value}")


# Physical bounds every limit must keep, whatever a config or --set says (firmware_bridge/src/config.cpp checks the
# bridge's keys against the same numbers; tests/test_config.py holds both to it).
MAX_CONTACT_FORCE_N = 200.0  # far above any contact the task needs, inside a 6-axis wrist sensor's range
MAX_STEP_TRANSLATION_M = 0.05  # one target's step: a few cm
MAX_STEP_ROTATION_RAD = 0.5
PANDA_REACH_M = 0.855  # |x|, |y| of the flange from the base
PANDA_Z_RANGE_M = (-0.36, 1.19)
PANDA_MAX_SPEED_M_PER_S = 1.7  # Franka's Cartesian limits
PANDA_MAX_ANGULAR_SPEED_RAD_PER_S = 2.5
MAX_APPROACH_DEPTH_M = 0.02  # how far below the table a blade edge may be commanded ...
MAX_APPROACH_HEIGHT_M = 0.05  # ... or above it (an approach that stops short)
MAX_MPPI_SAMPLES = 65536  # K x T rollouts must fit in memory
MAX_MPPI_HORIZON = 50
MAX_TARE_SAMPLES = 10000
MAX_WRENCH_DECIMATION = 1000
INT32_MAX = 2**31 - 1  # every config integer fits the C++ bridge's int


def _within(section: str, obj, name: str, low: float, high: float, why: str) -> None:
    value = getattr(obj, name)
    if not low <= value <= high:
        raise ConfigError(f"{section}.{name}: must be within {low}..{high} ({why}), got {value}")


def _in_reach(section: str, name: str, corner) -> None:
    x, y, z = corner
    if max(abs(x), abs(y)) > PANDA_REACH_M or not PANDA_Z_RANGE_M[0] <= z <= PANDA_Z_RANGE_M[1]:
        raise ConfigError(f"{section}.{name}: {list(corner)} is outside the Panda's reach (|x|, |y| <= "
                          f"{PANDA_REACH_M} m, z in {list(PANDA_Z_RANGE_M)} m)")


def _port(section: str, obj, name: str) -> None:
    _within(section, obj, name, 1, 65535, "a port")


def _priority(section: str, value: int) -> None:
    if not 0 <= value <= 99:
        raise ConfigError(f"{section}.realtime_priority: must be 0 (default scheduler) or a SCHED_FIFO priority "
                          f"1-99, got {value}")


@dataclasses.dataclass(frozen=True)
class CellArmConfig:
    """The arm's Cartesian impedance: what the Panda's controller (firmware_bridge) and the twin's render, and what
    the runtime's wrench compensation divides by."""
    translational_stiffness_n_per_m: float
    rotational_stiffness_nm_per_rad: float

    def __post_init__(self):
        _positive("cell.arm", self, "translational_stiffness_n_per_m", "rotational_stiffness_nm_per_rad")

    def stiffness(self) -> tuple[float, ...]:
        """N/m x3, N*m/rad x3."""
        return (self.translational_stiffness_n_per_m,) * 3 + (self.rotational_stiffness_nm_per_rad,) * 3


@dataclasses.dataclass(frozen=True)
class CellConfig:
    """The physical cell, the same section on the twin and on hardware: each fact of it has this one home."""
    tool: ToolRef  # the held tool: a shipped spatula name or a spatula JSON file
    flange_to_tool_m: float  # F/T sensor stack height along the flange axis: the sensor origin and the tool mount
    table_height_m: float  # the table top, base frame
    arm: CellArmConfig

    def __post_init__(self):
        _positive("cell", self, "flange_to_tool_m")

    def sensor_in_ee_m(self) -> Vec3:
        """The F/T sensor origin in the EE (flange) frame; its axes are the EE's."""
        return (0.0, 0.0, self.flange_to_tool_m)


@dataclasses.dataclass(frozen=True)
class ArmSimConfig:
    """The twin's arm: a free-floating EE under Cartesian impedance control (cell.arm), like a Panda's."""
    damping_ratio: float  # 1 = critical
    ee_mass_kg: float  # apparent mass of the arm at the flange
    ee_inertia_kgm2: float  # apparent rotational inertia at the flange
    move_s: float  # one action's target is interpolated over this long
    settle_min_s: float
    settle_max_s: float
    settle_speed_m_per_s: float  # settled once the EE is slower than this ...
    settle_angular_speed_rad_per_s: float  # ... and turns slower than this
    start_tip_position_m: Vec3  # blade tip centre at reset, world frame
    start_blade_pitch_deg: float  # blade angle below the horizontal at reset

    def __post_init__(self):
        _positive("sim.arm", self, "damping_ratio", "ee_mass_kg", "ee_inertia_kgm2", "move_s", "settle_max_s",
                  "settle_speed_m_per_s", "settle_angular_speed_rad_per_s")


@dataclasses.dataclass(frozen=True)
class FtSimConfig:
    """The twin's 6-axis F/T sensor between flange and tool (cell.flange_to_tool_m), and its NetFT box emulation."""
    force_noise_n: float  # white noise standard deviation per axis
    torque_noise_nm: float
    force_bias_n: Vec3  # constant offset, sensor frame (what F/T calibration must find)
    torque_bias_nm: Vec3
    # The emulated box's calibration, reported on its configuration page (netftapi2.xml) as the real box does.
    counts_per_force: float  # NetFT counts per N
    counts_per_torque: float  # NetFT counts per N*m
    product_name: str
    rdt_rate_hz: float  # RDT records per second while streaming
    rdt_port: int  # UDP port the emulated box listens on, 127.0.0.1
    http_port: int  # TCP port of its configuration page, 127.0.0.1

    def __post_init__(self):
        _positive("sim.ft", self, "counts_per_force", "counts_per_torque", "rdt_rate_hz")
        _port("sim.ft", self, "rdt_port")
        _port("sim.ft", self, "http_port")
        if self.force_noise_n < 0 or self.torque_noise_nm < 0:
            raise ConfigError("sim.ft: noise must be >= 0")


@dataclasses.dataclass(frozen=True)
class DepthCameraConfig:
    """A ray-cast depth camera with a static pose; the twin's ground truth for camera calibration."""
    position_m: Vec3  # optical centre, world frame
    look_at_m: Vec3  # a world point on the optical axis (the image is upright: x right, y down)
    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    min_depth_m: float
    max_depth_m: float
    depth_noise_per_m: float  # depth standard deviation = this * depth^2 (stereo error grows with z^2)
    dropout_fraction: float  # fraction of valid pixels lost at random
    grazing_dropout_deg: float  # pixels whose surface is seen more obliquely than this are lost
    depth_unit_m: float  # depth quantisation step (0 = none)
    rate_hz: float  # clouds per second from ecs-sim

    def __post_init__(self):
        _positive("camera", self, "width_px", "height_px", "fx_px", "fy_px", "max_depth_m")
        if not 0 <= self.dropout_fraction < 1:
            raise ConfigError(f"camera.dropout_fraction: must be in [0, 1), got {self.dropout_fraction}")


@dataclasses.dataclass(frozen=True)
class TwinCameraConfig(DepthCameraConfig):
    answers_requests: bool  # a frame at the next tick for each camera_request_t (false: a camera that only streams)


@dataclasses.dataclass(frozen=True)
class Obstacle:
    name: str
    center_m: Vec3  # box centre, world frame
    size_m: Vec3  # full box size x, y, z


@dataclasses.dataclass(frozen=True)
class SceneLayoutConfig:
    """The twin's scrape scenes: a paste layer on the table (ecs_twin/material.py) and obstacles."""
    target_center_m: tuple[float, float]  # world x, y of the paste patch centre
    target_size_m: tuple[float, float]
    material_thickness_m: float
    material_density_kg_m3: float
    cutting_pressure_pa: float  # force per cross-section of paste the edge cuts off the table
    adhesion_n_per_m: float  # per metre of edge scraping the table clean (the paste-table bond's fracture energy)
    pile_friction: float  # of the cut-off paste pushed ahead of the blade
    pile_depth_m: float  # the cut-off paste heaps over this depth ahead of the edge
    lift_ratio: float  # upward force on the blade per unit of cutting force
    residue_m: float  # paste thinner than this is not counted in the footprint (the top-view mask's threshold)
    material_cell_m: float  # the paste's height grid
    material_margin_m: float  # the grid reaches this far beyond the patch: paste pushed further leaves the scene
    material_max_height_m: float  # the camera sees the paste up to this height (a taller pile is cut off)
    material_period_s: float  # the edge acts on the paste this often (its reaction is held in between)
    obstacle_centers_m: tuple[tuple[float, float], ...]  # world x, y; the boxes stand on the table
    obstacle_size_m: Vec3  # full box size x, y, z
    start_tip_position_m: Vec3  # blade tip centre at reset in the target scenes: behind the target, clear of it

    def __post_init__(self):
        _positive("sim.layout", self, "material_thickness_m", "material_density_kg_m3", "residue_m", "material_cell_m",
                  "material_max_height_m", "material_period_s", "pile_depth_m")
        for name in ("cutting_pressure_pa", "adhesion_n_per_m", "pile_friction", "lift_ratio", "material_margin_m"):
            if getattr(self, name) < 0:
                raise ConfigError(f"sim.layout.{name}: must be >= 0, got {getattr(self, name)}")
        if not all(v > 0 for v in (*self.target_size_m, *self.obstacle_size_m)):
            raise ConfigError("sim.layout: target_size_m and obstacle_size_m must be > 0 in every axis")

    def obstacles(self, table_height_m: float = 0.0) -> tuple[Obstacle, ...]:
        """The target_obstacles scene's boxes, standing on the table."""
        sx, sy, sz = self.obstacle_size_m
        return tuple(Obstacle(f"obstacle_{i}", (float(x), float(y), table_height_m + sz / 2), (sx, sy, sz))
                     for i, (x, y) in enumerate(self.obstacle_centers_m))


@dataclasses.dataclass(frozen=True)
class CalibrationSphereConfig:
    """The camera calibration target: a sphere on a rod from the flange (the twin's ground truth)."""
    radius_m: float
    offset_in_ee_m: Vec3  # sphere centre, EE frame: what camera calibration must find
    rod_radius_m: float
    start_ee_position_m: Vec3  # EE at reset with the sphere mounted (flange pointing down)

    def __post_init__(self):
        _positive("sim.calibration_sphere", self, "radius_m", "rod_radius_m")


@dataclasses.dataclass(frozen=True)
class SimConfig:
    timestep_s: float
    blade_damping_time_s: float  # hinge damping = stiffness * this (material loss)
    contact_timeconst_s: float  # MuJoCo contact solref time constant
    contact_dampratio: float  # MuJoCo contact solref damping ratio (> 1 damps stick-slip hopping of the tip)
    contact_tolerance_m: float  # a blade point within this of the table counts as touching
    tool: Literal["spatula", "sphere"]  # "sphere": the camera calibration target instead of cell.tool
    scene: SceneName
    seed: int
    realtime_factor: float  # twin time runs at most this multiple of wall time; 0: as fast as the lockstep allows
    clock_rate_hz: float  # twin_clock_t per simulated second; holders step the twin one such period at a time
    liveness_timeout_s: float  # wall time a process the twin waits on is silent and not running -> it is gone
    busy_timeout_s: float  # wall time such a process is silent while running -> it is hung
    start_held: bool  # time stands at 0 until the job's owner holds the clock (the launcher sets it: seeded runs)
    arm: ArmSimConfig
    ft: FtSimConfig
    camera: TwinCameraConfig
    scanner: DepthCameraConfig
    layout: SceneLayoutConfig
    calibration_sphere: CalibrationSphereConfig

    def __post_init__(self):
        _positive("sim", self, "timestep_s", "contact_timeconst_s", "contact_tolerance_m", "clock_rate_hz",
                  "liveness_timeout_s")
        if not self.busy_timeout_s >= self.liveness_timeout_s:
            raise ConfigError(f"sim.busy_timeout_s: must be >= sim.liveness_timeout_s ({self.liveness_timeout_s}), "
                              f"got {self.busy_timeout_s}")
        if not self.realtime_factor >= 0:
            raise ConfigError(f"sim.realtime_factor: must be >= 0 (0: as fast as the lockstep allows), got "
                              f"{self.realtime_factor}")
        if self.clock_rate_hz > 1000.0 or abs(1000.0 / self.clock_rate_hz - round(1000.0 / self.clock_rate_hz)) > 1e-9:
            raise ConfigError(f"sim.clock_rate_hz: must divide the 1 kHz control tick (1000, 500, 250, 200, ...), "
                              f"got {self.clock_rate_hz}")
        if self.contact_timeconst_s < 2 * self.timestep_s:
            raise ConfigError("sim.contact_timeconst_s: must be >= 2 * sim.timestep_s")


@dataclasses.dataclass(frozen=True)
class NetFtConfig:
    """The ATI NetFT box. Its calibration (counts per unit) is the box's: the bridge reads it from the box's
    configuration page at start. Set both counts_per_* only to override a box that does not serve the page; where
    the box does serve it, a different value is a fault."""
    host: str
    port: int  # RDT, UDP
    http_port: int  # its configuration page, TCP (80 on the real box)
    calibration_timeout_s: float  # how long the bridge asks for the page at start (the box may still be booting)
    silence_timeout_s: float
    counts_per_force: float | None = None  # counts per N
    counts_per_torque: float | None = None  # counts per N*m

    def __post_init__(self):
        _positive("bridge.netft", self, "port", "http_port", "calibration_timeout_s", "silence_timeout_s")
        _port("bridge.netft", self, "port")
        _port("bridge.netft", self, "http_port")
        if (self.counts_per_force is None) != (self.counts_per_torque is None):
            raise ConfigError("bridge.netft: set both counts_per_force and counts_per_torque, or neither (the box "
                              "reports both)")
        if self.counts_per_force is not None:
            _positive("bridge.netft", self, "counts_per_force", "counts_per_torque")


@dataclasses.dataclass(frozen=True)
class GuardConfig:
    max_command_age_s: float
    expire_s: float
    max_step_translation_m: float
    max_step_rotation_rad: float
    workspace_min_m: Vec3
    workspace_max_m: Vec3
    max_force_n: float

    def __post_init__(self):
        _positive("bridge.guard", self, "max_command_age_s", "expire_s", "max_step_translation_m",
                  "max_step_rotation_rad", "max_force_n")
        if any(lo >= hi for lo, hi in zip(self.workspace_min_m, self.workspace_max_m)):
            raise ConfigError("bridge.guard.workspace_min_m: must be below workspace_max_m")
        _within("bridge.guard", self, "max_force_n", 0, MAX_CONTACT_FORCE_N, "N")
        _within("bridge.guard", self, "max_step_translation_m", 0, MAX_STEP_TRANSLATION_M, "m per target")
        _within("bridge.guard", self, "max_step_rotation_rad", 0, MAX_STEP_ROTATION_RAD, "rad per target")
        _in_reach("bridge.guard", "workspace_min_m", self.workspace_min_m)
        _in_reach("bridge.guard", "workspace_max_m", self.workspace_max_m)


@dataclasses.dataclass(frozen=True)
class MotionConfig:
    max_speed_m_per_s: float
    max_angular_speed_rad_per_s: float

    def __post_init__(self):
        _positive("bridge.motion", self, "max_speed_m_per_s", "max_angular_speed_rad_per_s")
        _within("bridge.motion", self, "max_speed_m_per_s", 0, PANDA_MAX_SPEED_M_PER_S, "the Panda's limit")
        _within("bridge.motion", self, "max_angular_speed_rad_per_s", 0, PANDA_MAX_ANGULAR_SPEED_RAD_PER_S,
                "the Panda's limit")


@dataclasses.dataclass(frozen=True)
class FrankaConfig:
    """The Panda's reflexes and link limit (its impedance is cell.arm)."""
    collision_torque_threshold_nm: float
    collision_force_threshold_n: float
    arm_link_timeout_s: float  # wall time without a robot state from libfranka -> latched fault
    # libfranka's RealtimeConfig: "enforce" (a real-time kernel is required; the real cell) or "ignore" (libfranka's
    # FCI mock in the tests, a non-RT development machine). libfranka 0.9.2 reads /sys/kernel/realtime into an
    # uninitialised bool when the file is missing, so "enforce" off an RT kernel is undefined, not refused.
    realtime_config: Literal["enforce", "ignore"]

    def __post_init__(self):
        _positive("bridge.franka", self, "collision_torque_threshold_nm", "collision_force_threshold_n", "arm_link_timeout_s")


@dataclasses.dataclass(frozen=True)
class BridgeConfig:
    """firmware_bridge's section, handed to it as flags by ecs-bridge (ecs_runtime/bridge_process.py)."""
    backend: Literal["twin", "franka"]
    robot_ip: str
    control_rate_hz: float
    state_rate_hz: float
    heartbeat_rate_hz: float
    twin_link_timeout_s: float  # twin backend: wall time ecs-sim is silent and not running -> the twin is gone
    twin_busy_timeout_s: float  # twin backend: wall time ecs-sim is silent while running -> it is hung
    wrench_decimation: int
    tare_samples: int
    realtime_priority: int  # franka backend: SCHED_FIFO priority of the control loop, 1-99; 0: default scheduler
    auth_key_file: ConfigPath  # key for the HMAC on targets and requests (auth.py); "": the launcher makes one per stack
    netft: NetFtConfig
    guard: GuardConfig
    motion: MotionConfig
    franka: FrankaConfig

    def __post_init__(self):
        if not self.twin_busy_timeout_s >= self.twin_link_timeout_s:
            raise ConfigError(f"bridge.twin_busy_timeout_s: must be >= bridge.twin_link_timeout_s "
                              f"({self.twin_link_timeout_s}), got {self.twin_busy_timeout_s}")
        _positive("bridge", self, "control_rate_hz", "heartbeat_rate_hz", "twin_link_timeout_s",
                  "wrench_decimation", "tare_samples")
        _within("bridge", self, "wrench_decimation", 1, MAX_WRENCH_DECIMATION, "records")
        _within("bridge", self, "tare_samples", 1, MAX_TARE_SAMPLES, "records")
        if self.state_rate_hz < 100:
            raise ConfigError(f"bridge.state_rate_hz: must be >= 100, got {self.state_rate_hz}")
        _priority("bridge", self.realtime_priority)


@dataclasses.dataclass(frozen=True)
class FtNodeConfig:
    """ecs-ft: raw wrench -> filtered, gravity-compensated wrench (see ecs_runtime/ft_filter.py for the tuning)."""
    publish_rate_hz: float
    measurement_std_force_n: float  # sensor noise, per axis
    measurement_std_torque_nm: float
    process_std_force_n: float  # random-walk step per sample; 0.16 x measurement gives ~3.5x less noise, ~6 ms
    process_std_torque_nm: float
    spike_gate_sigma: float
    spike_max_consecutive: int
    robot_state_timeout_s: float  # no EE orientation this recent -> no compensated output

    def __post_init__(self):
        _positive("ft_node", self, "publish_rate_hz", "measurement_std_force_n", "measurement_std_torque_nm",
                  "process_std_force_n", "process_std_torque_nm", "spike_gate_sigma", "spike_max_consecutive",
                  "robot_state_timeout_s")


@dataclasses.dataclass(frozen=True)
class CalibrationFilesConfig:
    """Calibration files. Made by `ecs-calibrate ft` and `ecs-calibrate camera`."""
    ft_file: ConfigPath
    camera_file: ConfigPath


@dataclasses.dataclass(frozen=True)
class CalibrateConfig:
    """The install-time procedures."""
    settle_s: float  # wait after each pose before averaging
    ft_samples_per_pose: int
    ft_poses_deg: tuple[tuple[float, float, float], ...]  # EE rotation vectors (deg) about the start pose, base frame
    ft_center_m: Vec3  # EE position for the F/T poses (tool in the air)
    camera_clouds_per_pose: int
    sphere_radius_m: float  # the calibration sphere on the flange
    camera_positions_m: tuple[Vec3, ...]  # EE positions for the camera poses, base frame
    camera_rotations_deg: tuple[Vec3, ...]  # EE rotation vectors (deg) cycled over the positions
    camera_max_residual_m: float
    camera_max_condition: float
    ft_max_condition: float

    def __post_init__(self):
        _positive("calibrate", self, "settle_s", "ft_samples_per_pose", "camera_clouds_per_pose", "sphere_radius_m",
                  "camera_max_residual_m", "camera_max_condition", "ft_max_condition")


@dataclasses.dataclass(frozen=True)
class CameraNodeConfig:
    """ecs-camera: a RealSense D435 through pyrealsense2 (the [camera] extra)."""
    rate_hz: float
    width_px: int
    height_px: int
    fps: int
    decimation: int  # keep every n-th pixel in both directions
    roi_min_m: Vec3  # crop box in the camera frame
    roi_max_m: Vec3

    def __post_init__(self):
        _positive("camera_node", self, "rate_hz", "width_px", "height_px", "fps", "decimation")


@dataclasses.dataclass(frozen=True)
class ToolFamilyConfig:
    """Generated training tools (tools/make_tool_family.py -> ecs_train/family/): uniform draws in these
    ranges, so the model has to read the tool's shape from the cloud instead of memorising three tools. A draw too
    near the held-out spatula is redrawn, so that tool stays unseen."""
    count: int
    seed: int
    width_m: Range
    length_m: Range
    bend_deg: Range
    handle_length_m: Range
    thickness_m: Range
    bend_rigidity_n_m: Range  # E * t^3: the thickness and this give the Young's modulus
    density_kg_m3: Range
    handle_mass_kg: Range
    friction: Range
    rows_from_length_m: float  # blades at least this long get 5 cells along the length, shorter ones 4
    exclude_scale: tuple[float, float, float, float]  # width m, length m, bend deg, handle m: one unit of distance
    exclude_min_distance: float  # in those units, from the held-out spatula

    def __post_init__(self):
        _positive("collect.family", self, "exclude_min_distance", "rows_from_length_m")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.type == "Range" and not (0.0 <= value[0] <= value[1]):
                raise ConfigError(f"collect.family.{f.name}: expected 0 <= low <= high, got {list(value)}")


@dataclasses.dataclass(frozen=True)
class CollectConfig:
    """Self-supervised data collection on the twin (tools/collect.py)."""
    out_dir: str  # relative to the repository root (or absolute)
    spatulas: tuple[str, ...]
    trajectories_per_spatula: int
    family_trajectories_per_spatula: int  # on each generated tool of ecs_train/family/ (0: none)
    family: ToolFamilyConfig
    heldout_spatula: str
    heldout_trajectories: int
    actions_per_trajectory: int
    workers: int
    max_translation_m: Vec3  # per-axis bound of a random action, EE frame
    max_rotation_deg: Vec3
    contact_force_n: float  # below this |F| the heuristic presses down ...
    press_step_m: float  # ... by this much, along world -z
    max_force_n: float  # above this it lifts
    max_drift_m: float  # pulled back toward the start when the EE wanders further (table plane)
    max_tilt_deg: float  # pulled back toward the start orientation beyond this
    start_offset_m: Vec3  # random start offset bound (x, y, z) around the twin's start pose
    start_rotation_deg: Vec3  # random start rotation bound (roll about the blade, pitch, yaw)

    def __post_init__(self):
        _positive("collect", self, "trajectories_per_spatula", "actions_per_trajectory", "workers",
                  "contact_force_n", "press_step_m", "max_force_n", "max_drift_m", "max_tilt_deg")


@dataclasses.dataclass(frozen=True)
class CloudConfig:
    """Camera cloud -> model input, shared by the data set and the runtime (ecs_runtime/perception/cloud.py)."""
    box_min_m: Vec3  # crop box in the EE frame (the paper: ~0.5 m^3 around the EE; ours is tighter, see twin.toml)
    box_max_m: Vec3
    voxel_m: float  # voxel downsampling first ...
    num_points: int  # ... then farthest-point sampling to exactly this many (P)


@dataclasses.dataclass(frozen=True)
class LabelerConfig:
    """Self-supervised contact labels from a scan (ecs_runtime/perception/labeler.py, paper Sec. 3.3): the data
    set's labels and the runtime's measured contact are the same labeler, so a run is scored by the contact the model
    was trained to predict. Heights are above the table (cell.table_height_m)."""
    min_height_m: float  # scan points kept from just above the table (not the table itself) ...
    max_height_m: float  # ... up to this height: the part of the tool at the table
    radius_m: float  # and within this distance of the EE in the table plane
    cluster_eps_m: float  # DBSCAN neighbourhood; the largest cluster is the tool, the rest speckle
    cluster_min_points: int  # DBSCAN core points
    min_cluster_points: int  # a smaller tool cluster is no contact
    min_force_n: float  # binary contact also needs |F| above this (~3 sigma of the filtered, compensated |F|)
    edge_band_m: float  # "touching": the cluster's lowest layer this thick is the contact edge
    # The scan region: around the unbent blade's lowest roi_band_m, widened by roi_margin_m for the blade's bending,
    # from just above the table up to roi_height_m. Scanner time grows with the rays cast.
    roi_band_m: float
    roi_margin_m: float
    roi_height_m: float

    def __post_init__(self):
        _positive("dataset.labeler", self, "min_height_m", "max_height_m", "radius_m", "cluster_eps_m",
                  "cluster_min_points", "min_cluster_points", "edge_band_m", "roi_band_m", "roi_margin_m",
                  "roi_height_m")
        if not self.min_height_m < self.max_height_m:
            raise ConfigError(f"dataset.labeler: min_height_m ({self.min_height_m}) must be below max_height_m "
                              f"({self.max_height_m})")
        if self.min_force_n < 0:
            raise ConfigError(f"dataset.labeler: min_force_n must be >= 0, got {self.min_force_n}")


@dataclasses.dataclass(frozen=True)
class DatasetConfig:
    raw_dir: str  # logs from tools/collect.py (relative to the repository root, or absolute)
    out_dir: str
    horizon: int  # T: examples are T + 1 steps
    split: tuple[float, float, float]  # train / val / test, by trajectory
    workers: int
    cloud: CloudConfig
    labeler: LabelerConfig

    def __post_init__(self):
        _positive("dataset", self, "horizon", "workers")
        if abs(sum(self.split) - 1.0) > 1e-9:
            raise ConfigError(f"dataset.split: must sum to 1, got {self.split}")


@dataclasses.dataclass(frozen=True)
class MppiConfig:
    """MPPI over EE pose deltas (paper Sec. 3.3; pytorch_mppi's update)."""
    num_samples: int  # K
    horizon: int  # T: must have a rollout graph in the model
    iterations: int  # MPPI updates per executed action
    temperature: float  # lambda of the exponential weights, in cost units
    noise_sigma: Vec6  # sampling std per component: m, m, m, rad, rad, rad
    action_max: Vec6  # |a_i| bound per component, applied to every sample
    control_cost_weight: float  # cost units per (a / noise_sigma)^2, summed over the sequence; 0 = none
    # rho of AR(1) noise along the horizon (eps_t = rho eps_t-1 + sqrt(1 - rho^2) n_t, same marginal std): a sample
    # keeps turning the same way over its steps; 0 = white noise, the paper's
    noise_correlation: float
    # A stalled goal: when the tracked goal line has not advanced for stall_actions actions (0: never, the paper's),
    # the next plans sample stall_sigma_scale x noise_sigma (from a cold start when > 1) and weigh their samples at
    # stall_temperature (0: temperature), until it advances
    stall_actions: int
    stall_sigma_scale: float
    stall_temperature: float
    # The point the sampled actions turn about and whose motion their translation is: "ee", the EE frame's origin
    # (the paper's, and the model's action); "contact", the contact the model sees now (its line's midpoint), so a
    # sample that turns the blade turns it in place; noise, bounds and control cost apply there
    pivot: Literal["ee", "contact"]
    seed: int

    def __post_init__(self):
        _positive("runtime.mppi", self, "num_samples", "horizon", "iterations", "temperature")
        _within("runtime.mppi", self, "num_samples", 1, MAX_MPPI_SAMPLES, "samples must fit in memory")
        _within("runtime.mppi", self, "horizon", 1, MAX_MPPI_HORIZON, "steps")
        if min(self.noise_sigma) <= 0 or min(self.action_max) <= 0:
            raise ConfigError("runtime.mppi: noise_sigma and action_max must be > 0")
        if self.stall_actions < 0 or self.stall_sigma_scale < 1.0 or self.stall_temperature < 0.0:
            raise ConfigError(f"runtime.mppi: stall_actions must be >= 0, stall_sigma_scale >= 1 and stall_temperature "
                              f">= 0, got {self.stall_actions}, {self.stall_sigma_scale}, {self.stall_temperature}")
        if not 0.0 <= self.noise_correlation < 1.0:
            raise ConfigError(f"runtime.mppi: noise_correlation must be in [0, 1), got {self.noise_correlation}")


@dataclasses.dataclass(frozen=True)
class CostConfig:
    """Eq. 3: sum over the horizon of d(predicted line, goal) + phi * (psi - p) where p < psi; plus, when
    length_weight > 0, length_weight * |length(predicted line) - length(goal)| per step (0: Eq. 3, the paper's); plus,
    for a goal with a normal force, force_weight_m_per_n * |predicted normal force - the goal's| per step."""
    psi: float  # paper: 0.45
    phi: float  # paper: 0.05
    length_weight: float
    force_weight_m_per_n: float

    def __post_init__(self):
        for key in ("length_weight", "force_weight_m_per_n"):
            if getattr(self, key) < 0:
                raise ConfigError(f"runtime.cost: {key} must be >= 0, got {getattr(self, key)}")


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    kind: Literal["onnx", "rigid"]
    onnx_dir: ConfigPath  # exported model (metadata.json + graphs)
    threads: int  # onnxruntime intra-op threads; 0 = its default
    planner_graph: bool  # MPPI's samples through the model's planner graph (no wrench head, its checked precision)
    rigid_point_spacing_m: float  # the rigid baseline's sampling of the blade
    # "approach": the learned line is moved onto the tool's geometry where the approach pressed the blade flat
    # (ecs_runtime/model/anchor.py); "none": the model's line as it is (the paper's)
    line_anchor: Literal["none", "approach"]
    line_anchor_max_m: float  # a larger disagreement there refuses the run: wrong spatula file or model
    line_within_blade: bool  # every endpoint the model gives held within the blade's width (anchor.py)

    def __post_init__(self):
        _positive("runtime.model", self, "rigid_point_spacing_m", "line_anchor_max_m")


@dataclasses.dataclass(frozen=True)
class RuntimeConfig:
    out_dir: str  # each run writes runs/<stamp>-<goal>/ here (relative to the working directory)
    max_steps: int  # actions before giving up on a goal
    max_steps_without_contact: int  # N: the measured contact lost this many actions in a row ...
    # ... presses the blade back onto the table (as the approach does: the unbent blade's lowest point
    # approach_depth_m below the plane, straight down) up to this many times in a run, then stops the run; 0: stops
    contact_recoveries: int
    contact_recovery_max_m: float  # a press that needs to move the arm further down than this stops the run instead
    max_cloud_age_s: float  # inputs older than this at planning time stop the run
    max_wrench_age_s: float
    max_state_age_s: float
    step_timeout_s: float  # target sent -> reached and settled
    settle_speed_m_per_s: float  # settled = EE speed below this ...
    # ... and, when > 0, the model's last 4 filtered forces since then within this band of each other (per axis) ...
    settle_force_band_n: float
    settle_s: float  # ... and at least this long after the speed criterion held
    contact_force_n: float  # measured contact by F/T when the scanner is not used
    approach_height_m: float  # start above the first goal line by this much ...
    approach_depth_m: float  # ... then press the blade edge this far below the table plane (commanded)
    approach_pitch_deg: float  # blade pitch to the table while approaching
    wrench_compensation: bool  # compose the predicted wrench change / stiffness with the action (paper Sec. 4)
    measure_with_scanner: bool  # realized contact lines from the scanner + labeler (twin and lab); else none
    scanner_timeout_s: float
    goal_workspace_min_m: Vec3  # where goal lines may lie, base frame
    goal_workspace_max_m: Vec3
    goal_table_tolerance_m: float
    goal_min_line_length_m: float
    # A goal's lines must be ones the tool's straight edge can make (ecs_runtime/planning/reachability.py).
    goal_edge_tolerance_m: float  # a line this much longer than the edge still fits; this close to its width: full
    goal_corner_max_tilt_deg: float  # the most a corner contact tilts the blade, so how high its raised side rises
    goal_obstacle_clearance_m: float  # the edge keeps this far from an obstacle, beside it and above it
    # A goal line counts as reached when the line "predicted" for after the next action is within its epsilon (the
    # paper's), or when the "current" line, encoded from the state after the actions so far, is (the last line:
    # the prediction once the current line is within epsilon too)
    goal_advance: Literal["predicted", "current"]
    # The planner tracks the goal with lines interpolated so that consecutive ones are at most this far apart
    # (cost.resample_goals; 0: the file's lines alone, the paper's)
    goal_spacing_m: float
    mppi: MppiConfig
    cost: CostConfig
    model: ModelConfig

    def __post_init__(self):
        _positive("runtime", self, "max_steps", "max_steps_without_contact", "max_cloud_age_s", "max_wrench_age_s",
                  "max_state_age_s", "step_timeout_s", "settle_speed_m_per_s", "scanner_timeout_s",
                  "goal_corner_max_tilt_deg")
        if not self.goal_corner_max_tilt_deg < 90.0:
            raise ConfigError(f"runtime.goal_corner_max_tilt_deg: must be < 90, got {self.goal_corner_max_tilt_deg}")
        for name in ("settle_s", "settle_force_band_n", "goal_edge_tolerance_m", "goal_obstacle_clearance_m",
                     "goal_spacing_m", "contact_recoveries"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"runtime.{name}: must be >= 0, got {getattr(self, name)}")
        _within("runtime", self, "approach_depth_m", -MAX_APPROACH_HEIGHT_M, MAX_APPROACH_DEPTH_M,
                "m below the table; negative: above it")
        _within("runtime", self, "contact_recovery_max_m", 0.0, MAX_APPROACH_DEPTH_M + MAX_APPROACH_HEIGHT_M,
                "a press is at most an approach's press from its height")


@dataclasses.dataclass(frozen=True)
class EcsConfig:
    # "twin": the MuJoCo cell stands in for the hardware; "hardware": a real Panda, NetFT and camera.
    target: Literal["twin", "hardware"]
    lcm: LcmConfig
    heartbeat: HeartbeatConfig
    cell: CellConfig
    bridge: BridgeConfig
    ft_node: FtNodeConfig
    calibration: CalibrationFilesConfig
    calibrate: CalibrateConfig
    camera_node: CameraNodeConfig
    dataset: DatasetConfig
    runtime: RuntimeConfig
    # The twin's own sections: required on the twin, absent on hardware, so the real cell reads nothing of the twin.
    sim: SimConfig | None = None
    collect: CollectConfig | None = None

    def __post_init__(self):
        check_twin_sections(self.target, {name for name in TWIN_SECTIONS if getattr(self, name) is not None})


TWIN_SECTIONS = ("sim", "collect")


def check_twin_sections(target, present) -> None:
    for name in TWIN_SECTIONS:
        if target == "twin" and name not in present:
            raise ConfigError(f"missing key '{name}' (the twin's section; target = \"twin\")")
        if target == "hardware" and name in present:
            raise ConfigError(f"unexpected section '{name}' in a hardware config: the real cell reads nothing of "
                              f"the twin's")


# --------------------------------------------------------------------------------------------------------------------
# Loading.


def default_config_path() -> Path:
    return Path(str(resources.files("ecs_runtime") / "configs" / DEFAULT_CONFIG_NAME))


def read_toml(path: Path, _seen: tuple[Path, ...] = ()) -> dict:
    """Reads a TOML file and resolves its `extends` chain."""
    path = Path(path).resolve()
    if path in _seen:
        raise ConfigError(f"config {path}: `extends` loops back to itself")
    try:
        data = _tag_strings(tomllib.loads(read_text(path, "config")), path.parent)
    except InputFileError as exc:
        raise ConfigError(f"config file not found: {path}" if exc.not_found else str(exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config {path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"config {path}: not valid TOML: nested too deeply") from None
    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"config {path}: `extends` must be a file name")
    return merge(read_toml(path.parent / base, _seen + (path,)), data)


def merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for key, value in top.items():
        out[key] = merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def parse_override(text: str) -> tuple[list[str], Any, str]:
    """'a.b=1.5' -> (['a', 'b'], 1.5, raw). Values are TOML ('true', '2', '[1, 2]', '"s"'); bare words are strings."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {text!r}: expected key=value")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.split("."), value, raw


def apply_override(data: dict, path: list[str], value: Any) -> None:
    node = data
    for part in path[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{'.'.join(path)}: {part!r} is a value, not a section")
        node = child
    node[path[-1]] = value


# Overrides that differ between stacks of one config (their bus, ports and key, and the start rule the launcher sets):
# not part of what a stack is configured to do.
STACK_KEYS = ("lcm.url", "sim.ft.rdt_port", "sim.ft.http_port", "bridge.netft.port", "bridge.netft.http_port",
              "bridge.auth_key_file", "sim.start_held")
# Sections only a job reads (the runtime, a calibration, collection): not what the stack's processes do.
JOB_SECTIONS = ("runtime.", "calibrate.", "collect.", "dataset.")


def config_chain(path: Path) -> list[Path]:
    """The file and every file it `extends`, top first."""
    out, path = [], Path(path).resolve()
    while path not in out:
        out.append(path)
        try:
            base = tomllib.loads(read_text(path, "config")).get("extends")
        except (InputFileError, tomllib.TOMLDecodeError, RecursionError):
            break
        if not isinstance(base, str):
            break
        path = (path.parent / base).resolve()
    return out


def config_fingerprint(path: Path | None, overrides: Sequence[str] = ()) -> str:
    """SHA-256 (hex) of what a process is configured to do: every file of the config's `extends` chain (top first,
    each followed by a NUL) and each override but the stack's own (STACK_KEYS) and the job's (JOB_SECTIONS), one
    per line. firmware_bridge
    computes the same (ConfigFingerprint); a job attaching to a stack compares them in the heartbeats."""
    digest = hashlib.sha256()
    for file in config_chain(path or default_config_path()):
        try:
            digest.update(file.read_bytes())
        except OSError:
            pass
        digest.update(b"\0")
    for text in overrides:
        key = text.split("=", 1)[0].strip()
        if key not in STACK_KEYS and not key.startswith(JOB_SECTIONS):
            digest.update(text.encode() + b"\n")
    return digest.hexdigest()


def load_config(cls: type[T], path: Path | None = None, overrides: Sequence[str] = ()) -> T:
    data = read_toml(path or default_config_path())
    for text in overrides:
        key_path, value, _ = parse_override(text)
        apply_override(data, key_path, value)
    if cls is EcsConfig and data.get("target") == "hardware":  # named as a twin key, not as a half-built section
        check_twin_sections("hardware", set(data))
    return build(cls, data, "")


def build(cls: type[T], data: Any, prefix: str) -> T:
    """Builds dataclass `cls` from nested dicts, checking every key and type."""
    where = prefix.rstrip(".") or "config"
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a section (table), got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"unknown key '{prefix}{unknown[0]}'")
    values = {}
    for name, field in fields.items():
        key = prefix + name
        if name not in data:
            if field.default is not dataclasses.MISSING:
                continue
            if field.default_factory is not dataclasses.MISSING:
                continue
            raise ConfigError(f"missing key '{key}'")
        values[name] = convert(hints[name], data[name], key)
    try:
        return cls(**values)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def convert(tp: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, key + ".")
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(f"bad value for '{key}': {value!r}, expected one of {', '.join(map(repr, choices))}")
        return str(value) if isinstance(value, str) else value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None or (isinstance(value, str) and value.lower() == "none"):
            if type(None) in args:
                return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return convert(arg, value, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"bad value for '{key}': {value!r}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"bad value for '{key}': {value!r}, expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(convert(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"bad value for '{key}': expected {len(args)} items, got {len(value)}")
        return tuple(convert(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"bad value for '{key}': {value!r}, expected true or false")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            if not -INT32_MAX - 1 <= value <= INT32_MAX:
                raise ConfigError(f"bad value for '{key}': {value}, outside a 32-bit integer")
            return value
        raise ConfigError(f"bad value for '{key}': {value!r}, expected an integer")
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
            return float(value)
        raise ConfigError(f"bad value for '{key}': {value!r}, expected a finite number")
    if tp in (str, ConfigPath, ToolRef):
        if not isinstance(value, str):
            raise ConfigError(f"bad value for '{key}': {value!r}, expected a string")
        if tp is ConfigPath or (tp is ToolRef and (value.endswith(".json") or "/" in value)):
            return _absolute(value)
        return str(value)
    raise ConfigError(f"'{key}': unsupported config type {tp!r}")  # a schema bug, caught by test_config


# --------------------------------------------------------------------------------------------------------------------
# Command-line glue shared by every process.


def add_config_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None,
                        help=f"TOML config file (default: the packaged {DEFAULT_CONFIG_NAME}, which targets the twin)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override one config value, e.g. --set lcm.url=memq:// (repeatable)")


def config_from_args(args: argparse.Namespace, cls: type[T] = EcsConfig, prog: str = "ecs") -> T:
    """Loads the config named by --config/--set; on error prints one line naming the key and exits 2."""
    try:
        return load_config(cls, args.config, args.overrides)
    except ConfigError as exc:
        print(f"{prog}: config error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
