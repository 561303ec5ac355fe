"""Goal families: desired contact trajectories described relative to the tool, made into goal files for a tool width.

A goal is a path of stations, about one centimetre of travel apart. Each station has the blade's centre on the table
(x, y), the blade's heading (the direction it travels; the contact line lies across it) and the contact span: which
part of the edge touches, as fractions of the blade width from -0.5 (the right-hand corner looking along the heading)
to +0.5 (the left-hand one). The line of a station is centre + width * span * lateral. So one description gives the
full edge of an 8 cm tool and of a 6 cm one alike, and a corner contact stays a corner contact.

The paper's four goals are members (their 8 cm instances are the files in goals/, which test_study holds them to);
the other families are ours: mirrored tilts, fast narrowing from either side, narrowing then widening, diagonal
travel, turning lines, S-shaped paths with the line across the path, and a turn combined with a narrowing. Each
family draws instances from its parameter ranges (draw), so a study can run instances nobody tuned on; each family's
nominal instance is shipped in goals/families/ and differs from the paper's goals (the mirror images of tilt and
tilt_back, v_shape's slide to the other side), except the straight family's, which is the paper's straight.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Callable

import numpy as np

STATION_SPACING_M = 0.01  # travel between goal lines, as in the paper's goals
START_M = (0.55, 0.0)  # the first station's blade centre, as in the paper's goals
EPSILON_M = 0.005


@dataclasses.dataclass(frozen=True)
class Stations:
    center: np.ndarray  # (N, 2) blade centre on the table, base frame
    heading: np.ndarray  # (N,) rad, direction of travel
    span: np.ndarray  # (N, 2) contact span, fractions of the width, low < high within [-0.5, 0.5]


def lines_for_width(stations: Stations, width_m: float, table_height_m: float = 0.0) -> np.ndarray:
    """(N, 2, 3) goal lines of a tool of this width."""
    lateral = np.stack([-np.sin(stations.heading), np.cos(stations.heading)], axis=1)
    ends = stations.center[:, None, :] + width_m * stations.span[:, :, None] * lateral[:, None, :]
    return np.concatenate([ends, np.full(ends.shape[:2] + (1,), table_height_m)], axis=2)


def path(heading_of_s: Callable[[np.ndarray], np.ndarray], length_m: float, start=START_M) -> tuple:
    """Stations every STATION_SPACING_M along a path whose tangent is the heading: (s, centres, headings)."""
    n = int(round(length_m / STATION_SPACING_M)) + 1
    s = np.linspace(0.0, length_m, n)
    fine = np.linspace(0.0, length_m, 20 * (n - 1) + 1)  # the centre integrates the heading finely
    h = heading_of_s(fine)
    step = np.diff(fine)[:, None] * np.stack([np.cos(h[:-1] + np.diff(h) / 2), np.sin(h[:-1] + np.diff(h) / 2)], 1)
    centres = np.asarray(start, float) + np.concatenate([np.zeros((1, 2)), np.cumsum(step, axis=0)])[::20]
    return s, centres, heading_of_s(s)


def full(n: int) -> np.ndarray:
    return np.tile([-0.5, 0.5], (n, 1))


def corner_span(keep: np.ndarray, side: int) -> np.ndarray:
    """Span keeping the fraction `keep` of the edge at one corner: side -1 the right-hand one, +1 the left-hand."""
    keep = np.clip(keep, 0.0, 1.0)
    return np.stack([-0.5 + 0.0 * keep, -0.5 + keep], 1) if side < 0 else np.stack([0.5 - keep, 0.5 + 0.0 * keep], 1)


def _straight(p):
    s, c, h = path(lambda s: np.full_like(s, math.radians(p["heading_deg"])), p["length_m"])
    return Stations(c, h, full(len(s)))


def _slide(p):  # forward while sliding sideways and back (the paper's v_shape)
    s, c, h = path(lambda s: np.zeros_like(s), p["length_m"])
    c = c.copy()
    c[:, 1] += p["offset_m"] * (1.0 - np.abs(2.0 * s / p["length_m"] - 1.0))
    return Stations(c, h, full(len(s)))


def _narrow(p):  # the contact narrows to one corner over `over_m` of travel, then holds (the paper's tilt)
    s, c, h = path(lambda s: np.zeros_like(s), p["length_m"])
    keep = 1.0 - (1.0 - p["keep"]) * np.minimum(s / p["over_m"], 1.0)
    return Stations(c, h, corner_span(keep, p["side"]))


def _narrow_widen(p):  # narrows to one corner at mid-travel, then back to the full edge (the paper's tilt_back)
    s, c, h = path(lambda s: np.zeros_like(s), p["length_m"])
    keep = 1.0 - (1.0 - p["keep"]) * (1.0 - np.abs(2.0 * s / p["length_m"] - 1.0))
    return Stations(c, h, corner_span(keep, p["side"]))


def _turn(p):  # the line turns about the vertical at a constant rate while travelling; keep < 1 narrows as well
    rate = math.radians(p["turn_deg"]) / p["length_m"]
    s, c, h = path(lambda s: rate * s, p["length_m"])
    keep = 1.0 - (1.0 - p.get("keep", 1.0)) * s / p["length_m"]
    span = full(len(s)) if p.get("keep", 1.0) >= 1.0 else corner_span(keep, p["side"])
    return Stations(c, h, span)


def _s_path(p):  # an S: the heading swings to +amplitude, through zero to -amplitude and back; the line stays across
    a = math.radians(p["amplitude_deg"])
    s, c, h = path(lambda s: a * np.sin(2.0 * math.pi * s / p["length_m"]), p["length_m"])
    return Stations(c, h, full(len(s)))


@dataclasses.dataclass(frozen=True)
class Family:
    name: str
    describe: str
    build: Callable[[dict], Stations]
    nominal: dict
    ranges: dict  # parameter -> (low, high) drawn uniformly, or a tuple of choices


FAMILIES = {f.name: f for f in (
    Family("straight", "the full edge pushed straight ahead", _straight,
           {"length_m": 0.10, "heading_deg": 0.0}, {"length_m": (0.07, 0.11), "heading_deg": (0.0, 0.0)}),
    Family("diagonal", "the full edge pushed along a diagonal, the line across it", _straight,
           {"length_m": 0.10, "heading_deg": 25.0}, {"length_m": (0.07, 0.10), "heading_deg": (-35.0, 35.0)}),
    Family("slide", "forward while sliding sideways and back", _slide,
           {"length_m": 0.10, "offset_m": -0.025}, {"length_m": (0.08, 0.11), "offset_m": (-0.03, 0.03)}),
    Family("narrow", "the contact narrows to one corner over the whole travel", _narrow,
           {"length_m": 0.10, "over_m": 0.10, "keep": 0.3, "side": 1},
           {"length_m": (0.08, 0.11), "over_m": (0.08, 0.11), "keep": (0.25, 0.5), "side": (-1, 1)}),
    Family("narrow_fast", "the contact narrows to one corner within 2-3 cm of travel, then holds", _narrow,
           {"length_m": 0.08, "over_m": 0.02, "keep": 0.4, "side": 1},
           {"length_m": (0.06, 0.09), "over_m": (0.02, 0.03), "keep": (0.35, 0.5), "side": (-1, 1)}),
    Family("narrow_widen", "narrows to one corner at mid-travel, then widens back to the full edge", _narrow_widen,
           {"length_m": 0.10, "keep": 0.5, "side": 1},
           {"length_m": (0.08, 0.11), "keep": (0.3, 0.6), "side": (-1, 1)}),
    Family("turn", "the full edge turning about the vertical while it travels", _turn,
           {"length_m": 0.10, "turn_deg": 20.0}, {"length_m": (0.08, 0.11), "turn_deg": (-25.0, 25.0)}),
    Family("s_path", "an S-shaped path with the line kept across it", _s_path,
           {"length_m": 0.10, "amplitude_deg": 30.0}, {"length_m": (0.09, 0.12), "amplitude_deg": (-40.0, 40.0)}),
    Family("turn_narrow", "a turn combined with a narrowing to one corner", _turn,
           {"length_m": 0.10, "turn_deg": 15.0, "keep": 0.4, "side": 1},
           {"length_m": (0.08, 0.11), "turn_deg": (-20.0, 20.0), "keep": (0.35, 0.6), "side": (-1, 1)}),
)}

# The paper's four goals (goals/*.json, written for the 8 cm training tool) as family members.
PAPER = {
    "straight": ("straight", {"length_m": 0.10, "heading_deg": 0.0}),
    "v_shape": ("slide", {"length_m": 0.10, "offset_m": 0.03}),
    "tilt": ("narrow", {"length_m": 0.10, "over_m": 0.10, "keep": 0.25, "side": -1}),
    "tilt_back": ("narrow_widen", {"length_m": 0.10, "keep": 0.375, "side": -1}),
}


def draw(family: str, rng: np.random.Generator) -> dict:
    """Parameters of a random instance of the family."""
    params = {}
    for key, r in FAMILIES[family].ranges.items():
        params[key] = int(rng.choice(r)) if all(isinstance(v, int) for v in r) else float(rng.uniform(*r))
    return params


def goal_document(name: str, family: str, params: dict, width_m: float, table_height_m: float = 0.0) -> dict:
    """A goal file's content (ecs_runtime.planning.goals) for a tool of this width."""
    f = FAMILIES[family]
    lines = lines_for_width(f.build(params), width_m, table_height_m)
    shown = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in params.items())
    return {"name": name, "frame": "world", "epsilon_m": EPSILON_M,
            "description": f"{f.describe} (family {family}: {shown}; for a {width_m * 100:g} cm wide tool).",
            "lines": np.round(lines, 6).tolist()}


def write_goal(path: Path, document: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ",\n".join("  " + json.dumps(line) for line in document["lines"])
    head = {k: v for k, v in document.items() if k != "lines"}
    text = json.dumps(head, indent=1)[:-2] + ',\n "lines": [\n' + lines + "\n ]\n}\n"
    path.write_text(text)
    return path
