"""What a run leaves behind: summary.json and swept.png (desired vs realized swept area, top view, IoU)."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from ecs_runtime.files import write_text_atomic
from ecs_runtime.planning.goals import Goal
from ecs_runtime.planning.iou import iou, swept_area


@dataclasses.dataclass
class RunRecord:
    goal: Goal
    model: str
    config_path: str
    overrides: list[str]
    seed: int | None = None  # MPPI's and the twin's
    measurements: list[dict] = dataclasses.field(default_factory=list)
    plans: list[dict] = dataclasses.field(default_factory=list)
    scene: dict | None = None

    def add_measurement(self, index, T_world_ee, in_contact, line, force_n, scene) -> None:
        self.measurements.append({"index": index, "ee_position_m": np.asarray(T_world_ee)[:3, 3].round(5).tolist(),
                                  "in_contact": bool(in_contact), "force_n": round(float(force_n), 3),
                                  "line_world_m": None if line is None else np.asarray(line).round(5).tolist()})
        if scene is not None:
            self.scene = {"scene": scene.scene, "has_target": scene.has_target,
                          "mass_removed_pct": scene.mass_removed_pct,
                          "footprint_removed_pct": scene.footprint_removed_pct,
                          "obstacle_touched": scene.obstacle_touched}

    def add_plan(self, index, action, cost, planning_ms, goal_index, predicted_line, probability) -> None:
        self.plans.append({"index": index, "action": np.asarray(action).round(6).tolist(), "cost": float(cost),
                           "planning_ms": round(planning_ms, 2), "goal_index": goal_index,
                           "predicted_line_world_m": np.asarray(predicted_line).round(5).tolist(),
                           "predicted_contact_probability": round(probability, 4)})

    def measured_lines(self) -> tuple[np.ndarray, np.ndarray]:
        lines = np.array([m["line_world_m"] if m["line_world_m"] is not None else np.zeros((2, 3))
                          for m in self.measurements]).reshape(-1, 2, 3)
        contact = np.array([m["in_contact"] and m["line_world_m"] is not None for m in self.measurements], bool)
        return lines, contact


def run_iou(record: RunRecord) -> tuple[float | None, object, object]:
    goal_area = swept_area(record.goal.lines)
    lines, contact = record.measured_lines()
    if len(lines) < 2:
        return None, goal_area, swept_area(np.zeros((0, 2, 3)))
    realized = swept_area(lines, contact)
    return iou(goal_area, realized), goal_area, realized


def picture(record: RunRecord, goal_area, realized, value, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from shapely.geometry import MultiPolygon, Polygon

    def polygons(geom):
        if isinstance(geom, Polygon):
            return [geom] if not geom.is_empty else []
        if isinstance(geom, MultiPolygon):
            return list(geom.geoms)
        return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon)]

    fig, ax = plt.subplots(figsize=(7, 6))
    for i, poly in enumerate(polygons(goal_area)):
        x, y = poly.exterior.xy
        ax.fill(x, y, color="tab:blue", alpha=0.25, label="desired swept area" if i == 0 else None)
    for i, poly in enumerate(polygons(realized)):
        x, y = poly.exterior.xy
        ax.fill(x, y, facecolor="none", edgecolor="tab:red", hatch="//", lw=1.2,
                label="realized swept area (measured)" if i == 0 else None)
    for i, line in enumerate(record.goal.lines):
        ax.plot(line[:, 0], line[:, 1], color="tab:blue", lw=1, label="goal lines" if i == 0 else None)
    lines, contact = record.measured_lines()
    for i, line in enumerate(lines[contact]):
        ax.plot(line[:, 0], line[:, 1], color="tab:red", lw=0.8, label="measured lines" if i == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, base frame)")
    ax.set_ylabel("y (m)")
    iou_text = f"IoU {value:.3f}" if value is not None else "IoU n/a"
    ax.set_title(f"{record.goal.name} — {record.model} — {iou_text}")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(record: RunRecord, run_dir: Path, reason: str, message: str, wall_s: float,
                 logged_events: int, twin_s: float | None = None) -> tuple[Path, Path | None]:
    value, goal_area, realized = run_iou(record)
    summary = {
        "goal": record.goal.name, "goal_file": record.goal.path, "scene": record.goal.scene, "model": record.model,
        "config": record.config_path, "overrides": record.overrides, "seed": record.seed,
        "exit_reason": reason, "message": message, "steps": len(record.plans), "wall_time_s": round(wall_s, 2),
        "twin_time_s": None if twin_s is None else round(twin_s, 3),
        "iou": value, "goal_area_m2": goal_area.area, "realized_area_m2": realized.area,
        "goal_lines": len(record.goal.lines), "goal_reached": reason == "goal reached",
        "faults": [] if reason in ("goal reached",) else [{"reason": reason, "message": message}],
        "median_planning_ms": float(np.median([p["planning_ms"] for p in record.plans])) if record.plans else None,
        "log": str(run_dir / "run.lcmlog"), "logged_events": logged_events,
        "measurements": record.measurements, "plans": record.plans,
    }
    if record.scene is not None and record.scene["has_target"]:
        summary["scrape"] = {k: record.scene[k] for k in ("mass_removed_pct", "footprint_removed_pct",
                                                          "obstacle_touched")}
    summary = json.loads(json.dumps(summary, default=float), parse_constant=lambda c: None)
    path = run_dir / "summary.json"
    write_text_atomic(path, json.dumps(summary, indent=1, allow_nan=False) + "\n")
    pic = run_dir / "swept.png"
    try:
        picture(record, goal_area, realized, value, pic)
    except OSError:  # a full disk, say: the summary is what matters, and it is written
        return path, None
    return path, pic
