#!/usr/bin/env python3
"""Every acceptance figure of twin time, each next to its target.

    .venv/bin/python tools/bench/twin_time_acceptance.py [--ci-runs 5] [--baseline REV] [--runs-per-goal 10]
        [--parallel 2] [--bench-seconds 60] [--skip ci,runs,seed,faults,stacks,bench]

  ci      fresh clones of HEAD (`git clone`, `CI=true bash .ci/run`): --ci-runs idle and as many beside two busy
          processes, default scheduler, no root priorities; the suite's wall time (and --baseline REV's, idle, once)
  runs    the four paper goals x --runs-per-goal on the twin beside two busy processes, --parallel stacks at once:
          every run's exit reason; timing faults (any stop but the task's own: goal, max steps, contact lost)
  seed    3 runs of goals/tilt.json with one --seed (ee_target_t equal to 1e-9, IoU to 4 decimals), 3 with others
  faults  SIGKILL of ecs-sim, firmware_bridge, ecs-ft; SIGSTOP of the stack; SIGSTOP of ecs-sim (tests/test_twin_time.py)
  stacks  two ecs-runtime runs started together (tests/test_twin_time.py)
  bench   tools/bench/twin_time.py: spurious faults per hour of twin time at 0, 2, 4 busy processes; real-time factor

Takes long (the defaults: hours); every part can be skipped or made smaller. Not a test.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tools" / "bench"))
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO))

from report import Report  # noqa: E402
from test_twin_time import ee_targets  # noqa: E402
from ecs_twin.study import run_result  # noqa: E402

PY = str(REPO / ".venv" / "bin" / "python")
GOALS = ("straight", "v_shape", "tilt", "tilt_back")
# A run that ends for any other reason than these ended on a fault (a dead or silent process, a stale input...).
TASK_REASONS = ("goal reached", "max steps", "contact lost", "model not finite", "model refused")


def busy(count: int):
    return [subprocess.Popen(["sh", "-c", "while :; do :; done"]) for _ in range(count)]


def fresh_clone_ci(rev: str, load: int) -> tuple[bool, float, str]:
    with tempfile.TemporaryDirectory() as tmp:
        clone = Path(tmp) / "ecs"
        subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True)
        subprocess.run(["git", "-C", str(clone), "checkout", "-q", rev], check=True)
        hogs = busy(load)
        t0 = time.monotonic()
        try:
            proc = subprocess.run(["bash", ".ci/run"], cwd=clone, capture_output=True, text=True,
                                  env={**__import__("os").environ, "CI": "true"})
        finally:
            for h in hogs:
                h.kill()
        out = (proc.stdout + proc.stderr).splitlines()
        tail = [line for line in out if "passed" in line or "failed" in line]
        failed = [line for line in out if line.startswith(("FAILED", "ERROR"))]
        if proc.returncode != 0:
            kept = Path(tempfile.mkdtemp(prefix="ecs-ci-failed-")) / "ci.log"
            kept.write_text(proc.stdout + proc.stderr)
            failed.append(f"log: {kept}")
        return proc.returncode == 0, time.monotonic() - t0, "; ".join(tail[-2:] + failed)


def run_goal(goal: str, seed: int | None, out_dir: Path, extra=()) -> dict:
    args = [str(REPO / ".venv" / "bin" / "ecs-runtime"), "--goal", str(REPO / "goals" / f"{goal}.json"),
            "--set", f'runtime.out_dir="{out_dir}"', "--set", "sim.realtime_factor=0", *extra]
    if seed is not None:
        args += ["--seed", str(seed)]
    t0 = time.monotonic()
    proc = subprocess.run(args, capture_output=True, text=True, cwd=REPO)
    line, summary, run_dir = run_result(proc.stdout + proc.stderr)
    return {"goal": goal, "rc": proc.returncode, "line": line, "summary": summary, "wall_s": time.monotonic() - t0,
            "run_dir": run_dir}


def pytest_rows(report: Report, selection: str, targets: dict[str, str]) -> None:
    proc = subprocess.run([PY, "-m", "pytest", "-q", "-s", "-rA", "tests/test_twin_time.py", "-k", selection],
                          capture_output=True, text=True, cwd=REPO)
    out = proc.stdout + proc.stderr
    for line in out.splitlines():
        if "killed: the runtime stopped" in line:
            print("   ", line.strip()[:150])
    for name, target in targets.items():
        passed = any(l.startswith("PASSED") and name in l for l in out.splitlines())
        report.row(name[:52], "pass" if passed else "fail", target, passed)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ci-runs", type=int, default=5)
    parser.add_argument("--baseline", default=None, help="also time one idle fresh-clone .ci/run at this revision")
    parser.add_argument("--runs-per-goal", type=int, default=10)
    parser.add_argument("--parallel", type=int, default=2, help="ecs-runtime stacks at once in the 'runs' part")
    parser.add_argument("--bench-seconds", type=float, default=60.0)
    parser.add_argument("--skip", default="", help="comma-separated parts to skip")
    parser.add_argument("--ci-loads", default="0,2", help="busy processes beside each batch of fresh-clone runs")
    parser.add_argument("--rev", default="HEAD", help="the revision the fresh clones check out")
    parser.add_argument("--busy", type=int, default=2,
                        help="busy processes the 'runs' part starts beside the stacks (0: the host is loaded already)")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for run folders and runs.jsonl; runs already in it are not run again (resume)")
    args = parser.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    report = Report(name_width=52)
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", args.rev], capture_output=True,
                          text=True).stdout.strip()

    if "ci" not in skip:
        print(f"fresh clone of {head[:10]}, CI=true bash .ci/run", flush=True)
        for load in (int(v) for v in args.ci_loads.split(",")):
            results = []
            for k in range(args.ci_runs):
                results.append(fresh_clone_ci(head, load))
                ok, wall, tail = results[-1]
                print(f"    [{k + 1}/{args.ci_runs}] {load} busy: {'pass' if ok else 'FAIL'} in {wall:.0f} s ({tail})",
                      flush=True)
            passed = sum(ok for ok, _, _ in results)
            report.row(f".ci/run passes, {load} busy processes", f"{passed} of {len(results)}",
                       f"{len(results)} of {len(results)}", passed == len(results))
            report.row(f".ci/run wall time, {load} busy (median s)",
                       f"{statistics.median(w for _, w, _ in results):.0f}", "-", None)
        if args.baseline:
            ok, wall, tail = fresh_clone_ci(args.baseline, 0)
            report.row(f".ci/run wall time at {args.baseline[:10]} (before), idle", f"{wall:.0f} s", "-", None)

    out_dir = args.out or Path(tempfile.mkdtemp(prefix="ecs-twin-time-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    if "runs" not in skip:
        done_path = out_dir / "runs.jsonl"
        results = [json.loads(line) for line in done_path.read_text().splitlines()] if done_path.exists() else []
        jobs = [g for g in GOALS for _ in range(args.runs_per_goal)]
        for r in results:
            if r["goal"] in jobs:
                jobs.remove(r["goal"])
        print(f"runs: {len(results)} already in {done_path}, {len(jobs)} to go, {args.parallel} at a time, "
              f"beside {args.busy} busy processes of its own", flush=True)
        hogs = busy(args.busy)
        started, already = time.monotonic(), len(results)

        def one(goal):
            r = run_goal(goal, None, out_dir)
            r["run_dir"] = str(r["run_dir"]) if r["run_dir"] else None
            with done_path.open("a") as f:
                f.write(json.dumps(r) + "\n")
            results.append(r)
            total, new = len(GOALS) * args.runs_per_goal, len(results) - already
            eta = (time.monotonic() - started) / new * (total - len(results))
            print(f"    [{len(results)}/{total}] {goal:<10} "
                  f"{r['summary'].get('exit_reason', 'no summary'):<14} {r['wall_s']:.0f} s; ETA {eta / 60:.0f} min",
                  flush=True)
            return r
        try:
            with ThreadPoolExecutor(max_workers=args.parallel) as pool:
                list(pool.map(one, jobs))
        finally:
            for h in hogs:
                h.kill()
        timing = 0
        for r in results:
            reason = r["summary"].get("exit_reason", "no summary")
            timing += reason not in TASK_REASONS
            iou = r["summary"].get("iou")
            print(f"    {r['goal']:<10} {reason:<14} IoU {iou if iou is None else round(iou, 3)}  "
                  f"{r['wall_s']:.0f} s wall, {r['summary'].get('twin_time_s')} s twin")
            if reason not in TASK_REASONS:
                print(f"        {r['line']}")
        report.row(f"runtime runs beside {args.busy} busy processes of its own ({len(results)})",
                   f"{timing} timing faults", "0", timing == 0)

    if "seed" not in skip:
        same = [run_goal("tilt", 1, out_dir) for _ in range(3)]
        other = [run_goal("tilt", s, out_dir) for s in (2, 3, 4)]
        targets = [ee_targets(r["run_dir"]) for r in same + other]
        ious = [round(r["summary"]["iou"], 4) for r in same + other]
        base = targets[0]
        equal = all(t.shape == base.shape and np.abs(t - base).max() <= 1e-9 for t in targets[1:3])
        diff = max((np.abs(t - base).max() if t.shape == base.shape else np.inf) for t in targets[1:3])
        report.row("tilt, same seed x3: ee_target_t max difference", f"{diff:.1e}", "<= 1e-9", equal)
        report.row("tilt, same seed x3: IoU", " / ".join(map(str, ious[:3])), "equal to 4 decimals",
                   len(set(ious[:3])) == 1)
        differ = all(t.shape != base.shape or np.abs(t - base).max() > 1e-6 for t in targets[3:])
        report.row("tilt, seeds 2, 3, 4: actions differ from seed 1", "yes" if differ else "no", "yes", differ)
        print(f"    IoU seeds 2-4: {ious[3:]}")

    if "faults" not in skip:
        pytest_rows(report, "(killed or stopped) and not killed_runtime", {
            "test_a_killed_process_ends_the_run_naming_it[ecs-sim]": "exit 1 naming it, < 1 s + stop",
            "test_a_killed_process_ends_the_run_naming_it[firmware_bridge]": "exit 1 naming it",
            "test_a_killed_process_ends_the_run_naming_it[ecs-ft]": "exit 1 naming it",
            "test_a_stopped_stack_pauses_and_the_run_goes_on": "run succeeds",
            "test_a_stopped_twin_is_a_fault_naming_the_twin": "fault naming the twin"})
    if "stacks" not in skip:
        pytest_rows(report, "two_stacks", {"test_two_stacks_at_once_keep_to_themselves": "both end, own logs"})
    if "bench" not in skip:
        import twin_time
        for load in (0, 2, 4):
            run = twin_time.one_run(args.bench_seconds, load)
            per_hour = len(run["faults"]) / max(run["twin_s"], 1e-9) * 3600.0
            report.row(f"spurious faults per twin hour, {load} busy", f"{per_hour:.1f}", "0", not run["faults"])
            report.row(f"twin real-time factor (factor 0, camera 10 Hz), {load} busy",
                       f"{run['twin_s'] / run['wall_s']:.2f}", "-", None)
    return report.summary()


if __name__ == "__main__":
    sys.exit(main())
