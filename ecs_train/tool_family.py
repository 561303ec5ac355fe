"""Generated training tools (pure): uniform draws of a spatula's geometry and stiffness in configured ranges.

Three tools teach a model three shapes; a family of tools makes it read the shape from the cloud. A draw that lands
near the held-out spatula (in the config's units of width, length, bend and handle length) is drawn again, so the
held-out tool stays outside what the model is trained on.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ecs_runtime.config import ToolFamilyConfig
from ecs_runtime.spatula import Spatula

FAMILY_PREFIX = "family_"
FAMILY_DIR = Path(__file__).resolve().parent / "family"  # tools/make_tool_family.py writes it


def family_spatulas() -> list[Path]:
    """The generated tools' files in draw order (family_99 before family_100); load_spatula takes each path."""
    def draw_index(path: Path):
        suffix = path.stem[len(FAMILY_PREFIX):]
        return (0, int(suffix), "") if suffix.isdigit() else (1, 0, suffix)
    return sorted(FAMILY_DIR.glob(f"{FAMILY_PREFIX}*.json"), key=draw_index)
_MAX_DRAWS_PER_TOOL = 1000


class ToolFamilyError(ValueError):
    pass


def shape_distance(a: dict | Spatula, b: dict | Spatula, scale) -> float:
    def key(s):
        s = s if isinstance(s, dict) else vars(s)
        return np.array([s["width_m"], s["length_m"], s["bend_deg"], s["handle_length_m"]])
    return float(np.linalg.norm((key(a) - key(b)) / np.asarray(scale, float)))


def draw_family(cfg: ToolFamilyConfig, heldout: Spatula) -> list[dict]:
    """-> cfg.count spatula-file dicts (load_spatula's keys), the same for the same config."""
    rng = np.random.default_rng(cfg.seed)
    tools = []
    for k in range(cfg.count):
        for _ in range(_MAX_DRAWS_PER_TOOL):
            tool = _draw(rng, cfg, f"{FAMILY_PREFIX}{k:02d}")
            if shape_distance(tool, heldout, cfg.exclude_scale) >= cfg.exclude_min_distance:
                break
        else:
            raise ToolFamilyError(f"collect.family: no draw in {_MAX_DRAWS_PER_TOOL} is "
                                  f"{cfg.exclude_min_distance} from {heldout.name}; widen the ranges")
        tools.append(tool)
    return tools


def _draw(rng: np.random.Generator, cfg: ToolFamilyConfig, name: str) -> dict:
    def u(r):
        return float(rng.uniform(r[0], r[1]))
    width, length, thickness, density = u(cfg.width_m), u(cfg.length_m), u(cfg.thickness_m), u(cfg.density_kg_m3)
    blade_mass = density * width * length * thickness
    return {
        "name": name,
        "width_m": round(width, 4),
        "length_m": round(length, 4),
        "thickness_m": round(thickness, 5),
        "youngs_modulus_pa": float(f"{u(cfg.bend_rigidity_n_m) / thickness**3:.4g}"),
        "poisson_ratio": 0.33,
        "density_kg_m3": round(density, 1),
        "bend_deg": round(u(cfg.bend_deg), 2),
        "handle_length_m": round(u(cfg.handle_length_m), 4),
        "handle_radius_m": 0.012,
        "mass_kg": round(blade_mass + u(cfg.handle_mass_kg), 4),
        "friction": round(u(cfg.friction), 3),
        "blade_rows": 5 if length >= cfg.rows_from_length_m else 4,
        "blade_cols": 3,
    }
