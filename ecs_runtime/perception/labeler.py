"""Contact labels from a high-fidelity scan (pure; paper Sec. 3.3).

  1. keep scan points just above the table (min_height_m < z - table_z < max_height_m): the part of the tool at
     the table, without the table itself;
  2. keep those within radius_m of the EE in the table plane (the region around the tool);
  3. cluster (open3d DBSCAN) and keep the largest cluster, dropping speckle;
  4. the scanner sees the tool from above, so its lowest visible layer (within edge_band_m of the cluster's lowest
     point) is the edge that touches; the contact line is that layer's two furthest points, dropped onto the table
     plane (the contact is on it);
  5. binary contact: a line was found AND the F/T says the tool pushes on something (|F| > min_force_n).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ecs_runtime.config import LabelerConfig
from ecs_runtime.geometry import furthest_pair, line_distance


@dataclasses.dataclass(frozen=True)
class Label:
    in_contact: bool
    line_world_m: np.ndarray | None  # (2, 3)
    cluster_points: int
    force_n: float


def label_scan(scan_world: np.ndarray, ee_position_m: np.ndarray, force_n: float, cfg: LabelerConfig,
               table_z_m: float) -> Label:
    pts = np.asarray(scan_world, float)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    h = pts[:, 2] - table_z_m
    pts = pts[(h > cfg.min_height_m) & (h < cfg.max_height_m)]
    pts = pts[np.linalg.norm(pts[:, :2] - np.asarray(ee_position_m)[:2], axis=1) < cfg.radius_m]
    if len(pts) < cfg.min_cluster_points:
        return Label(False, None, len(pts), force_n)
    import open3d as o3d  # here, not at module level: see ecs_runtime.perception
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    labels = np.asarray(pcd.cluster_dbscan(eps=cfg.cluster_eps_m, min_points=cfg.cluster_min_points))
    valid = labels[labels >= 0]
    if len(valid) == 0:
        return Label(False, None, 0, force_n)
    main = pts[labels == np.bincount(valid).argmax()]
    if len(main) < cfg.min_cluster_points:
        return Label(False, None, len(main), force_n)
    edge = main[main[:, 2] <= main[:, 2].min() + cfg.edge_band_m]
    line = furthest_pair(edge)
    line[:, 2] = table_z_m
    return Label(bool(force_n > cfg.min_force_n), line, len(main), force_n)


def scan_region(blade_world: np.ndarray, cfg: LabelerConfig, table_z_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) corners of the world box a scan needs for label_scan, from the unbent blade's points (world)."""
    blade = np.asarray(blade_world, float)
    low = blade[blade[:, 2] < blade[:, 2].min() + cfg.roi_band_m]
    lo = np.array([low[:, 0].min() - cfg.roi_margin_m, low[:, 1].min() - cfg.roi_margin_m, table_z_m + 1e-4])
    hi = np.array([low[:, 0].max() + cfg.roi_margin_m, low[:, 1].max() + cfg.roi_margin_m,
                   table_z_m + cfg.roi_height_m])
    return lo, hi


def endpoint_error(line_a: np.ndarray, line_b: np.ndarray) -> float:
    """Mean endpoint distance between two lines, endpoints matched the cheaper way round (paper's d)."""
    return float(line_distance(np.asarray(line_a, float), np.asarray(line_b, float)))
