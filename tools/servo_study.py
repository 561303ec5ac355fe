#!/usr/bin/env python3
"""The servoing study: N seeded runs of every goal, for each model variant and each tool, on the twin.

    .venv/bin/python tools/servo_study.py [--goals paper,families] [--tools train_a,unseen] [--variants full,rigid]
        [--variant NAME:k=v;k=v] [--seeds 5] [--draws 0] [--parallel 2] [--runs-dir runs/study]
        [--out docs/servoing_study] [--set key=value] [--ray auto|ADDRESS]

Goals: goal sets (paper: the paper's four; families: one nominal instance of each family of ecs_twin.goal_families),
paper goal names or family names; --draws N adds N random instances of every family named (new goals each
--draw-seed). Each goal is written for each tool's width. Variants: full, rigid, fp32-rollout (--variants), and any
runtime config as --variant NAME:key=value;key=value (repeatable). Runs go to --runs-dir (runs.jsonl + the run folders); re-running skips the runs already there,
so a killed study resumes. Writes --out.{md,json,png}: IoU mean ± std and min per goal x tool x variant, the
figure (paper Fig. 5 b/c) and every run's exit reason; --report-only rewrites them from runs.jsonl. --ray runs each
run as a Ray task (ecs_twin.scale) with the same records, run folders and resumption.
"""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ecs_runtime.config import ConfigError, EcsConfig, load_config  # noqa: E402
from ecs_runtime.spatula import SpatulaError  # noqa: E402
from ecs_twin import scale, study  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--goals", default="paper", help="comma-separated goal sets, paper goals or families")
    parser.add_argument("--tools", default="train_a,unseen", help="comma-separated spatulas (names or files)")
    parser.add_argument("--variants", default="full,rigid", help="comma-separated: " + ", ".join(study.VARIANTS))
    parser.add_argument("--variant", action="append", default=[], metavar="NAME:KEY=VALUE[;KEY=VALUE]",
                        help="a variant by config (repeatable), e.g. 'wide:runtime.mppi.noise_sigma=[...]'")
    parser.add_argument("--seeds", type=int, default=5, help="seeded runs per goal, tool and variant")
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--draws", type=int, default=0, help="random instances per family named")
    parser.add_argument("--draw-seed", type=int, default=0)
    parser.add_argument("--parallel", type=int, default=study.default_parallel(), help="runs (stacks) at once")
    parser.add_argument("--runs-dir", type=Path, default=REPO / "runs" / "study")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "servoing_study", help="report prefix")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="config override for every run (repeatable)")
    parser.add_argument("--ray", metavar="auto|local|ADDRESS", help="run on a Ray cluster (the [scale] extra; auto: "
                        "the one `ray start` made on this host, local: a Ray for this job alone); --parallel is then "
                        "the cluster's CPUs")
    parser.add_argument("--report-only", action="store_true", help="only rewrite the report from runs.jsonl")
    study.add_source_arguments(parser)
    args = parser.parse_args(argv)
    try:
        variants = dict(study.parse_variant(v) for v in [*args.variants.split(","), *args.variant] if v)
        specs = study.goal_specs([g for g in args.goals.split(",") if g], args.draws, args.draw_seed)
        tools = [t for t in args.tools.split(",") if t]
        seeds = study.seeds_list(args.seeds, args.first_seed)
        config = load_config(EcsConfig, None, tuple(args.overrides))
        for name, overrides in variants.items():  # a bad key or value is one line now, not a failed run per job
            try:
                load_config(EcsConfig, None, (*args.overrides, *overrides))
            except ConfigError as exc:
                raise study.StudyError(f"variant {name!r}: {exc}") from None
        paths = study.write_goals(specs, tools, args.runs_dir, config.cell.table_height_m)
        records, source = study.open_study(args.runs_dir, args)
        ray = scale.connect(args.ray) if args.ray and not args.report_only else None
    except (study.StudyError, SpatulaError, ConfigError, scale.ScaleError) as exc:
        print(f"servo_study: {exc}", file=sys.stderr)
        return 2
    if not args.report_only:
        done = study.done_keys(records)
        jobs = study.plan_jobs(specs, tools, variants, seeds, done)
        where = scale.describe(ray) if ray else f"{args.parallel} at a time"
        print(f"study: {len(specs)} goals x {len(tools)} tools x {len(variants)} variants x {len(seeds)} seeds; "
              f"{len(records)} runs on record in {args.runs_dir}, {len(jobs)} to do, {where}", flush=True)
        bar, progress = study.progress_bar(len(jobs), "study")
        with bar:
            records += study.run_study(jobs, paths, args.runs_dir, variants, args.parallel, tuple(args.overrides),
                                       log=lambda m: print(m, flush=True), progress=progress, ray=ray,
                                       source=source)
    wanted = {(s.name, t, v, seed) for s in specs for t in tools for v in variants for seed in seeds}
    chosen = [r for r in records if (r["goal"], r["tool"], r["variant"], r["seed"]) in wanted]
    command = "tools/servo_study.py " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    meta = {"variants": {k: list(v) for k, v in variants.items()}, "overrides": args.overrides,
            "goals": {s.name: {"family": s.family, "params": s.params} for s in specs},
            "made at": study.sources(chosen)}
    for path in study.write_outputs(chosen, args.out, command, meta):
        print(f"study: wrote {path}")
    failed = sum(r["exit_reason"] != study.SUCCESS for r in chosen)
    print(f"study: {len(chosen)} runs, {failed} failed (not 'goal reached')")
    return 0


if __name__ == "__main__":
    sys.exit(main())
