"""What a run leaves behind: summary.json, swept.png (desired vs realized swept area, top view, IoU) and
planner_inputs.npz (what the planner saw at each action)."""
from __future__ import annotations

import dataclasses
import json
import os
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
    # What the planner saw at each action (planner_inputs.npz): to replay its decisions offline, e.g. to check a
    # planner graph's precision against fp32 on real states (ecs_train.planner).
    planner_inputs: list[tuple] = dataclasses.field(default_factory=list)
    # Seconds on the stack's clock: arming the bridge, and the approach's moves (the arm's motion before any plan)
    startup_s: dict = dataclasses.field(default_factory=dict)
    # Where the run pressed its blade back onto the table after losing contact (runtime.contact_recoveries)
    recoveries: list[dict] = dataclasses.field(default_factory=list)
    # The goal scene's obstacles (config.Obstacle), outlined on the footprint picture
    obstacles: tuple = ()

    def add_measurement(self, index, T_world_ee, in_contact, line, force_n, scene) -> None:
        self.measurements.append({"index": index, "ee_position_m": np.asarray(T_world_ee)[:3, 3].round(5).tolist(),
                                  "in_contact": bool(in_contact), "force_n": round(float(force_n), 3),
                                  "line_world_m": None if line is None else np.asarray(line).round(5).tolist()})
        if scene is not None:
            self.scene = {"scene": scene.scene, "has_target": scene.has_target,
                          "mass_removed_pct": scene.mass_removed_pct,
                          "footprint_removed_pct": scene.footprint_removed_pct,
                          "obstacle_touched": scene.obstacle_touched,
                          "obstacle_peak_force_n": scene.obstacle_peak_force_n, "masks": scene_masks(scene)}

    def add_plan(self, index, action, cost, planning_ms, goal_index, predicted_line, probability,
                 stalled: bool) -> None:
        """stalled: planned with the stalled goal's search (runtime.mppi.stall_actions)."""
        self.plans.append({"index": index, "action": np.asarray(action).round(6).tolist(), "cost": float(cost),
                           "planning_ms": round(planning_ms, 2), "goal_index": goal_index,
                           "predicted_line_world_m": np.asarray(predicted_line).round(5).tolist(),
                           "predicted_contact_probability": round(probability, 4), "stalled": stalled})

    def add_planner_input(self, cloud_ee, wrench_history, T_world_ee, goal_window, warm_start, pivot, line_offset,
                          action) -> None:
        self.planner_inputs.append((np.asarray(cloud_ee, np.float32), np.asarray(wrench_history, float),
                                    np.asarray(T_world_ee, float), np.asarray(goal_window, float),
                                    np.asarray(warm_start, float), np.asarray(pivot, float),
                                    np.asarray(line_offset, float), np.asarray(action, float)))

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


def scene_masks(scene) -> dict | None:
    """The paste's top view at the start and now from a twin_scene_t: {"before", "after": (rows, cols) bool,
    "extent_m": (x0, x1, y0, y1)}, or None when it carries none."""
    rows, cols = scene.mask_rows, scene.mask_cols
    n = rows * cols
    if not scene.has_target or n <= 0 or len(scene.mask) * 8 < n or len(scene.footprint) * 8 < n:
        return None
    unpack = lambda b: np.unpackbits(np.frombuffer(bytes(b), np.uint8))[:n].reshape(rows, cols).astype(bool)  # noqa
    x0, y0 = scene.mask_origin_m
    c = scene.mask_cell_m
    return {"before": unpack(scene.footprint), "after": unpack(scene.mask),
            "extent_m": (x0, x0 + cols * c, y0, y0 + rows * c)}


def footprint_picture(masks: dict, scrape: dict, title: str, path: Path, goal_lines=(), obstacles=()) -> None:
    """The paste's footprint before and after, as the paper's appendix shows them, with the two scores; the goal's
    contact lines on the first, the scene's obstacles (hatched) on both."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.2), sharey=True)
    for line in goal_lines:
        axes[0].plot(line[:, 0], line[:, 1], color="tab:blue", linewidth=0.8)
    for obstacle in obstacles:
        (x, y, _), (sx, sy, _) = obstacle.center_m, obstacle.size_m
        for ax in axes:
            ax.add_patch(Rectangle((x - sx / 2, y - sy / 2), sx, sy, fill=False, hatch="///", edgecolor="tab:red",
                                   linewidth=0.6))
    left = masks["after"] & masks["before"]
    for ax, img, name in zip(axes, (masks["before"], np.where(left, 2, masks["after"].astype(int))),
                             ("before", "after (orange: left on the footprint)")):
        ax.imshow(img, origin="lower", extent=masks["extent_m"], cmap=matplotlib.colors.ListedColormap(
            ["white", "0.7", "tab:orange"][:int(img.max()) + 1]), interpolation="nearest")
        ax.contour(masks["before"], levels=[0.5], extent=masks["extent_m"], colors="k", linewidths=0.6)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    fig.suptitle(f"{title}: mass removed {scrape['mass_removed_pct']:.1f} %, footprint removed "
                 f"{scrape['footprint_removed_pct']:.1f} %", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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


# The arm's own time, on its clock: the move, the settle, and the settle_s dwell after it; everything else is ours
PHYSICS_PHASES = ("move", "settle", "dwell")


def own_ms(phases_ms: dict) -> float:
    """An action's wall ms outside the arm's own phases: the runtime's part of it."""
    return sum(v for k, v in phases_ms.items() if k not in PHYSICS_PHASES)


def action_phases(plans: list[dict]) -> dict:
    """Median wall ms of each phase of the executed actions, the median of everything but the arm's move, settle
    and dwell, the runtime's median CPU ms per action (all its threads), and actions per second of wall time while
    servoing."""
    timed = [p["phases_ms"] for p in plans if "phases_ms" in p]
    if not timed:
        return {}
    names = list(dict.fromkeys(name for t in timed for name in t))
    ours = [own_ms(t) for t in timed]
    figures = {"action_phases_ms_median": {k: round(float(np.median([t.get(k, 0.0) for t in timed])), 2)
                                           for k in names},
               "action_overhead_ms_median": round(float(np.median(ours)), 2),
               "actions_per_s": round(1e3 * len(timed) / sum(sum(t.values()) for t in timed), 3)}
    cpu = [p["cpu_ms"] for p in plans if "cpu_ms" in p]
    if cpu:
        figures["action_cpu_ms_median"] = round(float(np.median(cpu)), 2)
    return figures


PLANNER_INPUTS = "planner_inputs.npz"
FOOTPRINT = "footprint.png"  # the target's paste before and after (scrape scenes)
# warm_start and action: EE-frame twists; pivot: the EE-frame point MPPI's samples turned about (runtime.mppi.pivot).
# line_offset: the EE-frame offset added to every line the model gave (runtime.model.line_anchor).
PLANNER_INPUT_FIELDS = ("cloud_ee", "wrench_history", "T_world_ee", "goal_window", "warm_start", "pivot", "line_offset",
                        "action")


def write_planner_inputs(path: Path, rows: list[tuple]) -> None:
    """One array per field, stacked over the run's actions (cloud_ee float32 (N, P, 3), the rest float64)."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **{name: np.stack([r[i] for r in rows]) for i, name in enumerate(PLANNER_INPUT_FIELDS)})
    os.replace(tmp, path)


def write_report(record: RunRecord, run_dir: Path, reason: str, message: str, wall_s: float,
                 logged_events: int, twin_s: float | None = None) -> tuple[Path, Path | None]:
    value, goal_area, realized = run_iou(record)
    summary = {
        "goal": record.goal.name, "goal_file": record.goal.path, "scene": record.goal.scene, "model": record.model,
        "config": record.config_path, "overrides": record.overrides, "seed": record.seed,
        "exit_reason": reason, "message": message, "steps": len(record.plans),
        "stalled_steps": sum(p["stalled"] for p in record.plans), "contact_recoveries": record.recoveries,
        "wall_time_s": round(wall_s, 2),
        "startup_s": record.startup_s,
        "twin_time_s": None if twin_s is None else round(twin_s, 3),
        "iou": value, "goal_area_m2": goal_area.area, "realized_area_m2": realized.area,
        "goal_lines": len(record.goal.lines), "goal_reached": reason == "goal reached",
        "faults": [] if reason in ("goal reached",) else [{"reason": reason, "message": message}],
        "line_offset_mm": (np.round(1e3 * record.planner_inputs[0][PLANNER_INPUT_FIELDS.index("line_offset")], 2)
                           .tolist() if record.planner_inputs else None),
        "median_planning_ms": float(np.median([p["planning_ms"] for p in record.plans])) if record.plans else None,
        **action_phases(record.plans),
        "log": str(run_dir / "run.lcmlog"), "logged_events": logged_events,
        "measurements": record.measurements, "plans": record.plans,
    }
    if record.scene is not None and record.scene["has_target"]:
        summary["scrape"] = {k: record.scene[k] for k in ("mass_removed_pct", "footprint_removed_pct",
                                                          "obstacle_touched", "obstacle_peak_force_n")}
    summary = json.loads(json.dumps(summary, default=float), parse_constant=lambda c: None)
    path = run_dir / "summary.json"
    write_text_atomic(path, json.dumps(summary, indent=1, allow_nan=False) + "\n")
    pic = run_dir / "swept.png"
    try:  # a full disk, say: the summary is what matters, and it is written
        if record.planner_inputs:
            write_planner_inputs(run_dir / PLANNER_INPUTS, record.planner_inputs)
        picture(record, goal_area, realized, value, pic)
        masks = record.scene and record.scene.get("masks")
        if masks is not None:
            footprint_picture(masks, summary["scrape"], f"{record.goal.name} ({record.model})", run_dir / FOOTPRINT,
                              record.goal.lines, record.obstacles)
    except OSError:
        return path, None
    return path, pic
