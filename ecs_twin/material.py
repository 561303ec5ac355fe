"""The scrape target's material: a paste layer on a height grid that the blade's edge scrapes, pure functions.

A layer of material bodies in MuJoCo did not work for a paste 2.5 mm thick: a 5 mm piece weighs 0.07 g, and MuJoCo's
soft contacts scale with the bodies' mass, so the pressed blade pushed the pieces into the table and rode over them
(half the patch left where a flat edge had passed); MuJoCo's adhesion actuator, one per piece, cost 12 s of wall time
per action and welds between neighbours 6 s (the scraping issue's notes). So the twin keeps the material as two
height grids and the blade's edge acts on it geometrically, the way a scraper acts on paste:

- `stuck`: the layer pressed onto the table. Where the edge passes at height h, what lies above h is cut off; a stuck
  layer under a raised edge stays (the residue a wrong contact leaves), and a cell scraped down to the table costs
  the adhesion's fracture energy per unit of edge length.
- `loose`: what the edge has cut off. It is laid down just ahead of the edge, so the next sweep pushes it on: a pile
  that travels with the blade, costing its friction on the table.

The reaction on the blade (scrape) opposes the edge's motion: the cut cross-section times the paste's cutting
pressure, the fracture energy per unit of length scraped clean, the pile's friction, and an upward share of the cut
force (a pitched blade is pushed up by what it ploughs). Mass and the top-view footprint come from the grids.
"""
from __future__ import annotations

import dataclasses

import numpy as np

GRAVITY_M_S2 = 9.81


@dataclasses.dataclass(frozen=True)
class PasteParams:
    cutting_pressure_pa: float  # force per cross-section of stuck paste cut by the edge
    adhesion_n_per_m: float  # fracture energy of the paste-table bond: force per metre of edge scraping it clean
    pile_friction: float  # the loose pile's friction coefficient on the table
    lift_ratio: float  # upward force on the blade per unit of cutting force
    density_kg_m3: float
    residue_m: float  # thinner than this is not material (the footprint mask's threshold)
    pile_depth_m: float  # the cut-off paste heaps over this depth ahead of the edge


def grid_shape(size_m, margin_m: float, cell_m: float) -> tuple[int, int]:
    """(ny, nx) of a cell-centred grid over a patch of size_m (x, y) and margin_m beyond it on every side."""
    n = np.round((np.asarray(size_m, float) + 2 * margin_m) / cell_m).astype(int)
    return int(n[1]), int(n[0])


@dataclasses.dataclass
class Paste:
    origin_m: np.ndarray  # (2,) world x, y of the grid's corner (cell [0, 0]'s lower-left)
    cell_m: float
    stuck: np.ndarray  # (ny, nx) thickness, m; rows along y, columns along x
    loose: np.ndarray  # (ny, nx)
    footprint0: np.ndarray  # (ny, nx) bool: where the material lay at the start

    @classmethod
    def patch(cls, center_m, size_m, thickness_m: float, margin_m: float, cell_m: float) -> "Paste":
        """A rectangle of paste, thickness_m thick, on a grid that reaches margin_m beyond it on every side."""
        center, size = np.asarray(center_m, float), np.asarray(size_m, float)
        ny, nx = grid_shape(size, margin_m, cell_m)
        n = np.array([nx, ny])
        origin = center - n * cell_m / 2
        xc = origin[0] + (np.arange(n[0]) + 0.5) * cell_m
        yc = origin[1] + (np.arange(n[1]) + 0.5) * cell_m
        inside = (np.abs(yc[:, None] - center[1]) < size[1] / 2) & (np.abs(xc[None, :] - center[0]) < size[0] / 2)
        stuck = np.where(inside, thickness_m, 0.0)
        return cls(origin, cell_m, stuck, np.zeros_like(stuck), inside.copy())

    def copy(self) -> "Paste":
        return Paste(self.origin_m.copy(), self.cell_m, self.stuck.copy(), self.loose.copy(), self.footprint0.copy())

    @property
    def height(self) -> np.ndarray:
        return self.stuck + self.loose

    def mass_kg(self, params: PasteParams, region: np.ndarray | None = None) -> float:
        h = self.height if region is None else np.where(region, self.height, 0.0)
        return float(h.sum() * self.cell_m**2 * params.density_kg_m3)

    def mask(self, params: PasteParams) -> np.ndarray:
        """Top view: cells holding more than the residue threshold."""
        return self.height > params.residue_m


@dataclasses.dataclass(frozen=True)
class Scrape:
    force_n: np.ndarray  # (3,) on the blade, world frame
    point_m: np.ndarray  # (3,) where it acts: the centroid of what was cut, at the edge
    cut_m3: float  # stuck paste cut off this sweep
    pushed_m3: float  # loose paste the edge passed through this sweep


NO_SCRAPE = Scrape(np.zeros(3), np.zeros(3), 0.0, 0.0)


def scrape(paste: Paste, edge_before: np.ndarray, edge_now: np.ndarray, params: PasteParams) -> Scrape:
    """Moves the blade's edge from edge_before to edge_now ((K, 3) points along it, world frame, same order): cuts
    what lies above the edge wherever it passed, lays the cut paste ahead of it, and returns the reaction."""
    e0, e1 = np.asarray(edge_before, float), np.asarray(edge_now, float)
    c = paste.cell_m
    ny, nx = paste.stuck.shape
    lo_xy = np.minimum(e0[:, :2].min(0), e1[:, :2].min(0))
    hi_xy = np.maximum(e0[:, :2].max(0), e1[:, :2].max(0))
    grid_hi = paste.origin_m + np.array([nx, ny]) * c
    if np.any(hi_xy < paste.origin_m) or np.any(lo_xy > grid_hi):
        return NO_SCRAPE
    if min(e0[:, 2].min(), e1[:, 2].min()) > paste.height.max():
        return NO_SCRAPE
    # Sample the swept band at half a cell, along the edge and along the motion.
    seg = np.linalg.norm(np.diff(e1[:, :2], axis=0), axis=1)
    length = float(seg.sum())
    sweep = np.linalg.norm(e1[:, :2] - e0[:, :2], axis=1)
    n_lat = max(2, int(np.ceil(length / (c / 2))) + 1)
    n_long = max(2, int(np.ceil(sweep.max() / (c / 2))) + 1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    u = np.linspace(0.0, arc[-1], n_lat) if length > 0 else np.zeros(n_lat)
    along = lambda e: np.stack([np.interp(u, arc, e[:, k]) for k in range(3)], axis=1)  # noqa: E731
    a0, a1 = along(e0), along(e1)
    s = np.linspace(0.0, 1.0, n_long)[:, None, None]
    pts = (1 - s) * a0[None] + s * a1[None]  # (n_long, n_lat, 3)
    ij = np.floor((pts[..., :2] - paste.origin_m) / c).astype(int)
    ok = (ij[..., 0] >= 0) & (ij[..., 0] < nx) & (ij[..., 1] >= 0) & (ij[..., 1] < ny)
    if not ok.any():
        return NO_SCRAPE
    flat = ij[..., 1] * nx + ij[..., 0]
    edge_z = np.full(ny * nx, np.inf)
    np.minimum.at(edge_z, flat[ok], pts[..., 2][ok])
    lateral = np.full(ny * nx, -1)
    lateral[flat[ok]] = np.broadcast_to(np.arange(n_lat), flat.shape)[ok]  # which part of the edge passed each cell
    cells = np.nonzero(np.isfinite(edge_z))[0]
    floor = np.maximum(edge_z[cells], 0.0)
    stuck, loose = paste.stuck.reshape(-1), paste.loose.reshape(-1)
    new_stuck = np.minimum(stuck[cells], floor)
    new_loose = np.minimum(loose[cells], np.maximum(floor - new_stuck, 0.0))
    cut = stuck[cells] - new_stuck
    pushed = loose[cells] - new_loose
    moved = cut + pushed
    if not moved.any():
        return NO_SCRAPE
    cleaned = (stuck[cells] > 0) & (new_stuck <= 0)
    stuck[cells], loose[cells] = new_stuck, new_loose
    # Heap the moved paste evenly over pile_depth_m ahead of the part of the edge that moved it.
    motion = a1[:, :2] - a0[:, :2]
    norm = np.linalg.norm(motion, axis=1, keepdims=True)
    heading = np.where(norm > 1e-9, motion / np.maximum(norm, 1e-12), 0.0)
    k = lateral[cells]
    depth = max(1, int(round(params.pile_depth_m / c)))
    band = []
    for j in range(depth):
        ahead = a1[k, :2] + heading[k] * (1.5 + j) * c
        dij = np.floor((ahead - paste.origin_m) / c).astype(int)
        inside = (dij[:, 0] >= 0) & (dij[:, 0] < nx) & (dij[:, 1] >= 0) & (dij[:, 1] < ny)
        flat_ahead = dij[inside, 1] * nx + dij[inside, 0]
        np.add.at(loose, flat_ahead, moved[inside] / depth)  # off the grid: gone
        band.append(flat_ahead)
    pile_m3 = float(loose[np.unique(np.concatenate(band))].sum() * c * c)  # the heap the edge now pushes
    area = c * c
    distance = max(float(np.median(sweep)), c / 2)
    cut_force = params.cutting_pressure_pa * cut.sum() * area / distance
    adhesion = params.adhesion_n_per_m * cleaned.sum() * area / distance
    pile = params.pile_friction * params.density_kg_m3 * GRAVITY_M_S2 * pile_m3
    mean_heading = heading[k].mean(axis=0)
    mean_heading /= max(np.linalg.norm(mean_heading), 1e-12)
    force = np.zeros(3)
    force[:2] = -(cut_force + adhesion + pile) * mean_heading
    force[2] = params.lift_ratio * cut_force
    w = moved / moved.sum()
    point = np.array([np.sum(w * a1[k, 0]), np.sum(w * a1[k, 1]), np.sum(w * a1[k, 2])])
    return Scrape(force, point, float(cut.sum() * area), float(pushed.sum() * area))
