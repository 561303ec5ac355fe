"""Small geometry helpers shared by the twin's ground truth and the labeler (pure)."""
from __future__ import annotations

import numpy as np


def furthest_pair(points: np.ndarray) -> np.ndarray:
    """(2, 3): the two points furthest apart, searched on the convex hull of the xy projection (exact for the
    near-planar point sets of a contact on the table)."""
    if len(points) == 1:
        return np.stack([points[0], points[0]])
    candidates = points
    if len(points) > 3:
        # Imported here: only the twin (its labeler and ground truth) gets this far, and scipy.spatial costs every
        # process that imports this module ~0.3 s of start-up and ~28 MB it would not use on the robot PC.
        from scipy.spatial import ConvexHull, QhullError
        try:
            candidates = points[ConvexHull(points[:, :2]).vertices]
        except QhullError:  # collinear in xy: the extremes along the principal direction
            d = points[:, :2] - points[:, :2].mean(axis=0)
            axis = np.linalg.svd(d, full_matrices=False)[2][0]
            proj = d @ axis
            candidates = points[[np.argmin(proj), np.argmax(proj)]]
    diff = candidates[:, None, :] - candidates[None, :, :]
    i, j = np.unravel_index(np.argmax(np.einsum("ijk,ijk->ij", diff, diff)), (len(candidates),) * 2)
    return np.stack([candidates[i], candidates[j]])


def line_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean endpoint distance between lines (..., 2, 3), endpoints matched the cheaper way round (the paper's d)."""
    direct = np.linalg.norm(a - b, axis=-1).mean(axis=-1)
    swapped = np.linalg.norm(a - b[..., ::-1, :], axis=-1).mean(axis=-1)
    return np.minimum(direct, swapped)
