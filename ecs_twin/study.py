"""The servoing study (paper Sec. 4.2, Fig. 5 b/c): seeded ecs-runtime runs of every goal x tool x model variant on
the twin, several stacks at once, resumable; a table, a figure and every run's exit reason.

Each run is one `ecs-runtime --goal FILE --seed S` with the variant's and the tool's config overrides, in its own
stack (twin time makes a run depend only on goal, config and seed, not on the host's load). Goals are made per tool
from their family description (ecs_twin.goal_families), so a narrower tool gets the same goal at its own width. A run
that ends on anything but "goal reached" is a failed run and is shown as one; its IoU still counts in the figures
(what it swept before it stopped).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ecs_runtime.calibration.files import ft_tool, write_ft
from ecs_runtime.config import EcsConfig, load_config
from ecs_runtime.spatula import load_spatula
from ecs_twin import goal_families as gf

VARIANTS = {  # model variants: the runtime config that makes each
    "full": (),
    "rigid": ("runtime.model.kind=rigid",),
    "fp32-rollout": ("runtime.model.planner_graph=false",),  # the full rollout graph instead of the planner graph
    "wrench-offset": ("runtime.wrench_compensation=true",),  # the paper's Full + wrench-offset action compensation
}
# "families": one nominal instance of each family that is not already a paper goal (straight is)
GOAL_SETS = {"paper": tuple(gf.PAPER), "families": tuple(f for f in gf.FAMILIES if f != "straight")}
SUCCESS = "goal reached"
# Exit reasons that are no outcome of the run: the runtime wrote no summary (it did not start, or died before one),
# or its log could not be written (a full disk). A resumed study does these runs again.
UNFINISHED = ("no run", "disk")
# A run writes ~50-100 MB (run.lcmlog); below this much free space in the runs folder no run is started, so a
# filling disk stops the study with what it has instead of recording every remaining run as "no run".
MIN_FREE_BYTES = 1 << 30
REPO = Path(__file__).resolve().parents[1]
# Tracked paths whose edits cannot move a run: the reports the studies write (a resumed study rewrites them).
REPORT_PATHS = ("docs",)


class StudyError(ValueError):
    """A study that cannot be run as asked; the message names the problem."""


@dataclasses.dataclass(frozen=True)
class GoalSpec:
    name: str
    family: str
    params: dict


@dataclasses.dataclass(frozen=True)
class Job:
    goal: str
    tool: str
    variant: str
    seed: int

    @property
    def key(self) -> tuple:
        return self.goal, self.tool, self.variant, self.seed


@dataclasses.dataclass(frozen=True)
class Source:
    """The tree a study's runs import (the editable install: each run imports it as it is when the run starts)."""
    commit: str  # HEAD, or "unknown" outside a git checkout
    edits: tuple[str, ...]  # tracked files changed against HEAD (outside REPORT_PATHS)
    fingerprint: str  # changes with the commit and with any edit of those files

    @property
    def label(self) -> str:
        return self.commit[:12] + (f" with {len(self.edits)} uncommitted edits" if self.edits else "")

    def record(self) -> dict:
        return {"commit": self.commit, "edits": list(self.edits), "fingerprint": self.fingerprint}


def source_state(repo: Path = REPO) -> Source:
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, check=True,
                              timeout=30).stdout
    try:
        commit = git("rev-parse", "HEAD").strip()
        paths = ["--", ".", *(f":(exclude){p}" for p in REPORT_PATHS)]
        edits = tuple(git("diff", "HEAD", "--name-only", *paths).split())
        diff = git("diff", "HEAD", *paths) if edits else ""
    except (OSError, subprocess.SubprocessError):  # an installed copy with no checkout: nothing to tell apart
        return Source("unknown", (), "unknown")
    return Source(commit, edits, hashlib.sha256((commit + "\n" + diff).encode()).hexdigest()[:16])


def open_records(runs_dir: Path, source: Source, allow_dirty: bool = False, mixed_sources: bool = False
                 ) -> list[dict]:
    """The runs on record in runs_dir, for a study about to run more at `source`. Refused (StudyError): a tree with
    uncommitted edits (no commit names what its runs measured) unless allow_dirty; records made at another tree
    (a resumed study would report two trees' runs as one) unless mixed_sources."""
    if source.edits and not allow_dirty:
        shown = ", ".join(source.edits[:4]) + (f" and {len(source.edits) - 4} more" if len(source.edits) > 4 else "")
        raise StudyError(f"the checkout has uncommitted edits ({shown}): its runs would measure a tree no commit "
                         "names; commit them first, or pass --allow-dirty (each record names the edited files)")
    records = load_records(Path(runs_dir) / "runs.jsonl")
    others = sources([r for r in records if (r.get("source") or {}).get("fingerprint") != source.fingerprint])
    if others and not mixed_sources:
        made_at = "; ".join(f"{n} at {label}" for label, n in others.items())
        raise StudyError(f"{Path(runs_dir) / 'runs.jsonl'}: {sum(others.values())} of its {len(records)} runs were "
                         f"made at another tree ({made_at}), not at {source.label}: resuming would report two "
                         "trees' runs as one study; use a new --runs-dir, or pass --mixed-sources to keep them")
    return records


def open_study(runs_dir: Path, args) -> tuple[list[dict], Source]:
    """For a study command's parsed arguments (add_source_arguments' flags, and report_only where it has one): the
    runs on record and the tree its new runs will name; open_records' refusals, except for a report alone."""
    source = source_state()
    if getattr(args, "report_only", False):
        return load_records(Path(runs_dir) / "runs.jsonl"), source
    return open_records(runs_dir, source, args.allow_dirty, args.mixed_sources), source


def add_source_arguments(parser) -> None:
    """The study commands' two flags for open_records."""
    parser.add_argument("--allow-dirty", action="store_true",
                        help="run with uncommitted edits in the checkout (each record names the edited files)")
    parser.add_argument("--mixed-sources", action="store_true",
                        help="resume a runs folder that holds runs another tree made, and report them together")


def sources(records: list[dict]) -> dict[str, int]:
    """How many of the records each tree made (a report says what it measured)."""
    counts: dict[str, int] = {}
    for r in records:
        made = r.get("source")
        label = Source(made["commit"], tuple(made["edits"]), "").label if made else "a tree not on record"
        counts[label] = counts.get(label, 0) + 1
    return counts


def parse_variant(text: str) -> tuple[str, tuple[str, ...]]:
    """'name' (a known variant) or 'name:key=value;key=value' (a variant by config; values may hold commas)."""
    name, _, rest = text.partition(":")
    if not rest:
        if name not in VARIANTS:
            raise StudyError(f"variant {name!r}: not one of {', '.join(VARIANTS)}; give others as "
                             "NAME:key=value[;key=value]")
        return name, VARIANTS[name]
    overrides = tuple(o.strip() for o in rest.split(";") if o.strip())
    bad = [o for o in overrides if "=" not in o]
    if not name or bad:
        raise StudyError(f"variant {text!r}: expected NAME:key=value[;key=value]")
    return name, overrides


def goal_specs(names: list[str], draws: int = 0, seed: int = 0) -> list[GoalSpec]:
    """Goal set names (paper, families), paper goal names or family names (their nominal instance); plus `draws`
    random instances of every family named (through a set or directly), drawn with this seed."""
    specs, families = [], []
    for name in names:
        for item in GOAL_SETS.get(name, (name,)):
            if item in gf.PAPER:
                family, params = gf.PAPER[item]
                specs.append(GoalSpec(item, family, params))
            elif item in gf.FAMILIES:
                specs.append(GoalSpec(f"{item}", item, dict(gf.FAMILIES[item].nominal)))
                families.append(item)
            else:
                raise StudyError(f"goal {item!r}: not a goal set ({', '.join(GOAL_SETS)}), a paper goal "
                                 f"({', '.join(gf.PAPER)}) or a family ({', '.join(gf.FAMILIES)})")
    rng = np.random.default_rng(seed)
    for family in families:
        for k in range(draws):
            specs.append(GoalSpec(f"{family}_draw{k + 1}", family, gf.draw(family, rng)))
    names_seen = [s.name for s in specs]
    if len(set(names_seen)) != len(names_seen):  # a paper goal and its family's nominal instance may coincide
        specs = list({s.name: s for s in specs}.values())
    return specs


def tool_label(tool: str) -> str:
    """A shipped spatula's name, or a spatula file's stem."""
    return Path(tool).stem if tool.endswith(".json") or "/" in tool else tool


def write_goals(specs: list[GoalSpec], tools: list[str], out_dir: Path, table_height_m: float) -> dict:
    """Writes each goal for each tool's width under out_dir/goals/<tool>/; {(goal, tool): path}."""
    paths = {}
    labels = [tool_label(t) for t in tools]
    if len(set(labels)) != len(labels):
        raise StudyError(f"tools {tools}: two of them share the name {max(labels, key=labels.count)!r}")
    for tool, label in zip(tools, labels):
        width = load_spatula(tool).width_m
        for spec in specs:
            doc = gf.goal_document(spec.name, spec.family, spec.params, width, table_height_m)
            paths[spec.name, tool] = gf.write_goal(Path(out_dir) / "goals" / label / f"{spec.name}.json", doc)
    return paths


def done_keys(records: list[dict]) -> set[tuple]:
    """The runs on record that a resumed study skips: all but the UNFINISHED."""
    return {(r["goal"], r["tool"], r["variant"], r["seed"]) for r in records if r["exit_reason"] not in UNFINISHED}


def plan_jobs(specs, tools, variants, seeds, done_keys=frozenset()) -> list[Job]:
    return [Job(s.name, t, v, seed) for s in specs for t in tools for v in variants for seed in seeds
            if (s.name, t, v, seed) not in done_keys]


def runtime_command() -> list[str]:
    here = Path(sys.executable).parent / "ecs-runtime"
    found = str(here) if here.exists() else shutil.which("ecs-runtime")
    if not found:
        raise StudyError("ecs-runtime is not installed next to this Python or on PATH (make setup)")
    return [found]


_calibrating = threading.Lock()


def tool_ft_calibration(tool: str, runs_dir: Path, overrides: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The override pointing a run with this tool at an F/T calibration made with it: none where the configured one
    was (or the overrides name one), else one made on the in-process twin as collect.py calibrates each tool, kept
    in runs_dir/calib/ for the tool's later runs. The runtime refuses a calibration made with another tool."""
    if any(o.split("=", 1)[0].strip() == "calibration.ft_file" for o in overrides):
        return ()
    config = load_config(EcsConfig, overrides=[f'cell.tool="{tool}"'])
    name = load_spatula(tool).name
    if ft_tool(Path(config.calibration.ft_file)) in (None, name):
        return ()
    path = Path(runs_dir).resolve() / "calib" / f"ft_{name}.toml"
    with _calibrating:
        if not path.exists():
            from ecs_twin.collection import calibrate_ft_in_process
            from ecs_twin.twin import Twin

            twin = Twin(config)
            twin.reset(0, tool, "empty")
            sol = calibrate_ft_in_process(twin, config.calibrate.ft_center_m, config.calibrate.ft_poses_deg)
            write_ft(path, sol, made_with=f"the in-process twin (ecs_twin.study), {sol.poses} poses", tool=name)
    return (f'calibration.ft_file="{path}"',)


def run_job(job: Job, goal_path: Path, runs_dir: Path, overrides: tuple[str, ...], extra: tuple[str, ...] = (),
            timeout_s: float = 3600.0) -> dict:
    """One seeded run; its record (exit reason, IoU, steps, times, run folder)."""
    out = Path(runs_dir) / "runs"
    args = runtime_command() + ["--goal", str(goal_path), "--seed", str(job.seed),
                                "--set", f'runtime.out_dir="{out}"', "--set", "sim.realtime_factor=0",
                                "--set", f'cell.tool="{job.tool}"']
    extra = (*extra, *tool_ft_calibration(job.tool, runs_dir, (*overrides, *extra)))
    for o in (*overrides, *extra):
        args += ["--set", o]
    t0 = time.monotonic()
    try:
        proc = subprocess.run(args, capture_output=True, text=True, timeout=timeout_s)
        text, rc = proc.stdout + proc.stderr, proc.returncode
    except subprocess.TimeoutExpired as exc:
        text, rc = f"ecs-runtime: timed out after {timeout_s:.0f} s\n{exc.stdout or ''}", -1
    line, summary, run_dir = run_result(text)
    return {**dataclasses.asdict(job), "rc": rc, "exit_reason": summary.get("exit_reason") or "no run",
            "iou": summary.get("iou"), "steps": summary.get("steps"), "twin_time_s": summary.get("twin_time_s"),
            "run_wall_s": summary.get("wall_time_s"), "scrape": summary.get("scrape"),
            "wall_s": round(time.monotonic() - t0, 1), "run_dir": str(run_dir) if run_dir else None, "line": line,
            "overrides": list(overrides) + list(extra)}


def run_result(output: str) -> tuple[str, dict, Path | None]:
    """ecs-runtime's output -> (its one result line, its summary.json ({} if none), its run folder or None)."""
    line = next((l for l in output.splitlines() if l.startswith("ecs-runtime:")), output.strip()[-300:] or
                "no result")
    summary_path = line.split("summary ")[-1].split(";")[0].strip() if "summary " in line else None
    if not summary_path or not Path(summary_path).exists():
        return line, {}, None
    return line, json.loads(Path(summary_path).read_text()), Path(summary_path).parent


def load_records(path: Path) -> list[dict]:
    if not Path(path).exists():
        return []
    records = []
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:  # a line cut by a kill: that run is redone
            print(f"study: {path}:{n}: unreadable record skipped (the run will be redone)", file=sys.stderr)
    return records


def run_study(jobs: list[Job], goal_paths: dict, runs_dir: Path, variants: dict, parallel: int,
              extra: tuple[str, ...] = (), log=print, progress=None, ray=None, source: Source | None = None,
              repo: Path = REPO) -> list[dict]:
    """Runs the jobs `parallel` at a time (or as tasks on a Ray cluster: ray, from ecs_twin.scale.connect), appending
    each record to runs_dir/runs.jsonl as it ends; progress(record) after each (a progress bar, say), else a line to
    log. The records and run folders are the same either way. Each record names the tree it ran (source, the
    repo's state when the study started); once the repo is no longer that tree, no more runs are started."""
    runs_dir = Path(runs_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    lock, done, t0 = threading.Lock(), [], time.monotonic()
    source = source or source_state(repo)

    def finish(record: dict) -> dict:
        record = {**record, "source": source.record()}
        with lock:
            with (runs_dir / "runs.jsonl").open("a") as f:
                f.write(json.dumps(record) + "\n")
            done.append(record)
            if progress is not None:
                progress(record)
                return record
            elapsed = time.monotonic() - t0
            eta = elapsed / len(done) * (len(jobs) - len(done))
            iou = "-" if record["iou"] is None else f"{record['iou']:.3f}"
            log(f"study: {len(done)}/{len(jobs)} {record['goal']} {record['tool']} {record['variant']} seed "
                f"{record['seed']}: {record['exit_reason']}, IoU {iou} ({record['wall_s']:.0f} s); elapsed "
                f"{elapsed / 60:.1f} min, eta {eta / 60:.1f} min")
        return record

    stopped = threading.Event()

    def stopping(what: str) -> bool:
        """Whether no more runs may be recorded (said once, whichever worker finds it first): a filling disk, or a
        checkout that is no longer the tree the records name."""
        if stopped.is_set():
            return True
        free = shutil.disk_usage(runs_dir).free
        if free < MIN_FREE_BYTES:
            why = f"{free / 1e6:.0f} MB free in {runs_dir} (a run writes up to ~100 MB); free some space"
        else:
            now = source_state(repo)
            if now.fingerprint == source.fingerprint:
                return False
            why = (f"the checkout changed while the study ran ({source.label} -> {now.label}; a run imports the tree "
                   "as it is when it starts)")
        with lock:
            if not stopped.is_set():
                stopped.set()
                log(f"study: {why}: no more runs {what}; run the study again to do the {len(jobs) - len(done)} left")
        return True

    if ray is not None:
        from ecs_twin import scale

        def tool_text(tool: str) -> str | None:  # a tool file travels with its task; a shipped name is on every node
            return Path(tool).read_text() if tool != tool_label(tool) else None

        items = [(job, Path(goal_paths[job.goal, job.tool]).read_text(), tool_text(job.tool), variants[job.variant],
                  tuple(extra)) for job in jobs]

        def lost(item, message: str) -> None:  # not recorded: a re-run (resume) does it again
            job = item[0]
            log(f"study: {job.goal} {job.tool} {job.variant} seed {job.seed}: lost on Ray ({message}); "
                "run the study again to redo it")

        # The tasks are all submitted at once: what is checked is each result's place here (the rest are cancelled)
        results = scale.imap_unordered(ray, scale.study_task, items, on_error=lost)
        for result in results:
            if stopping("recorded"):
                results.close()
                break
            if result is not None:
                job = result["record"]
                finish(scale.place_study_run(result, goal_paths[job["goal"], job["tool"]], runs_dir))
        return done

    def one(job: Job) -> dict | None:
        if stopping("started"):
            return None
        return finish(run_job(job, goal_paths[job.goal, job.tool], runs_dir, variants[job.variant], extra))

    with ThreadPoolExecutor(max_workers=max(1, parallel)) as pool:
        list(pool.map(one, jobs))
    return done


def summarise(records: list[dict]) -> list[dict]:
    """Per goal x tool x variant: runs, successes, IoU mean/std/min, exit reasons (the latest record of each run)."""
    latest = {}
    for r in records:
        latest[r["goal"], r["tool"], r["variant"], r["seed"]] = r
    cells = {}
    for (goal, tool, variant, seed), r in sorted(latest.items(), key=lambda kv: tuple(map(str, kv[0]))):
        cells.setdefault((goal, tool, variant), []).append(r)
    rows = []
    for (goal, tool, variant), rs in cells.items():
        ious = np.array([r["iou"] if r["iou"] is not None else 0.0 for r in rs], float)
        reasons = {}
        for r in rs:
            reasons[r["exit_reason"]] = reasons.get(r["exit_reason"], 0) + 1
        rows.append({"goal": goal, "tool": tool_label(tool), "variant": variant, "runs": len(rs),
                     "succeeded": sum(r["exit_reason"] == SUCCESS for r in rs),
                     "iou_mean": round(float(ious.mean()), 4), "iou_std": round(float(ious.std()), 4),
                     "iou_min": round(float(ious.min()), 4), "exit_reasons": reasons,
                     "seeds": [r["seed"] for r in rs], "ious": [None if r["iou"] is None else round(r["iou"], 4)
                                                              for r in rs]})
    return rows


def write_outputs(records: list[dict], prefix: Path, command: str, meta: dict) -> list[Path]:
    """prefix.json (every run and the table), prefix.md (the table, failed runs named), prefix.png (the figure)."""
    prefix = Path(prefix)
    prefix.parent.mkdir(parents=True, exist_ok=True)
    rows = summarise(records)
    runs = sorted(({**{k: r[k] for k in ("goal", "variant", "seed", "exit_reason", "iou", "steps", "twin_time_s",
                                         "wall_s", "line")}, "tool": tool_label(r["tool"])} for r in records),
                  key=lambda r: (r["goal"], r["tool"], r["variant"], r["seed"]))
    (prefix.with_suffix(".json")).write_text(json.dumps({"command": command, **meta, "table": rows, "runs": runs},
                                                        indent=1))
    prefix.with_suffix(".md").write_text(markdown(rows, runs, command, meta))
    paths = [prefix.with_suffix(".json"), prefix.with_suffix(".md")]
    if rows:
        paths.append(figure(rows, prefix.with_suffix(".png")))
    return paths


def markdown(rows: list[dict], runs: list[dict], command: str, meta: dict) -> str:
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    tools = list(dict.fromkeys(r["tool"] for r in rows))
    goals = list(dict.fromkeys(r["goal"] for r in rows))
    by = {(r["goal"], r["tool"], r["variant"]): r for r in rows}
    out = ["# Servoing study", "", f"Made by `{command}`.", ""]
    out += [f"- {k}: {v}" for k, v in meta.items()]
    out += ["", "IoU of the realized swept area with the goal's, mean ± std (min) over seeded runs; "
            "`k/n` runs reached the goal (any other exit is a failed run, its IoU counted as swept).", ""]
    for tool in tools:
        out += [f"## Tool `{tool}`", "", "| goal | " + " | ".join(variants) + " |",
                "| --- |" + " --- |" * len(variants)]
        for goal in goals:
            cells = []
            for v in variants:
                r = by.get((goal, tool, v))
                cells.append("—" if r is None else f"{r['iou_mean']:.3f} ± {r['iou_std']:.3f} ({r['iou_min']:.3f}) "
                                                    f"{r['succeeded']}/{r['runs']}")
            out.append(f"| {goal} | " + " | ".join(cells) + " |")
        out.append("")
    failed = [r for r in runs if r["exit_reason"] != SUCCESS]
    out += ["## Failed runs", ""]
    out += [f"- {r['goal']} / {r['tool']} / {r['variant']} / seed {r['seed']}: {r['exit_reason']} — {r['line']}"
            for r in failed] or ["none"]
    return "\n".join(out) + "\n"


def figure(rows: list[dict], path: Path) -> Path:
    """Grouped bars per goal (one per variant, mean ± std, each run a dot, failed runs as red crosses), one panel
    per tool: the paper's Fig. 5 b (training tool) and c (unseen tool)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    tools = list(dict.fromkeys(r["tool"] for r in rows))
    goals = list(dict.fromkeys(r["goal"] for r in rows))
    by = {(r["goal"], r["tool"], r["variant"]): r for r in rows}
    fig, axes = plt.subplots(len(tools), 1, figsize=(max(6.0, 1.1 * len(goals) * max(1, len(variants)) / 2 + 2),
                                                     3.2 * len(tools)), squeeze=False)
    width = 0.8 / max(1, len(variants))
    for ax, tool in zip(axes[:, 0], tools):
        for j, v in enumerate(variants):
            xs = np.arange(len(goals)) + (j - (len(variants) - 1) / 2) * width
            means = [by[g, tool, v]["iou_mean"] if (g, tool, v) in by else np.nan for g in goals]
            stds = [by[g, tool, v]["iou_std"] if (g, tool, v) in by else 0.0 for g in goals]
            ax.bar(xs, means, width * 0.9, yerr=stds, capsize=2, label=v, alpha=0.8)
            for x, g in zip(xs, goals):
                r = by.get((g, tool, v))
                if r is None:
                    continue
                ok = [i for i, s in enumerate(r["ious"]) if s is not None]
                ax.scatter([x] * len(ok), [r["ious"][i] for i in ok], s=6, color="k", zorder=3)
        fails = [(i, g) for i, g in enumerate(goals) for v in variants
                 if (g, tool, v) in by and by[g, tool, v]["succeeded"] < by[g, tool, v]["runs"]]
        for i, g in fails:
            ax.text(i, 1.02, "×", color="red", ha="center", va="bottom", fontsize=8)
        ax.set_xticks(np.arange(len(goals)))
        ax.set_xticklabels(goals, rotation=30, ha="right", fontsize=8)
        ax.set_ylim(0, 1.1)
        ax.set_ylabel("IoU")
        ax.set_title(f"tool {tool}" + ("   (× : a run of this goal failed)" if fails else ""), fontsize=9)
        ax.legend(fontsize=7, ncol=len(variants), loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def progress_bar(total: int, desc: str):
    """(bar, progress callback for run_study): a bar on a terminal, None (run_study's lines) otherwise."""
    from tqdm import tqdm
    bar = tqdm(total=total, unit="run", desc=desc, disable=None, dynamic_ncols=True)
    if bar.disable:
        return bar, None
    failed = []

    def progress(record: dict) -> None:
        bar.update()
        if record["exit_reason"] != SUCCESS:
            failed.append(record)
            bar.write(f"{record['goal']} {tool_label(record['tool'])} {record['variant']} seed {record['seed']}: "
                      f"{record['exit_reason']}")
        bar.set_postfix_str(f"{len(failed)} failed")
    return bar, progress


def default_parallel() -> int:
    return max(1, min(4, (os.cpu_count() or 2)))


def seeds_list(n: int, first: int = 1) -> list[int]:
    if n < 1:
        raise StudyError(f"--seeds must be >= 1, got {n}")
    return list(range(first, first + n))

