"""Small geometry helpers shared by the twin's ground truth and the labeler (pure)."""
from __future__ import annotations

import numpy as np
from shapely.geometry import MultiPoint


def furthest_pair(points: np.ndarray) -> np.ndarray:
    """(2, 3): the two points furthest apart, searched on the convex hull of the xy projection (exact for the
    near-planar point sets of a contact on the table)."""
    if len(points) == 1:
        return np.stack([points[0], points[0]])
    candidates = points
    if len(points) > 3:
        # shapely's hull (GEOS), loaded with the swept area anyway: scipy.spatial's cost a job ~0.3 s of start-up at
        # its first measured contact. The hull's corners are input coordinates, found again exactly; collinear
        # points (in xy) give a segment, a single point a point.
        hull = MultiPoint(points[:, :2]).convex_hull
        corners = np.asarray(hull.exterior.coords if hull.geom_type == "Polygon" else hull.coords)
        candidates = points[(points[:, None, :2] == corners[None, :, :]).all(axis=2).any(axis=1)]
    diff = candidates[:, None, :] - candidates[None, :, :]
    i, j = np.unravel_index(np.argmax(np.einsum("ijk,ijk->ij", diff, diff)), (len(candidates),) * 2)
    return np.stack([candidates[i], candidates[j]])


def line_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean endpoint distance between lines (..., 2, 3), endpoints matched the cheaper way round (the paper's d)."""
    direct = np.linalg.norm(a - b, axis=-1).mean(axis=-1)
    swapped = np.linalg.norm(a - b[..., ::-1, :], axis=-1).mean(axis=-1)
    return np.minimum(direct, swapped)
