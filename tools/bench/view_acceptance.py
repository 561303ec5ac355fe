#!/usr/bin/env python3
"""Every acceptance figure of the live view and the scale-out, each next to its target.

    .venv/bin/python tools/bench/view_acceptance.py [--pairs 6] [--runs 24] [--aa] [--no-hold] [--save FILE]
        [--skip record,live,alternating,ray,raystudy]

  record    one twin run of goals/straight.json with --record-view: each entity's rows in view.rrd (read back with
            Rerun's own reader) against what the run implies; ecs-view --log on the same log, events/s
  live      --pairs pairs of goals/straight.json runs (seeds 1..N) without and with a live `ecs-view --save` on the
            run's bus, the order alternating: the runtime's per-action time (whole, and outside the arm's move, settle
            and dwell) and its CPU per action, median per run; the median change over the pairs and their quartiles
            (figures: the host's drift between runs moves them by up to 20 %)
  alternating  --runs runs of goals/straight.json, each with a live `ecs-view --save` stopped and continued at every
            other action: the runtime's own per-action time and CPU with and without the view working, consecutive
            actions of one run compared (which parity has the view alternates by seed): each action against its
            two neighbours, the median with a bootstrap interval over runs (the target is judged here); --aa: the
            same with no view; --no-hold: ecs-view --no-hold; --save FILE: every action as JSON
  ray       tools/collect.py on the local path and on a two-node Ray cluster started on this host (`ray start`):
            the manifest's schema each way, transitions/s side by side
  raystudy  a 5-seed study of goals/tilt.json, local runner and Ray: per-seed IoUs equal

Not a test: it runs the twin for minutes.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tools" / "bench"))
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO))

from report import Report  # noqa: E402
from test_view import entity_rows, strips_per_row  # noqa: E402
from ecs_runtime import view  # noqa: E402
from ecs_runtime.config import EcsConfig, load_config  # noqa: E402
from ecs_runtime.planning.report import own_ms  # noqa: E402
from ecs_twin.study import run_result  # noqa: E402

BIN = REPO / ".venv" / "bin"


def run_goal(goal: str, seed: int, out_dir: Path, *extra: str) -> dict:
    args = [str(BIN / "ecs-runtime"), "--goal", str(REPO / "goals" / f"{goal}.json"), "--seed", str(seed),
            "--set", f'runtime.out_dir="{out_dir}"', *extra]
    proc = subprocess.run(args, capture_output=True, text=True, cwd=REPO)
    line, summary, run_dir = run_result(proc.stdout + proc.stderr)
    return {"rc": proc.returncode, "line": line, "summary": summary, "run_dir": run_dir}


def action_ms(summary: dict) -> float:
    """The runtime's median time per action: its phases (cloud, wrench, plan, ... publish) summed."""
    return statistics.median(sum(p["phases_ms"].values()) for p in summary["plans"])


def change(value: float, base: float) -> float:
    return 100.0 * (value / base - 1.0)


def median_quartiles(changes: list[float]) -> str:
    q1, _, q3 = statistics.quantiles(changes, n=4) if len(changes) > 1 else changes * 3
    return f"{statistics.median(changes):+.1f} % [{q1:+.1f} .. {q3:+.1f}]"


def spread(values: list[float], bases: list[float]) -> str:
    """Each pair's % change: the median and the quartiles."""
    return median_quartiles([change(v, b) for v, b in zip(values, bases)])


def change_interval(values: list[float], bases: list[float], statistic=np.median,
                    resamples: int = 4000) -> tuple[float, float, float]:
    """% change of statistic(values) against statistic(bases), and its 95 % bootstrap interval (each group resampled
    with replacement, seeded: the same data give the same interval)."""
    rng = np.random.default_rng(0)
    v, b = np.asarray(values, float), np.asarray(bases, float)
    draws = [change(statistic(rng.choice(v, len(v))), statistic(rng.choice(b, len(b)))) for _ in range(resamples)]
    low, high = np.percentile(draws, [2.5, 97.5])
    return change(statistic(v), statistic(b)), float(low), float(high)


def neighbour_effects(actions: list[tuple[float, bool]]) -> list[float]:
    """One run's actions in order, (own ms, whether the view worked): for each action whose two neighbours had the
    other state, the log of its time against its neighbours' (their logs' mean), signed so that a positive value says
    "slower with the view". A run's own pace (runs apart differ by up to 30 %) and a drift over seconds cancel."""
    out = []
    for (before, s0), (own, state), (after, s1) in zip(actions, actions[1:], actions[2:]):
        if s0 == s1 != state:
            effect = np.log(own) - 0.5 * (np.log(before) + np.log(after))
            out.append(float(effect if state else -effect))
    return out


def clustered_median_change(runs: list[list[float]], resamples: int = 4000) -> tuple[float, float, float]:
    """% change exp(median) - 1 of the pooled per-action effects, and its 95 % interval from a bootstrap over runs
    (a run's actions resampled together: they share its pace), seeded."""
    rng = np.random.default_rng(0)
    pooled = np.concatenate(runs)
    draws = [np.median(np.concatenate([runs[i] for i in rng.integers(0, len(runs), len(runs))]))
             for _ in range(resamples)]
    low, high = np.percentile(draws, [2.5, 97.5])
    return tuple(100.0 * (np.exp(x) - 1.0) for x in (np.median(pooled), low, high))


def part_record(report: Report, work: Path) -> None:
    print("record: goals/straight.json, seed 1, --record-view")
    run = run_goal("straight", 1, work / "record", "--record-view")
    if run["run_dir"] is None or not (run["run_dir"] / "view.rrd").exists():
        report.row("view.rrd written", "no", "yes", False)
        print("   ", run["line"])
        return
    steps = run["summary"]["steps"]
    horizon = load_config(EcsConfig, None, []).runtime.mppi.horizon
    goal_lines = run["summary"]["goal_lines"]
    rows, batches = entity_rows(run["run_dir"] / "view.rrd")
    expect = [("measured lines (one per action + the last)", view.MEASURED, rows[view.MEASURED], steps + 1),
              ("predicted rows (one per action)", view.PREDICTED, rows[view.PREDICTED], steps),
              ("cost / planning time / p(contact) rows", view.COST,
               min(rows[view.COST], rows[view.PLANNING_MS], rows[view.P_CONTACT]), steps),
              ("realized swept area rows", view.REALIZED_AREA, rows[view.REALIZED_AREA], steps + 1)]
    for name, _, got, want in expect:
        report.row(name, str(got), f"= {want}", got == want)
    per_row = set(strips_per_row(batches[view.PREDICTED]))
    report.row("predicted lines per action", str(sorted(per_row)), f"= {horizon} (T)", per_row == {horizon})
    goal_strips = strips_per_row(batches[view.GOAL_LINES])
    report.row("goal lines (static)", str(goal_strips), f"= [{goal_lines}]", goal_strips == [goal_lines])
    report.row("goal swept area (static)", str(rows[view.GOAL_AREA]), "= 1", rows[view.GOAL_AREA] == 1)
    for name, path in (("camera clouds", view.CLOUD), ("tool poses", view.TOOL)):
        report.row(name, str(rows[path]), f"> {steps}", rows[path] > steps)
    for path in view.WRENCH.values():
        report.row(f"{path} samples", str(rows[path]), f"> {steps}", rows[path] > steps)
    report.row("fault / status text events", str(rows[view.FAULTS]), ">= 1", rows[view.FAULTS] >= 1)
    t0 = time.monotonic()
    proc = subprocess.run([str(BIN / "ecs-view"), "--log", str(run["run_dir"] / "run.lcmlog"), "--save",
                           str(work / "again.rrd")], capture_output=True, text=True)
    wall = time.monotonic() - t0
    events = run["summary"]["logged_events"]
    same = proc.returncode == 0 and entity_rows(work / "again.rrd")[0] == rows
    report.row("ecs-view --log: same rows as --record-view", "yes" if same else "no", "yes", same)
    report.row("ecs-view --log: events/s (incl. start-up)", f"{events / wall:,.0f}", "figure", None)
    report.row("view.rrd size (MB)", f"{(run['run_dir'] / 'view.rrd').stat().st_size / 1e6:.1f}", "figure", None)


def part_live(report: Report, work: Path, pairs: int) -> None:
    url = "udpm://239.255.76.67:17931?ttl=0"
    print(f"live: {pairs} pairs of goals/straight.json runs on {url}, without / with a live ecs-view --save, in "
          "alternating order (the host's drift cancels within a pair)")
    without, with_view, seen, cpu_s, run_s, plan = [], [], [], [], [], ([], [])

    def viewed_run(seed: int) -> dict:
        viewer = subprocess.Popen([str(BIN / "ecs-view"), "--set", f"lcm.url={url}", "--save",
                                   str(work / f"live-{seed}.rrd")], stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True)
        time.sleep(4.0)  # its imports and the bus subscription, before the run starts
        t0 = time.monotonic()
        run = run_goal("straight", seed, work / "live", "--set", f"lcm.url={url}")
        run_s.append(time.monotonic() - t0)
        viewer.send_signal(signal.SIGTERM)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        out = viewer.communicate(timeout=60)[0]
        after = resource.getrusage(resource.RUSAGE_CHILDREN)  # only the viewer was reaped in between
        cpu_s.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
        seen.append(out.strip().splitlines()[-1] if out.strip() else "no output")
        return run

    overhead, cpu = ([], []), ([], [])
    for seed in range(1, pairs + 1):
        plain_first = seed % 2 == 1
        first = run_goal("straight", seed, work / "live", "--set", f"lcm.url={url}") if plain_first else \
            viewed_run(seed)
        second = viewed_run(seed) if plain_first else run_goal("straight", seed, work / "live", "--set",
                                                               f"lcm.url={url}")
        plain, viewed = (first, second) if plain_first else (second, first)
        for run in (plain, viewed):
            if not run["summary"].get("plans"):
                print("    run failed:", run["line"])
                return
        for k, run in enumerate((plain, viewed)):
            plan[k].append(statistics.median(p["phases_ms"]["plan"] for p in run["summary"]["plans"]))
            overhead[k].append(run["summary"]["action_overhead_ms_median"])
            cpu[k].append(run["summary"]["action_cpu_ms_median"])
        without.append(action_ms(plain["summary"]))
        with_view.append(action_ms(viewed["summary"]))
        print(f"    seed {seed} ({'alone first' if plain_first else 'viewed first'}): whole action {without[-1]:.1f} "
              f"-> {with_view[-1]:.1f} ms ({change(with_view[-1], without[-1]):+.1f} %), outside the arm's motion "
              f"{overhead[0][-1]:.1f} -> {overhead[1][-1]:.1f} ms ({change(overhead[1][-1], overhead[0][-1]):+.1f} "
              f"%), CPU {cpu[0][-1]:.1f} -> {cpu[1][-1]:.1f} ms; {seen[-1]}")
    a, b = statistics.median(without), statistics.median(with_view)
    report.row("whole action ms, runtime alone | live ecs-view beside it (median of runs)", f"{a:.1f} | {b:.1f}",
               "figure", None)
    report.row("change of the whole action's time, pairs' median [quartiles]", spread(with_view, without),
               "figure", None)
    # The runtime's own part of an action: the move, settle and dwell are the arm's time on its clock (on the twin
    # its simulated seconds; on hardware the arm's, whatever the load). Judged in part_alternating: runs apart, the
    # host's drift is as large as what is measured.
    report.row("runtime's own per-action time (outside the arm's move, settle, dwell): alone | viewed ms",
               f"{statistics.median(overhead[0]):.1f} | {statistics.median(overhead[1]):.1f}", "figure", None)
    report.row("change of the runtime's own per-action time, pairs' median [quartiles]",
               spread(overhead[1], overhead[0]), "figure", None)
    report.row("runtime's CPU per action: alone | viewed ms",
               f"{statistics.median(cpu[0]):.1f} | {statistics.median(cpu[1]):.1f}", "figure", None)
    report.row("change of the runtime's CPU per action, pairs' median [quartiles]", spread(cpu[1], cpu[0]), "figure",
               None)
    p0, p1 = statistics.median(plan[0]), statistics.median(plan[1])
    report.row("its planning phase alone: ms without | with the view",
               f"{p0:.1f} | {p1:.1f} ({change(p1, p0):+.1f} %)", "figure", None)
    share = statistics.median(c / r for c, r in zip(cpu_s, run_s))
    report.row("live view's CPU, share of one core over the run", f"{100 * share:.0f} %", "figure", None)
    got = all("messages" in s and not s.startswith("ecs-view: 0 ") for s in seen)
    report.row("live view received the runs' messages", "yes" if got else "no", "yes", got)


def part_alternating(report: Report, work: Path, runs: int, aa: bool = False, save: Path | None = None,
                     hold: bool = True) -> None:
    """One live ecs-view beside each run, stopped (SIGSTOP) and continued (SIGCONT) at every other action, on the
    planner status that says an action was sent: consecutive actions of one run, with and without the view working,
    are the pairs, so the host's drift over seconds and minutes cancels (runs apart, it moved a run's action time by
    up to 20 %). A continued view first works off what waited in its socket, up to an action's worth more: the
    "with" actions carry that too, so the change measured is, if anything, larger than a view's steady cost.
    aa: the same with no view (a sleeping process stopped and continued): the design's own bias, which should be 0.
    Judged on each action against its two neighbours (neighbour_effects), so that neither the runs' different paces
    nor their drift enter the interval; save: every run's actions as JSON."""
    import threading
    from ecs_runtime import channels, ecs_lcm
    from ecs_runtime.bus import open_bus
    url = "udpm://239.255.76.67:17932?ttl=0"
    print(f"live, alternating: {runs} runs of goals/straight.json on {url}, a live ecs-view --save stopped and "
          "continued at every other action")
    own_on, own_off, cpu_on, cpu_off, changes, effects, saved = [], [], [], [], [], [], []
    phase_ms: dict[tuple[str, bool], list[float]] = {}
    for seed in range(1, runs + 1):
        command = ([str(BIN / "ecs-view"), "--set", f"lcm.url={url}", "--save", str(work / f"alternating-{seed}.rrd"),
                    *([] if hold else ["--no-hold"])] if not aa else ["sleep", "3600"])
        viewer = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        time.sleep(4.0)  # its imports and the bus subscription, before the run starts
        bus, done = open_bus(url + "&recv_buf_size=2097152"), threading.Event()  # the stack's clouds reach it too
        running: dict[int, bool] = {}  # action index -> whether the view worked from its status to the next

        def on_status(_channel, data):
            msg = ecs_lcm.planner_status_t.decode(data)
            if not np.isfinite(msg.cost):  # the closing status: no action
                return
            # Which parity works alternates by seed: with no view at all and one parity, odd actions and even ones
            # differed by +4.1 % [-3.3 .. +11.2] over 12 runs; chance or a period-2 pattern in an action's time,
            # one fixed parity would count it as the view's
            work_now = (msg.action_index + seed) % 2 == 0
            viewer.send_signal(signal.SIGCONT if work_now else signal.SIGSTOP)
            running[msg.action_index] = work_now

        bus.subscribe(channels.PLANNER_STATUS, on_status)
        listener = threading.Thread(target=lambda: [bus.handle_timeout(50) for _ in iter(done.is_set, True)],
                                    daemon=True)
        listener.start()
        run = run_goal("straight", seed, work / "alternating", "--set", f"lcm.url={url}")
        done.set()
        listener.join()
        viewer.send_signal(signal.SIGCONT)
        viewer.send_signal(signal.SIGTERM)
        seen = viewer.communicate(timeout=60)[0].strip().splitlines()
        plans = run["summary"].get("plans", []) if run["summary"] else []
        if not plans:
            print("    run failed:", run["line"])
            return
        in_order = []  # (own ms, CPU ms, whether the view worked) of each action
        for k, plan in enumerate(plans[1:], start=1):  # action k's own phases follow action k-1's status
            if "phases_ms" not in plan or k - 1 not in running:
                continue
            in_order.append((own_ms(plan["phases_ms"]), plan["cpu_ms"], running[k - 1]))
            for name, v in plan["phases_ms"].items():
                phase_ms.setdefault((name, running[k - 1]), []).append(v)
        on, off = ([o for o, _, w in in_order if w is working] for working in (True, False))
        c_on, c_off = ([c for _, c, w in in_order if w is working] for working in (True, False))
        changes.append(change(statistics.median(on), statistics.median(off)))
        effects.append(neighbour_effects([(o, w) for o, _, w in in_order]))
        saved.append({"seed": seed, "actions": [{"own_ms": o, "view_working": w} for o, _, w in in_order]})
        own_on += on
        own_off += off
        cpu_on += c_on
        cpu_off += c_off
        print(f"    seed {seed}: {len(off)} actions without, {len(on)} with the view: outside the arm's motion "
              f"{statistics.median(off):.1f} -> {statistics.median(on):.1f} ms ({changes[-1]:+.1f} %), CPU "
              f"{statistics.median(c_off):.1f} -> {statistics.median(c_on):.1f} ms; "
              f"{seen[-1] if seen else 'no output'}")
    if save is not None:
        save.write_text(json.dumps({"view": not aa, "hold": hold, "runs": saved}, indent=1))
    # An action's own time is heavy-tailed on this host (a hiccup of the VM adds 100s of ms to one action: one run's
    # mean moved +60 % while its median did not), and runs apart differ in pace by up to 30 %: the target is judged on
    # each action against its neighbours (the median of those, its interval by runs), met only when the whole 95 %
    # interval is under 5 %. The pooled medians and the mean are figures.
    median_change, low, high = clustered_median_change(effects)
    report.row("alternating: change of the runtime's own per-action time against its neighbours, median [95 % "
               "interval by runs]", f"{median_change:+.1f} % [{low:+.1f} .. {high:+.1f}] "
               f"({sum(map(len, effects))} actions)", "< 5 % (the interval)", high < 5.0)
    median_change, low, high = change_interval(own_on, own_off)
    report.row("alternating: runtime's own per-action time without | with the view (median of actions, ms)",
               f"{statistics.median(own_off):.1f} | {statistics.median(own_on):.1f} ({len(own_off)} | {len(own_on)} "
               "actions)", "figure", None)
    report.row("alternating: the same, pooled medians' change [95 % interval]",
               f"{median_change:+.1f} % [{low:+.1f} .. {high:+.1f}]", "figure", None)
    mean_change, low, high = change_interval(own_on, own_off, np.mean)
    report.row("alternating: the same, mean [95 % interval]", f"{mean_change:+.1f} % [{low:+.1f} .. {high:+.1f}]",
               "figure", None)
    report.row("alternating: the same, runs' medians: median [quartiles]", median_quartiles(changes), "figure", None)
    names = list(dict.fromkeys(name for name, _ in phase_ms))
    print("    each phase, median ms without -> with the view: " + ", ".join(
        f"{n} {statistics.median(phase_ms[n, False]):.1f} -> {statistics.median(phase_ms[n, True]):.1f}"
        for n in names if (n, False) in phase_ms and (n, True) in phase_ms))
    median_change, low, high = change_interval(cpu_on, cpu_off)
    report.row("alternating: runtime's CPU per action without | with the view (median of actions, ms)",
               f"{statistics.median(cpu_off):.1f} | {statistics.median(cpu_on):.1f}", "figure", None)
    report.row("alternating: change of the runtime's CPU per action, median [95 % interval]",
               f"{median_change:+.1f} % [{low:+.1f} .. {high:+.1f}]", "figure", None)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=6)
    parser.add_argument("--runs", type=int, default=24, help="runs of the alternating part")
    parser.add_argument("--aa", action="store_true", help="the alternating part with no view: its own bias")
    parser.add_argument("--no-hold", action="store_true",
                        help="the alternating part with ecs-view --no-hold (no hold while the runtime plans)")
    parser.add_argument("--save", type=Path, help="the alternating part's actions as JSON")
    parser.add_argument("--skip", default="", help="comma-separated parts to skip")
    args = parser.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    report = Report()
    with tempfile.TemporaryDirectory(prefix="view-acceptance-") as tmp:
        work = Path(tmp)
        if "record" not in skip:
            part_record(report, work)
        if "live" not in skip:
            part_live(report, work, args.pairs)
        if "alternating" not in skip:
            part_alternating(report, work, args.runs, args.aa, args.save, hold=not args.no_hold)
        if "ray" not in skip or "raystudy" not in skip:
            from ray_acceptance import part_ray, part_ray_study
            if "ray" not in skip:
                part_ray(report, work)
            if "raystudy" not in skip:
                part_ray_study(report, work)
    return report.summary()


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
