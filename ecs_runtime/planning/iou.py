"""Swept-area IoU (paper Sec. 5): the area between consecutive contact lines, top view, with shapely."""
from __future__ import annotations

import numpy as np
from shapely.geometry import MultiPoint
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union


def swept_piece(a: np.ndarray, b: np.ndarray) -> BaseGeometry:
    """The area swept from line a to line b ((2, 3) each), xy: the convex hull of the four endpoints, so crossing
    endpoints cannot bow-tie."""
    return MultiPoint(np.concatenate([a[:, :2], b[:, :2]]).tolist()).convex_hull


def swept_area(lines: np.ndarray, in_contact: np.ndarray | None = None) -> BaseGeometry:
    """Union of the swept pieces between consecutive lines (N, 2, 3), xy; a pair counts only when both lines are
    in contact."""
    lines = np.asarray(lines, float)
    if in_contact is None:
        in_contact = np.ones(len(lines), bool)
    pieces = [swept_piece(a, b) for a, b, ca, cb in zip(lines[:-1], lines[1:], in_contact[:-1], in_contact[1:])
              if ca and cb]
    return unary_union(pieces) if pieces else MultiPoint([]).convex_hull


def iou(goal_area: BaseGeometry, realized_area: BaseGeometry) -> float:
    union = goal_area.union(realized_area).area
    return float(goal_area.intersection(realized_area).area / union) if union > 0 else 0.0
