#!/usr/bin/env python3
"""Every acceptance figure of servoing on goals and tools nobody tuned on, each next to its target.

    .venv/bin/python tools/bench/servo_acceptance.py [--seeds 5] [--parallel 2] [--runs-dir runs/servo_acceptance]
        [--heldout-seed 2026] [--heldout-count 4] [--skip PARTS] [--report-only]

Parts, run in this order through the servoing study's runner (ecs_twin.study; resumable: a killed run of this
command goes on where it stopped), each run seeded:
  paper     the paper's four goals on train_a and on the unseen tool (goals at its width), learned model and rigid
  eq3       the paper's four goals on train_a with the paper's planner setting (Eq. 3 alone, white noise, samples
            turning about the EE, the goal file's lines alone, each reached by the prediction, the model's lines as
            they are)
  families  the nominal instance of every goal family (ecs_twin.goal_families) on train_a, learned model
  heldout   --heldout-count tools drawn from the generated family's ranges with --heldout-seed (not in the data
            set; tools/make_tool_family.py --out), straight and tilt at each tool's width, learned model and rigid
  time      planning time of one action (encode + MPPI + final rollout) with the shipped config against the paper's
            setting (Eq. 3, white noise, no stall search), interleaved on a recorded-like state
Writes docs/servoing_study.{md,json,png} from every run (--out to change). Not a test: it takes about an hour.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tools" / "bench"))
sys.path.insert(0, str(REPO))

from report import Report  # noqa: E402

from ecs_runtime.config import EcsConfig, load_config  # noqa: E402
from ecs_twin import study  # noqa: E402

PAPER_TARGETS = {"straight": 0.92, "v_shape": 0.90, "tilt": 0.80, "tilt_back": 0.80}
PAPER_SETTING = ("runtime.cost.length_weight=0.0", "runtime.mppi.noise_correlation=0.0", "runtime.mppi.stall_actions=0",
                 "runtime.mppi.pivot=ee", "runtime.goal_advance=predicted", "runtime.goal_spacing_m=0",
                 "runtime.model.line_anchor=none", "runtime.model.line_within_blade=false")


def cell(rows, goal, tool, variant):
    return next((r for r in rows if (r["goal"], r["tool"], r["variant"]) == (goal, tool, variant)), None)


def fmt(r) -> str:
    return "no runs" if r is None else f"{r['iou_mean']:.3f} (min {r['iou_min']:.3f}, {r['succeeded']}/{r['runs']})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--parallel", type=int, default=study.default_parallel())
    parser.add_argument("--runs-dir", type=Path, default=REPO / "runs" / "servo_acceptance")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "servoing_study")
    parser.add_argument("--heldout-seed", type=int, default=2026)
    parser.add_argument("--heldout-count", type=int, default=4)
    parser.add_argument("--skip", default="", help="comma-separated parts to skip")
    parser.add_argument("--report-only", action="store_true", help="no new runs: figures from the runs on record")
    study.add_source_arguments(parser)
    args = parser.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    config = load_config(EcsConfig)
    seeds = study.seeds_list(args.seeds)
    runs_dir = args.runs_dir
    try:
        records, source = study.open_study(runs_dir, args)
    except study.StudyError as exc:
        print(f"servo_acceptance: {exc}", file=sys.stderr)
        return 2
    variants = {"full": study.VARIANTS["full"], "rigid": study.VARIANTS["rigid"]}
    tool_dir = runs_dir / "heldout_tools"
    if "heldout" not in skip and not tool_dir.exists():
        subprocess.run([sys.executable, str(REPO / "tools" / "make_tool_family.py"), "--out", str(tool_dir),
                        "--set", f"collect.family.seed={args.heldout_seed}",
                        "--set", f"collect.family.count={args.heldout_count}"], check=True)
    heldout = sorted(str(p) for p in tool_dir.glob("*.json")) if tool_dir.exists() else []
    parts = {
        "paper": (study.goal_specs(["paper"]), ["train_a", "unseen"], variants),
        "eq3": (study.goal_specs(["paper"]), ["train_a"], {"eq3": PAPER_SETTING}),
        "families": (study.goal_specs(["families"]), ["train_a"], {"full": variants["full"]}),
        "heldout": (study.goal_specs(["straight", "tilt"]), heldout, variants),
    }
    for name, (specs, tools, vs) in parts.items():
        if name in skip or not tools:
            continue
        paths = study.write_goals(specs, tools, runs_dir, config.cell.table_height_m)
        jobs = study.plan_jobs(specs, tools, vs, seeds, study.done_keys(records))
        print(f"{name}: {len(jobs)} runs to do", flush=True)
        if jobs and not args.report_only:
            bar, progress = study.progress_bar(len(jobs), name)
            with bar:
                records += study.run_study(jobs, paths, runs_dir, vs, args.parallel, progress=progress,
                                           log=lambda m: print("   ", m, flush=True), source=source)
    wanted = [r for r in records if r["seed"] in seeds]
    meta = {"variants": {k: list(v) for k, v in {**variants, "eq3": PAPER_SETTING}.items()}, "seeds": seeds,
            "heldout_tools": [study.tool_label(t) for t in heldout], "config": "the shipped config (twin.toml)",
            "made at": study.sources(wanted)}
    for path in study.write_outputs(wanted, args.out, "tools/bench/servo_acceptance.py", meta):
        print(f"wrote {path}")
    rows = study.summarise(wanted)
    rep = Report(name_width=62)
    print("training tool (train_a):")
    for goal, target in PAPER_TARGETS.items():
        full, rigid = cell(rows, goal, "train_a", "full"), cell(rows, goal, "train_a", "rigid")
        ok = full is not None and full["iou_mean"] >= target and full["iou_min"] >= target - 0.05
        rep.row(f"{goal}: learned model, mean (min)", fmt(full), f">= {target} (min >= {target - 0.05:.2f})", ok)
        margin = None if full is None or rigid is None else full["iou_mean"] - rigid["iou_mean"]
        rep.row(f"{goal}: rigid {fmt(rigid)}; learned above rigid by", "-" if margin is None else f"{margin:+.3f}",
                ">= +0.03", margin is not None and margin >= 0.03)
    print("unseen tool (goals at its width):")
    for goal in PAPER_TARGETS:
        full, rigid = cell(rows, goal, "unseen", "full"), cell(rows, goal, "unseen", "rigid")
        ok = full is not None and rigid is not None and full["iou_mean"] >= 0.80 and full["iou_mean"] > rigid["iou_mean"]
        rep.row(f"{goal}: learned (rigid {fmt(rigid)})", fmt(full), ">= 0.80, above rigid", ok)
    print("goal families (train_a, learned model):")
    for spec in parts["families"][0]:
        r = cell(rows, spec.name, "train_a", "full")
        stalled = None if r is None else r["runs"] - r["succeeded"]
        rep.row(f"{spec.name}: mean (min, reached)", fmt(r), ">= 0.80, none stalled",
                r is not None and r["iou_mean"] >= 0.80 and stalled == 0)
    print(f"held-out tools ({len(heldout)} drawn with seed {args.heldout_seed}):")
    rep.row("held-out tools drawn", str(len(heldout)), ">= 4", len(heldout) >= 4)
    for tool in heldout:
        label = study.tool_label(tool)
        for goal, target in (("straight", 0.85), ("tilt", 0.70)):
            full, rigid = cell(rows, goal, label, "full"), cell(rows, goal, label, "rigid")
            ok = full is not None and rigid is not None and full["iou_mean"] >= target and \
                full["iou_mean"] > rigid["iou_mean"]
            rep.row(f"{label} {goal}: learned (rigid {fmt(rigid)})", fmt(full), f">= {target}, above rigid", ok)
    print("the paper's planner setting (Eq. 3 alone, white noise, samples about the EE) beside the shipped config, train_a:")
    for goal in PAPER_TARGETS:
        eq3, full = cell(rows, goal, "train_a", "eq3"), cell(rows, goal, "train_a", "full")
        rep.row(f"{goal}: Eq. 3 setting / shipped", f"{fmt(eq3)} / {full['iou_mean']:.3f}" if full else fmt(eq3),
                "-", None)
    faults = [r for r in wanted if r["exit_reason"] not in (study.SUCCESS, "max steps")]
    rep.row("runs that ended on a fault", f"{len(faults)} of {len(wanted)}", "0", not faults)
    for r in faults:
        print(f"    {r['goal']} / {study.tool_label(r['tool'])} / {r['variant']} / seed {r['seed']}: {r['line']}")
    max_steps = [r for r in wanted if r["exit_reason"] == "max steps"]
    rep.row("runs that stopped at max steps (listed below)", f"{len(max_steps)} of {len(wanted)}", "listed", None)
    for r in max_steps:
        print(f"    {r['goal']} / {study.tool_label(r['tool'])} / {r['variant']} / seed {r['seed']}: IoU "
              f"{r['iou'] if r['iou'] is None else round(r['iou'], 3)}")
    if "time" not in skip:
        from speed_acceptance import planner_fns
        from ecs_train.planner import interleaved_median_ms
        from ecs_runtime.config import load_config as load
        paper = load(EcsConfig, None, PAPER_SETTING)
        rc = config.runtime
        fns = {"paper setting": planner_fns(paper, rc.mppi.num_samples, rc.mppi.horizon, rc.model.threads,
                                            rc.mppi.iterations)[1],
               "shipped config": planner_fns(config, rc.mppi.num_samples, rc.mppi.horizon, rc.model.threads,
                                             rc.mppi.iterations)[1]}
        ms = interleaved_median_ms(fns, 15)
        ratio = ms["shipped config"] / ms["paper setting"]
        rep.row("planning per action: paper setting / shipped config",
                f"{ms['paper setting']:.1f} / {ms['shipped config']:.1f} ms", "-", None)
        rep.row("planning per action, shipped config / paper setting", f"{ratio:.2f}x", "<= 2x", ratio <= 2.0)
    return rep.summary()


if __name__ == "__main__":
    sys.exit(main())
