"""Whether a goal's contact lines are ones a straight blade edge can make: the full edge, or a corner of it.

A straight edge on a flat table touches along its whole width or, tilted about the direction of travel, along a part
of it that starts at one corner; the rest of the edge rises from the contact's end towards the other corner. So a
contact line shorter than the edge has the blade's raised side beyond one of its ends, and a goal is reachable only
if, for every line: it is no longer than the edge, it does not run over an obstacle, and for a line shorter than the
edge, the raised side beyond at least one end clears every obstacle it passes over (at the tilt a corner contact
holds at most, it rises by distance x tan(tilt) from the contact's end). A contact narrower than the edge centred
between two obstacles is refused: the raised side would have to pass over one of them, lower than it stands.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np


class UnreachableGoal(ValueError):
    """A goal line no straight edge can make; the message names the line and why."""


@dataclasses.dataclass(frozen=True)
class ReachLimits:
    edge_tolerance_m: float  # a line this much longer than the edge still fits; this close to its width is full
    corner_max_tilt_deg: float  # the most a corner contact tilts the blade (how high its raised side can be)
    obstacle_clearance_m: float  # the edge keeps this far from an obstacle: beside it, and above it

    @classmethod
    def of(cls, config) -> "ReachLimits":
        rc = config.runtime
        return cls(rc.goal_edge_tolerance_m, rc.goal_corner_max_tilt_deg, rc.goal_obstacle_clearance_m)


def _entry(p0: np.ndarray, p1: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float | None:
    """Where the segment p0 -> p1 (x, y) first enters the rectangle [lo, hi], as a fraction of its length."""
    t0, t1 = 0.0, 1.0
    d = p1 - p0
    for k in range(2):
        if abs(d[k]) < 1e-15:
            if p0[k] < lo[k] or p0[k] > hi[k]:
                return None
            continue
        a, b = (lo[k] - p0[k]) / d[k], (hi[k] - p0[k]) / d[k]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
        if t0 > t1:
            return None
    return t0


def _footprint(box, margin: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.asarray(box.center_m[:2], float), np.asarray(box.size_m[:2], float)
    return c - s / 2 - margin, c + s / 2 + margin


def _blocked(start: np.ndarray, direction: np.ndarray, length: float, obstacles, limits: ReachLimits,
             table_height_m: float) -> str | None:
    """Why the raised side from start along direction (unit, x y) for length would hit an obstacle, or None."""
    tilt = math.tan(math.radians(limits.corner_max_tilt_deg))
    end = start + direction * length
    for box in obstacles:
        lo, hi = _footprint(box, limits.obstacle_clearance_m)
        t = _entry(start, end, lo, hi)
        if t is None:
            continue
        d = t * length
        top = box.center_m[2] + box.size_m[2] / 2 - table_height_m
        if d * tilt < top + limits.obstacle_clearance_m:
            return (f"{box.name} {d * 1000:.0f} mm from the contact's end, where the raised side is at most "
                    f"{d * tilt * 1000:.1f} mm high and the obstacle stands {top * 1000:.1f} mm")
    return None


def check_reachable(lines: np.ndarray, edge_width_m: float, obstacles, limits: ReachLimits,
                    table_height_m: float = 0.0) -> None:
    """Raises UnreachableGoal naming the first line a straight edge of edge_width_m cannot make among obstacles
    (boxes on the table, world frame, axis-aligned: ecs_runtime.config.Obstacle)."""
    lines = np.asarray(lines, float)
    w = edge_width_m
    for i, line in enumerate(lines):
        a, b = line[0, :2], line[1, :2]
        length = float(np.linalg.norm(b - a))
        if length > w + limits.edge_tolerance_m:
            raise UnreachableGoal(f"line {i}: {length * 100:.1f} cm long, more than the tool's {w * 100:.1f} cm "
                                  "edge can touch")
        for box in obstacles:
            lo, hi = _footprint(box, limits.obstacle_clearance_m)
            if _entry(a, b, lo, hi) is not None:
                raise UnreachableGoal(f"line {i}: the contact runs over {box.name}")
        raised = w - length
        if raised <= limits.edge_tolerance_m or length == 0.0:
            continue  # the full edge: nothing raised
        u = (b - a) / length
        beyond_b = _blocked(b, u, raised, obstacles, limits, table_height_m)  # the corner at a
        beyond_a = _blocked(a, -u, raised, obstacles, limits, table_height_m)  # the corner at b
        if beyond_a and beyond_b:
            raise UnreachableGoal(
                f"line {i}: a {length * 100:.1f} cm contact on the {w * 100:.1f} cm edge is a corner contact, and "
                f"the {raised * 100:.1f} cm of edge raised beyond either end would hit an obstacle: beyond one end "
                f"{beyond_a}; beyond the other {beyond_b}")
