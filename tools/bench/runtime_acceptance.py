#!/usr/bin/env python3
"""Every acceptance figure of the runtime issue, next to its target:

  .venv/bin/python tools/bench/runtime_acceptance.py [--skip-tests]

Runs ecs-runtime on the twin for the paper's four goals with the shipped model and with the rigid baseline (one run
each), the two scrape goals with the model; then the MPPI / SE(3) unit tests, the fault and bad-goal tests, and the
planning-time benchmark. Runs land in runs/ (summary.json, swept.png, run.lcmlog each).
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

from bench.report import Report  # noqa: E402

TARGETS = {"straight": 0.85, "v_shape": 0.85, "tilt": 0.70, "tilt_back": 0.70}


def run_goal(goal: str, *sets: str) -> dict:
    args = [sys.executable, "-m", "ecs_runtime.runtime", "--goal", str(ROOT / "goals" / f"{goal}.json")]
    for s in sets:
        args += ["--set", s]
    proc = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, timeout=900)
    line = [l for l in (proc.stdout + proc.stderr).splitlines() if l.startswith("ecs-runtime:")]
    match = re.search(r"summary (\S+summary\.json)", line[-1]) if line else None
    if not match:
        return {"iou": None, "exit_reason": f"no summary (exit {proc.returncode})", "steps": 0,
                "message": (proc.stderr.strip().splitlines() or [""])[-1]}
    summary = json.loads((ROOT / match.group(1)).read_text())
    summary["path"] = match.group(1)
    return summary


def fmt_iou(s: dict) -> str:
    return f"{s['iou']:.3f}" if s.get("iou") is not None else "n/a"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-tests", action="store_true")
    args = parser.parse_args(argv)
    rep = Report()
    print("paper goals on the twin (one run each):")
    for goal, target in TARGETS.items():
        model = run_goal(goal)
        rigid = run_goal(goal, "runtime.model.kind=rigid")
        for name, s in (("model", model), ("rigid", rigid)):
            print(f"    {goal} [{name}]: {s['exit_reason']}, {s['steps']} actions, IoU {fmt_iou(s)}, "
                  f"{s.get('path', s.get('message', ''))}")
        iou_m, iou_r = model.get("iou") or 0.0, rigid.get("iou") or 0.0
        rep.row(f"{goal}: IoU, shipped model", fmt_iou(model), f">= {target:.2f}", iou_m >= target)
        rep.row(f"{goal}: IoU, rigid baseline", fmt_iou(rigid), "(figure)", None)
        rep.row(f"{goal}: model above rigid", f"{iou_m - iou_r:+.3f}", "> 0", iou_m > iou_r)
    print("scrape goals (shipped model):")
    for goal in ("scrape_target", "scrape_obstacles"):
        s = run_goal(goal)
        print(f"    {goal}: {s['exit_reason']}, {s['steps']} actions, IoU {fmt_iou(s)}, {s.get('path', '')}")
        scrape = s.get("scrape") or {}
        rep.row(f"{goal}: mass removed", f"{scrape.get('mass_removed_pct', float('nan')):.1f} %", "(figure)", None)
        rep.row(f"{goal}: footprint removed", f"{scrape.get('footprint_removed_pct', float('nan')):.1f} %",
                "(figure)", None)
        rep.row(f"{goal}: touched an obstacle", str(scrape.get("obstacle_touched")), "(figure)", None)
    if not args.skip_tests:
        print("tests (MPPI, SE(3), goal files, faults on the twin):")
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rA", "tests/test_planning.py",
                               "tests/test_runtime.py"], capture_output=True, text=True, cwd=ROOT)
        for line in proc.stdout.splitlines():
            m = re.match(r"(PASSED|FAILED|ERROR) tests/(\S+)", line)
            if m:
                rep.row(m.group(2)[:58], m.group(1), "PASSED", m.group(1) == "PASSED")
    print("planning time:")
    subprocess.run([sys.executable, str(ROOT / "tools/bench/planning_bench.py")], cwd=ROOT)
    return rep.summary()


if __name__ == "__main__":
    sys.exit(main())
