"""MJCF for the cell: table (top at z = 0 in the world = robot base frame), a free-floating EE with an F/T sensor
site between flange and tool, a hinge-grid compliant spatula, and the scene's target material and obstacles.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ecs_runtime import se3
from ecs_runtime.config import SCENES, SceneLayoutConfig
from ecs_runtime.spatula import Spatula, blade_frame_in_tool
from ecs_twin.material import grid_shape

TABLE_TOP_Z_M = 0.0  # the table surface, world frame
# MuJoCo takes the larger friction of a geom pair, so the table's is low and the spatula file's value governs.
TABLE_FRICTION = 0.1

# Collision filtering: tool geoms never collide with each other; everything else collides with the tool. The paste
# on the target is a height field nothing collides with: it acts on the blade through ecs_twin/material.py.
TOOL_BITS = 'contype="1" conaffinity="0"'
WORLD_BITS = 'contype="0" conaffinity="1"'
NO_COLLISION = 'contype="0" conaffinity="0"'
PASTE_HFIELD = "paste"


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


def _scene_assets(scene: str, layout: SceneLayoutConfig) -> str:
    if scene == "empty":
        return ""
    ny, nx = grid_shape(layout.target_size_m, layout.material_margin_m, layout.material_cell_m)
    c = layout.material_cell_m
    # Elevation samples at the cell centres: the field spans (n - 1) cells.
    return (f'<asset><hfield name="{PASTE_HFIELD}" nrow="{ny}" ncol="{nx}" '
            f'size="{_f([(nx - 1) * c / 2, (ny - 1) * c / 2, layout.material_max_height_m, 0.001])}"/></asset>')


def _scene_xml(scene: str, layout: SceneLayoutConfig) -> str:
    if scene == "empty":
        return ""
    cx, cy = layout.target_center_m
    xml = (f'<geom name="{PASTE_HFIELD}" type="hfield" hfield="{PASTE_HFIELD}" pos="{_f([cx, cy, TABLE_TOP_Z_M])}" '
           f'{NO_COLLISION} group="2" rgba="0.85 0.55 0.2 1"/>')
    if scene == "target_obstacles":
        for ob in layout.obstacles(TABLE_TOP_Z_M):
            xml += (f'<geom name="{ob.name}" type="box" size="{_f(np.asarray(ob.size_m) / 2)}" pos="{_f(ob.center_m)}" '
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


def build_mjcf(spatula: Spatula, scene: str, layout: SceneLayoutConfig, *, timestep_s: float, ee_mass_kg: float,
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
  {_scene_assets(scene, layout)}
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
