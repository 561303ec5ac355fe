#!/usr/bin/env python3
"""The scraping study (the paper's Fig. 6): seeded runs of each scrape goal for each model variant, on the twin.

    .venv/bin/python tools/scrape_study.py [--goals scrape_target,scrape_obstacles] [--variants full,wrench-offset]
        [--variant NAME:k=v;k=v] [--seeds 5] [--parallel 2] [--runs-dir runs/scrape_study]
        [--out docs/scraping_study] [--set key=value] [--ray auto|ADDRESS] [--report-only]

Goals are goal files in goals/ (by name) or paths; the tool is cell.tool (train_a). Variants: full (the shipped
model), wrench-offset (Full with the wrench-offset compensation of the action, runtime.wrench_compensation), and any
runtime config as --variant NAME:key=value;... (a model trained with occlusion augmentation, or on the scraping
tool alone: NAME:runtime.model.onnx_dir=DIR). Resumable like the servoing study (runs.jsonl in --runs-dir).
Writes --out.{md,json,png}: per goal x variant the mass and footprint removed (mean ± std, min), the runs that
touched an obstacle, every failed run, the cost per action and the twin's real-time factor; prints each acceptance
figure of the scraping issue next to its target.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ecs_runtime.config import ConfigError, EcsConfig, load_config  # noqa: E402
from ecs_twin import scale, study  # noqa: E402

TARGETS = {"mass_removed_pct": 95.0, "footprint_removed_pct": 70.0}


def goal_path(name: str) -> Path:
    path = Path(name) if name.endswith(".json") else REPO / "goals" / f"{name}.json"
    if not path.exists():
        raise study.StudyError(f"goal {name}: no such goal file ({path})")
    return path


def summarise(records: list[dict]) -> list[dict]:
    latest = {(r["goal"], r["variant"], r["seed"]): r for r in records}
    cells: dict[tuple, list[dict]] = {}
    for (goal, variant, _), r in sorted(latest.items(), key=lambda kv: tuple(map(str, kv[0]))):
        cells.setdefault((goal, variant), []).append(r)
    rows = []
    for (goal, variant), rs in cells.items():
        scrape = [r.get("scrape") or {} for r in rs]
        row = {"goal": goal, "variant": variant, "runs": len(rs), "seeds": [r["seed"] for r in rs],
               "failed": sum(r["exit_reason"] != study.SUCCESS for r in rs),
               "faults": sum(r["exit_reason"] not in (study.SUCCESS, "max steps") for r in rs),
               "obstacle_touched": sum(bool(s.get("obstacle_touched")) for s in scrape),
               "obstacle_peak_force_n": round(max([s.get("obstacle_peak_force_n") or 0.0 for s in scrape]), 3),
               "footprint_pictures": [str(Path(r["run_dir"]) / "footprint.png") for r in rs
                                      if r.get("run_dir") and (Path(r["run_dir"]) / "footprint.png").exists()]}
        for key in TARGETS:
            v = np.array([s.get(key, 0.0) for s in scrape], float)  # a run without figures counts as nothing removed
            row[key] = {"mean": round(float(v.mean()), 2), "std": round(float(v.std()), 2),
                        "min": round(float(v.min()), 2), "runs": v.round(2).tolist()}
        walls = [r["run_wall_s"] / r["steps"] for r in rs if r.get("run_wall_s") and r.get("steps")]
        rtf = [r["twin_time_s"] / r["run_wall_s"] for r in rs if r.get("run_wall_s") and r.get("twin_time_s")]
        row["wall_s_per_action_median"] = round(float(np.median(walls)), 3) if walls else None
        row["realtime_factor_median"] = round(float(np.median(rtf)), 3) if rtf else None
        rows.append(row)
    return rows


def markdown(rows, records, command, meta, masks_name: str = "") -> str:
    out = ["# Scraping study", "", f"Made by `{command}`.", ""] + [f"- {k}: {v}" for k, v in meta.items()] + [""]
    out += ["Percent of the paste's mass and of its top-view footprint removed from where it lay (the twin's "
            "`sim.layout`), mean ± std (min) over seeded runs; runs that touched an obstacle; runs that did not reach "
            "the goal (their figures count as they stood). Wall time per action and the twin's real-time factor on "
            "this host, the twin running as fast as the lockstep allows.", "",
            "| goal | variant | mass removed % | footprint removed % | obstacle touched (peak N) | not reached | "
            "s/action | twin RTF |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        m, f = r["mass_removed_pct"], r["footprint_removed_pct"]
        out.append(f"| {r['goal']} | {r['variant']} | {m['mean']:.1f} ± {m['std']:.1f} ({m['min']:.1f}) | "
                   f"{f['mean']:.1f} ± {f['std']:.1f} ({f['min']:.1f}) | {r['obstacle_touched']}/{r['runs']} "
                   f"({r['obstacle_peak_force_n']:.2f}) | "
                   f"{r['failed']}/{r['runs']} | {r['wall_s_per_action_median']} | {r['realtime_factor_median']} |")
    out += ["", f"Footprint before and after, the first run of each goal and variant: `{masks_name}`.", ""]
    failed = [r for r in records if r["exit_reason"] != study.SUCCESS]
    out += ["", "## Runs that did not reach the goal", ""]
    out += [f"- {r['goal']} / {r['variant']} / seed {r['seed']}: {r['exit_reason']} — {r['line']}"
            for r in failed] or ["none"]
    return "\n".join(out) + "\n"


def figure(rows, path: Path) -> Path:
    """Two panels like the paper's Fig. 6: mass and footprint removed, bars per goal and variant, runs as dots."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    goals = list(dict.fromkeys(r["goal"] for r in rows))
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    by = {(r["goal"], r["variant"]): r for r in rows}
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    width = 0.8 / max(1, len(variants))
    for ax, key, title in zip(axes, TARGETS, ("Percent mass removed", "Percent footprint removed")):
        for j, v in enumerate(variants):
            xs = np.arange(len(goals)) + (j - (len(variants) - 1) / 2) * width
            cells = [by.get((g, v)) for g in goals]
            ax.bar(xs, [c[key]["mean"] if c else np.nan for c in cells], width * 0.9,
                   yerr=[c[key]["std"] if c else 0 for c in cells], capsize=2, label=v, alpha=0.8)
            for x, c in zip(xs, cells):
                if c:
                    ax.scatter([x] * len(c[key]["runs"]), c[key]["runs"], s=6, color="k", zorder=3)
        ax.axhline(TARGETS[key], color="r", lw=0.8, ls="--")
        ax.set_xticks(np.arange(len(goals)))
        ax.set_xticklabels(goals, fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_title(title, fontsize=9)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def masks_figure(rows, path: Path) -> Path | None:
    """The footprint pictures (footprint.png, before and after) of the first run of each goal and variant, stacked."""
    pictures = [(r["goal"], r["variant"], r["footprint_pictures"][0]) for r in rows if r["footprint_pictures"]]
    if not pictures:
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(pictures), 1, figsize=(8, 3.2 * len(pictures)), squeeze=False)
    for ax, (goal, variant, picture) in zip(axes[:, 0], pictures):
        ax.imshow(mpimg.imread(picture))
        ax.set_axis_off()
        ax.set_title(f"{goal} / {variant}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def report(rows) -> int:
    """Each acceptance figure of Full next to its target, every other variant's next to Full's on the same goal; the
    number of Full's that miss (the acceptance is Full's)."""
    misses = 0
    full = {r["goal"]: r for r in rows if r["variant"] == "full"}
    for r in rows:
        base = full.get(r["goal"])
        checks = [(f"{k} mean", r[k]["mean"], t, r[k]["mean"] >= t, base and base[k]["mean"])
                  for k, t in TARGETS.items()]
        checks += [("obstacle touched", f"{r['obstacle_touched']}/{r['runs']}", "0",
                    r["obstacle_touched"] == 0 or r["goal"] == "scrape_target",
                    base and f"{base['obstacle_touched']}/{base['runs']}"),
                   ("runs ended on a fault", f"{r['faults']}/{r['runs']}", "0", r["faults"] == 0,
                    base and f"{base['faults']}/{base['runs']}")]
        print(f"  {r['goal']:<18} {r['variant']:<14} {'obstacle peak force N':<26} "
              f"{r['obstacle_peak_force_n']!s:>10}  (figure)")
        for name, value, target, ok, full_value in checks:
            if r["variant"] == "full":
                misses += not ok
                judged = f"target {'>= ' if isinstance(target, float) else ''}{target!s:<6} {'PASS' if ok else 'FAIL'}"
            else:
                judged = f"Full {full_value}" if full_value is not None else "Full: no runs"
            print(f"  {r['goal']:<18} {r['variant']:<14} {name:<26} {value!s:>10}  {judged}")
        print(f"  {r['goal']:<18} {r['variant']:<14} {'wall s per action':<26} "
              f"{r['wall_s_per_action_median']!s:>10}  twin real-time factor {r['realtime_factor_median']}")
    return misses


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--goals", default="scrape_target,scrape_obstacles")
    parser.add_argument("--variants", default="full,wrench-offset",
                        help="comma-separated: " + ", ".join(study.VARIANTS))
    parser.add_argument("--variant", action="append", default=[], metavar="NAME:KEY=VALUE[;KEY=VALUE]")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--parallel", type=int, default=study.default_parallel())
    parser.add_argument("--runs-dir", type=Path, default=REPO / "runs" / "scrape_study")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "scraping_study")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--ray", metavar="auto|local|ADDRESS")
    parser.add_argument("--report-only", action="store_true")
    study.add_source_arguments(parser)
    args = parser.parse_args(argv)
    try:
        variants = dict(study.parse_variant(v) for v in [*args.variants.split(","), *args.variant] if v)
        for overrides in variants.values():
            load_config(EcsConfig, None, (*args.overrides, *overrides))
        config = load_config(EcsConfig, None, tuple(args.overrides))
        goals = {Path(g).stem: goal_path(g) for g in args.goals.split(",") if g}
        seeds = study.seeds_list(args.seeds, args.first_seed)
        records, source = study.open_study(args.runs_dir, args)
    except (study.StudyError, ConfigError) as exc:
        print(f"scrape_study: {exc}", file=sys.stderr)
        return 2
    tool = config.cell.tool
    runs_dir = args.runs_dir
    specs = [study.GoalSpec(name, "", {}) for name in goals]
    jobs = study.plan_jobs(specs, [tool], variants, seeds,
                           study.done_keys(records))
    if jobs and not args.report_only:
        print(f"scrape_study: {len(jobs)} runs to do, {args.parallel} at a time")
        ray = scale.connect(args.ray) if args.ray else None
        records += study.run_study(jobs, {(g, tool): p for g, p in goals.items()}, runs_dir, variants,
                                   args.parallel, tuple(args.overrides), ray=ray, source=source)
    records = [r for r in records if r["goal"] in goals and r["variant"] in variants]
    rows = summarise(records)
    command = "tools/scrape_study.py " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    meta = {"tool": tool, "variants": {k: list(v) for k, v in variants.items()}, "overrides": args.overrides,
            "layout": {k: v for k, v in vars(config.sim.layout).items()}, "made at": study.sources(records)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps({"command": command, **meta, "table": rows,
                                                         "runs": records}, indent=1, default=str))
    masks = masks_figure(rows, args.out.parent / f"{args.out.name}_masks.png")
    args.out.with_suffix(".md").write_text(markdown(rows, records, command, meta, masks.name if masks else "none"))
    if rows:
        figure(rows, args.out.with_suffix(".png"))
    print(f"scrape_study: wrote {args.out}.{{md,json,png}}")
    misses = report(rows)
    print(f"scrape_study: {misses} acceptance figure(s) of Full miss their target")
    return 0


if __name__ == "__main__":
    sys.exit(main())
