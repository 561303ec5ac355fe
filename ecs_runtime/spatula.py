"""Compliant spatulas as data files (spatulas/*.json), validated into a frozen Spatula.

Geometry, in the tool frame (origin at the F/T sensor's tool face, z along the flange axis, away from the arm):
the handle runs along +z for handle_length_m; the blade starts at the handle's end and runs along the handle axis
turned by bend_deg about the tool y axis (towards +x); its width runs along y.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from ecs_runtime import se3
from ecs_runtime.files import InputFileError, read_text

SPATULA_DIR = Path(__file__).resolve().parent / "spatulas"


class SpatulaError(ValueError):
    """A spatula file is malformed; the message names the file and the key."""


@dataclasses.dataclass(frozen=True)
class Spatula:
    name: str
    width_m: float  # blade width, across the tool (y)
    length_m: float  # blade length, from the handle to the tip edge
    thickness_m: float
    youngs_modulus_pa: float
    poisson_ratio: float
    density_kg_m3: float  # blade material; the handle takes the rest of mass_kg
    bend_deg: float  # handle-to-blade angle; 0 = straight
    handle_length_m: float
    handle_radius_m: float
    mass_kg: float  # whole tool below the F/T sensor
    friction: float  # sliding friction against the table
    blade_rows: int  # segments along the length (bending)
    blade_cols: int  # segments across the width (odd: a centre spine and wings on both sides)

    @property
    def blade_mass_kg(self) -> float:
        return self.density_kg_m3 * self.width_m * self.length_m * self.thickness_m

    @property
    def handle_mass_kg(self) -> float:
        return self.mass_kg - self.blade_mass_kg

    @property
    def shear_modulus_pa(self) -> float:
        return self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def cell_length_m(self) -> float:
        return self.length_m / self.blade_rows

    @property
    def cell_width_m(self) -> float:
        return self.width_m / self.blade_cols

    # Hinge stiffnesses, N*m/rad: a plate of this E and thickness cut into cells, each seam a rotational spring
    # carrying the bending (or torsion) stiffness of the strip of plate it replaces.
    @property
    def bend_stiffness_nm_per_rad(self) -> float:
        """Bending along the length, full width: E * (w t^3 / 12) / dl."""
        return self.youngs_modulus_pa * self.width_m * self.thickness_m**3 / 12.0 / self.cell_length_m

    @property
    def twist_stiffness_nm_per_rad(self) -> float:
        """Saint-Venant torsion of a thin plate: G * (w t^3 / 3) / dl."""
        return self.shear_modulus_pa * self.width_m * self.thickness_m**3 / 3.0 / self.cell_length_m

    @property
    def cross_stiffness_nm_per_rad(self) -> float:
        """Bending across the width, one cell long: E * (dl t^3 / 12) / dw."""
        return self.youngs_modulus_pa * self.cell_length_m * self.thickness_m**3 / 12.0 / self.cell_width_m


_POSITIVE = ("width_m", "length_m", "thickness_m", "youngs_modulus_pa", "density_kg_m3", "handle_length_m",
             "handle_radius_m", "mass_kg", "friction")


def _check(path_name: str, spatula: Spatula) -> None:
    def fail(key, why):
        raise SpatulaError(f"spatula {path_name}: {key} {why}")

    for key in _POSITIVE:
        value = getattr(spatula, key)
        if not math.isfinite(value) or value <= 0:
            fail(key, f"must be a finite number > 0, got {value}")
    if not 0.0 <= spatula.poisson_ratio < 0.5:
        fail("poisson_ratio", f"must be in [0, 0.5), got {spatula.poisson_ratio}")
    if not (math.isfinite(spatula.bend_deg) and 0.0 <= spatula.bend_deg < 90.0):
        fail("bend_deg", f"must be in [0, 90), got {spatula.bend_deg}")
    if spatula.blade_rows < 2:
        fail("blade_rows", f"must be >= 2 so the blade can bend, got {spatula.blade_rows}")
    if spatula.blade_cols < 3 or spatula.blade_cols % 2 == 0:
        fail("blade_cols", f"must be odd and >= 3 so the blade can twist, got {spatula.blade_cols}")
    if spatula.thickness_m >= 0.5 * min(spatula.cell_length_m, spatula.cell_width_m):
        fail("thickness_m", "must be well under the cell size: use fewer blade_rows / blade_cols")
    if spatula.handle_mass_kg <= 0:
        fail("mass_kg", f"{spatula.mass_kg} kg is less than the blade alone ({spatula.blade_mass_kg:.4f} kg)")


def load_spatula(source: str | Path) -> Spatula:
    """Loads a spatula by shipped name ("train_a") or by path to a JSON file (a generated training tool, a new tool)."""
    path = Path(source)
    if path.suffix != ".json" and not path.exists():
        path = SPATULA_DIR / f"{source}.json"
    try:
        data = json.loads(read_text(path, "spatula"))
    except InputFileError as exc:
        if not exc.not_found:
            raise SpatulaError(str(exc)) from None
        shipped = ", ".join(shipped_spatulas())
        raise SpatulaError(f"spatula {source!r} not found (shipped: {shipped})") from None
    except json.JSONDecodeError as exc:
        raise SpatulaError(f"spatula {path.name}: not valid JSON: {exc}") from None
    except RecursionError:
        raise SpatulaError(f"spatula {path.name}: not valid JSON: nested too deeply") from None
    if not isinstance(data, dict):
        raise SpatulaError(f"spatula {path.name}: expected a JSON object")
    fields = {f.name: f.type for f in dataclasses.fields(Spatula)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise SpatulaError(f"spatula {path.name}: unknown key {unknown[0]!r}")
    missing = [k for k in fields if k not in data]
    if missing:
        raise SpatulaError(f"spatula {path.name}: missing key {missing[0]!r}")
    values = {}
    for key, kind in fields.items():
        value = data[key]
        if kind == "str":
            ok = isinstance(value, str) and value != ""
        elif kind == "int":
            ok = isinstance(value, int) and not isinstance(value, bool)
        else:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            value = float(value) if ok else value
        if not ok:
            raise SpatulaError(f"spatula {path.name}: {key} has the wrong type ({value!r}, expected {kind})")
        values[key] = value
    spatula = Spatula(**values)
    _check(path.name, spatula)
    return spatula


def shipped_spatulas() -> list[str]:
    return sorted(p.stem for p in SPATULA_DIR.glob("*.json"))


def blade_frame_in_tool(spatula: Spatula) -> np.ndarray:
    """T_tool_bladeroot: x along the blade, y across it, z its normal; at the end of the handle."""
    b = math.radians(spatula.bend_deg)
    x = np.array([math.sin(b), 0.0, math.cos(b)])
    y = np.array([0.0, 1.0, 0.0])
    return se3.make_pose(np.stack([x, y, np.cross(x, y)], axis=1), [0.0, 0.0, spatula.handle_length_m])


def blade_points_in_tool(spatula: Spatula, spacing_m: float) -> np.ndarray:
    """(N, 3) points on the unbent blade's two faces, tool frame: the rigid baseline's model of the tool."""
    xs = np.linspace(0.0, spatula.length_m, max(2, int(round(spatula.length_m / spacing_m)) + 1))
    ys = np.linspace(-spatula.width_m / 2, spatula.width_m / 2, max(2, int(round(spatula.width_m / spacing_m)) + 1))
    zs = np.array([-spatula.thickness_m / 2, spatula.thickness_m / 2])
    grid = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    return se3.transform_points(blade_frame_in_tool(spatula), grid)


def ee_pose_for_tip(spatula: Spatula, flange_to_tool_m: float, tip_world: np.ndarray, forward_world: np.ndarray,
                    pitch_deg: float) -> np.ndarray:
    """EE pose that puts the unbent blade's tip-edge centre at tip_world, the blade pointing along forward_world
    (projected on the table) and pitched down by pitch_deg, its width level."""
    T_ee_root = se3.make_pose(np.eye(3), [0.0, 0.0, flange_to_tool_m]) @ blade_frame_in_tool(spatula)
    tip_in_ee = se3.transform_points(T_ee_root, [[spatula.length_m, 0.0, 0.0]])[0]
    forward = np.array([forward_world[0], forward_world[1], 0.0], float)
    forward /= np.linalg.norm(forward)
    pitch = math.radians(pitch_deg)
    x_w = math.cos(pitch) * forward + np.array([0.0, 0.0, -math.sin(pitch)])
    y_w = np.cross([0.0, 0.0, 1.0], forward)
    R_world_root = np.stack([x_w, y_w, np.cross(x_w, y_w)], axis=1)
    R_world_ee = R_world_root @ T_ee_root[:3, :3].T
    return se3.make_pose(R_world_ee, np.asarray(tip_world, float) - R_world_ee @ tip_in_ee)
