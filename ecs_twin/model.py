"""MJCF for the cell: table (top at z = 0 in the world = robot base frame), a free-floating EE with an F/T sensor
site between flange and tool, a hinge-grid compliant spatula, and the scene's target material and obstacles.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ecs_runtime import se3
from ecs_runtime.config import SCENES
from ecs_runtime.spatula import Spatula, blade_frame_in_tool

TABLE_TOP_Z_M = 0.0  # the table surface, world frame
# MuJoCo takes the larger friction of a geom pair, so the table's is low and the spatula file's value governs.
TABLE_FRICTION = 0.1

# Collision filtering: tool geoms never collide with each other; everything else collides with the tool.
TOOL_BITS = 'contype="1" conaffinity="0"'
WORLD_BITS = 'contype="0" conaffinity="1"'
PIECE_BITS = 'contype="1" conaffinity="1"'


@dataclasses.dataclass(frozen=True)
class SceneLayout:
    """Where the scrape target and obstacles sit (world frame, on the table)."""
    target_center_m: tuple[float, float]
    target_size_m: tuple[float, float]  # footprint of the material patch, x and y
    piece_size_m: float  # edge of one material cube
    piece_density_kg_m3: float
    obstacle_size_m: tuple[float, float, float]  # full box size x, y, z
    obstacle_gap_m: float  # free corridor between the two obstacles, centred on the target's y


def _f(values) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def blade_cell_names(spatula: Spatula) -> list[str]:
    half = spatula.blade_cols // 2
    return [f"blade_{r}_{c}" for r in range(spatula.blade_rows) for c in range(-half, half + 1)]


def _blade_xml(spatula: Spatula, damping_time_s: float) -> str:
    dl, dw, t = spatula.cell_length_m, spatula.cell_width_m, spatula.thickness_m
    cell_mass = spatula.blade_mass_kg / (spatula.blade_rows * spatula.blade_cols)
    half = spatula.blade_cols // 2
    kb, kt, kc = (spatula.bend_stiffness_nm_per_rad, spatula.twist_stiffness_nm_per_rad,
                  spatula.cross_stiffness_nm_per_rad)

    def joint(name, axis, pos, k):
        return (f'<joint name="{name}" type="hinge" axis="{axis}" pos="{_f(pos)}" stiffness="{k:.9g}" '
                f'damping="{k * damping_time_s:.9g}" springref="0"/>')

    def cell_geom(r, c):
        return (f'<geom name="blade_{r}_{c}" type="box" size="{_f([dl / 2, dw / 2, t / 2])}" pos="{_f([dl / 2, 0, 0])}"'
                f' mass="{cell_mass:.9g}" friction="{spatula.friction:.6g} 0.005 0.0001" {TOOL_BITS} group="1"/>')

    def wing(r, c, sign):
        """Cell (r, c) hanging off its neighbour towards the spine, by a hinge along the seam (x)."""
        inner = "" if abs(c) == half else wing(r, c + sign, sign)
        return (f'<body name="cell_{r}_{c}" pos="{_f([0, sign * dw, 0])}">'
                f'{joint(f"cross_{r}_{c}", "1 0 0", [0, -sign * dw / 2, 0], kc)}{cell_geom(r, c)}{inner}</body>')

    def row(r):
        inner = row(r + 1) if r + 1 < spatula.blade_rows else ""
        wings = (wing(r, 1, +1) + wing(r, -1, -1)) if half else ""
        return (f'<body name="cell_{r}_0" pos="{_f([dl if r else 0.0, 0, 0])}">'
                f'{joint(f"bend_{r}", "0 1 0", [0, 0, 0], kb)}{joint(f"twist_{r}", "1 0 0", [0, 0, 0], kt)}'
                f'{cell_geom(r, 0)}{wings}{inner}</body>')

    T = blade_frame_in_tool(spatula)
    pos, quat = se3.pose_to_pq(T)
    return f'<body name="blade_root" pos="{_f(pos)}" quat="{_f(quat)}">{row(0)}</body>'


def _scene_xml(scene: str, layout: SceneLayout) -> str:
    if scene == "empty":
        return ""
    cx, cy = layout.target_center_m
    sx, sy = layout.target_size_m
    a = layout.piece_size_m
    nx, ny = max(1, int(round(sx / a))), max(1, int(round(sy / a)))
    pieces = []
    for i in range(nx):
        for j in range(ny):
            x = cx - sx / 2 + (i + 0.5) * sx / nx
            y = cy - sy / 2 + (j + 0.5) * sy / ny
            pieces.append(
                f'<body name="piece_{i}_{j}" pos="{_f([x, y, TABLE_TOP_Z_M + a / 2])}"><freejoint/>'
                f'<geom name="piece_{i}_{j}" type="box" size="{_f([a / 2 * 0.98] * 3)}" '
                f'density="{layout.piece_density_kg_m3:.6g}" friction="0.8 0.005 0.0001" {PIECE_BITS} group="2"/></body>')
    xml = "".join(pieces)
    if scene == "target_obstacles":
        ox, oy, oz = layout.obstacle_size_m
        for sign in (+1, -1):
            y = cy + sign * (layout.obstacle_gap_m / 2 + oy / 2)
            xml += (f'<geom name="obstacle_{"left" if sign > 0 else "right"}" type="box" '
                    f'size="{_f([ox / 2, oy / 2, oz / 2])}" pos="{_f([cx, y, TABLE_TOP_Z_M + oz / 2])}" '
                    f'{WORLD_BITS} group="0" rgba="0.8 0.2 0.2 1"/>')
    return xml


@dataclasses.dataclass(frozen=True)
class CalibrationSphere:
    radius_m: float
    offset_in_ee_m: tuple[float, float, float]
    rod_radius_m: float
    mass_kg: float = 0.15


def _sphere_tool_xml(sphere: CalibrationSphere, ft_offset_m: float) -> str:
    """The camera calibration target in place of the spatula: a rod from the sensor's tool face to a sphere."""
    c = np.asarray(sphere.offset_in_ee_m, float) - [0.0, 0.0, ft_offset_m]  # in the tool body frame
    return (f'<geom name="calib_rod" type="capsule" fromto="0 0 0 {_f(c)}" size="{sphere.rod_radius_m:.6g}" '
            f'mass="0.02" {TOOL_BITS} group="1"/>'
            f'<geom name="calib_sphere" type="sphere" pos="{_f(c)}" size="{sphere.radius_m:.6g}" '
            f'mass="{sphere.mass_kg:.6g}" {TOOL_BITS} group="1"/>')


def build_mjcf(spatula: Spatula, scene: str, layout: SceneLayout, *, timestep_s: float, ee_mass_kg: float,
               ee_inertia_kgm2: float, ft_offset_m: float, damping_time_s: float,
               contact_solref: tuple[float, float], sphere: CalibrationSphere | None = None) -> str:
    if scene not in SCENES:
        raise ValueError(f"unknown scene {scene!r}; expected one of {', '.join(SCENES)}")
    handle_mass = spatula.handle_mass_kg
    r, h = spatula.handle_radius_m, spatula.handle_length_m
    tool = _sphere_tool_xml(sphere, ft_offset_m) if sphere is not None else (
        f'<geom name="handle" type="capsule" fromto="0 0 {r:.9g} 0 0 {h:.9g}" size="{r:.9g}" '
        f'mass="{handle_mass:.9g}" {TOOL_BITS} group="1"/>{_blade_xml(spatula, damping_time_s)}')
    return f"""
<mujoco model="ecs_cell">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep_s:.9g}" integrator="discrete" gravity="0 0 -9.81" cone="elliptic"/>
  <default>
    <geom solref="{_f(contact_solref)}" solimp="0.95 0.99 0.0005"/>
  </default>
  <worldbody>
    <geom name="table" type="box" size="0.8 0.8 0.025" pos="0.5 0 {TABLE_TOP_Z_M - 0.025}" {WORLD_BITS}
          friction="{TABLE_FRICTION} 0.005 0.0001" group="0"/>
    {_scene_xml(scene, layout)}
    <body name="ee" pos="0.5 0 0.4" gravcomp="1">
      <freejoint name="ee"/>
      <inertial pos="0 0 0" mass="{ee_mass_kg:.9g}" diaginertia="{_f([ee_inertia_kgm2] * 3)}"/>
      <body name="tool" pos="0 0 {ft_offset_m:.9g}">
        <site name="ft" pos="0 0 0"/>
        {tool}
      </body>
    </body>
  </worldbody>
  <sensor>
    <force name="ft_force" site="ft"/>
    <torque name="ft_torque" site="ft"/>
  </sensor>
</mujoco>
"""
