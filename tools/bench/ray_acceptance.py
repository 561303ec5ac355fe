"""The scale-out parts of tools/bench/view_acceptance.py: collection and a study on a two-node Ray cluster made on
this host with `ray start` (a head and a second worker node, one CPU each), against the local path.

    .venv/bin/python tools/bench/view_acceptance.py --skip record,live      # these parts alone
"""
from __future__ import annotations

import contextlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
BIN = REPO / ".venv" / "bin"
HEAD_PORT = 6390  # not Ray's default 6379, so a cluster someone already runs here is left alone
ADDRESS = f"127.0.0.1:{HEAD_PORT}"
OBJECT_STORE = str(500 * 1000**2)
COLLECT = ("collect.spatulas=[\"train_a\"]", "collect.trajectories_per_spatula=6", "collect.heldout_trajectories=0",
           "collect.family_trajectories_per_spatula=0", "collect.workers=2")


@contextlib.contextmanager
def two_node_cluster():
    """A head node and a worker node on this host, one CPU each; stopped afterwards whatever happens (`ray stop`
    ends every Ray process on this host: run it where no other cluster runs)."""
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    common = ["--num-cpus=1", f"--object-store-memory={OBJECT_STORE}", "--disable-usage-stats"]
    head = [str(BIN / "ray"), "start", "--head", f"--port={HEAD_PORT}", "--include-dashboard=false", *common]
    worker = [str(BIN / "ray"), "start", f"--address={ADDRESS}", *common]
    try:
        for args in (head, worker):
            proc = subprocess.run(args, capture_output=True, text=True, env=env, timeout=180)
            if proc.returncode != 0:
                raise RuntimeError(f"{' '.join(args[:3])} failed: {(proc.stderr or proc.stdout).strip()[-400:]}")
        yield ADDRESS
    finally:
        subprocess.run([str(BIN / "ray"), "stop", "--force"], capture_output=True, env=env, timeout=180)


def _python(*args: str, timeout: float = 3600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=REPO, timeout=timeout)


def _sets(pairs) -> list[str]:
    return [a for p in pairs for a in ("--set", p)]


def _rate(stdout: str) -> float | None:
    match = re.search(r"collect: finished .*?([\d.]+) transitions/s", stdout)
    return float(match.group(1)) if match else None


def schema(value):
    """The shape of a JSON value: keys and types, lists by the schema of their items."""
    if isinstance(value, dict):
        return {k: schema(v) for k, v in sorted(value.items())}
    if isinstance(value, list):
        items = {json.dumps(schema(v), sort_keys=True) for v in value}
        return sorted(items)
    return type(value).__name__


def collect_and_build(work: Path, name: str, *flags: str) -> dict:
    raw, data = work / name / "raw", work / name / "dataset"
    proc = _python("tools/collect.py", *_sets((*COLLECT, f"collect.out_dir={raw}")), *flags)
    result = {"rc": proc.returncode, "out": proc.stdout + proc.stderr, "rate": _rate(proc.stdout), "raw": raw}
    if proc.returncode == 0:
        built = _python("tools/build_dataset.py", *_sets((f"dataset.raw_dir={raw}", f"dataset.out_dir={data}")))
        result["build_rc"], result["build_out"] = built.returncode, built.stdout + built.stderr
        manifest = data / "manifest.json"
        result["manifest"] = json.loads(manifest.read_text()) if manifest.exists() else None
    return result


def part_ray(report, work: Path) -> None:
    print(f"ray: tools/collect.py, {COLLECT[1].split('=')[1]} trajectories of train_a, local (2 workers) vs a "
          f"two-node Ray cluster ({ADDRESS}, 1 CPU per node)")
    local = collect_and_build(work, "local")
    try:
        with two_node_cluster() as address:
            on_ray = collect_and_build(work, "ray", "--ray", address)
    except RuntimeError as exc:
        report.row("two-node Ray cluster started", str(exc), "yes", False)
        return
    nodes = re.search(r"on Ray \((\d+) nodes, (\d+) CPUs\)", on_ray["out"])
    report.row("Ray cluster seen by collect (nodes, CPUs)", f"{nodes.group(1)}, {nodes.group(2)}" if nodes else "-",
               "2 nodes", bool(nodes) and nodes.group(1) == "2")
    for name, run in (("local", local), ("Ray", on_ray)):
        ok = run["rc"] == 0 and run.get("build_rc") == 0 and run.get("manifest") is not None
        report.row(f"collect + build_dataset, {name}", "ok" if ok else run["out"].strip().splitlines()[-1][-120:],
                   "ok", ok)
        if not ok:
            return
    report.row("transitions/s, local (2 worker processes)", f"{local['rate']:.1f}", "figure", None)
    report.row("transitions/s, Ray (2 nodes x 1 CPU)", f"{on_ray['rate']:.1f}", "figure", None)
    report.row("Ray / local", f"{on_ray['rate'] / local['rate']:.2f}", "figure", None)
    same_schema = schema(local["manifest"]) == schema(on_ray["manifest"])
    report.row("manifest schema, Ray = local", "yes" if same_schema else "no", "yes", same_schema)
    shards = lambda m: [(s["source"], s["sha256"]) for s in m["shards"]]  # noqa: E731
    same_shards = shards(local["manifest"]) == shards(on_ray["manifest"])
    report.row("manifest shards (source, sha256), Ray = local", "yes" if same_shards else "no", "yes (twin time)",
               same_shards)
    logs = lambda raw: {p.relative_to(raw): p.read_bytes() for p in sorted(raw.glob("*/*.lcmlog"))}  # noqa: E731
    same_logs = logs(local["raw"]) == logs(on_ray["raw"])
    report.row("trajectory logs byte-identical", "yes" if same_logs else "no", "yes", same_logs)


def study_ious(work: Path, name: str, *flags: str) -> tuple[dict, str]:
    runs = work / name / "study"
    proc = _python("tools/servo_study.py", "--goals", "tilt", "--tools", "train_a", "--variants", "full",
                   "--seeds", "5", "--runs-dir", str(runs), "--out", str(work / name / "report"), *flags)
    ious = {}
    path = runs / "runs.jsonl"
    for line in path.read_text().splitlines() if path.exists() else []:
        record = json.loads(line)
        ious[record["seed"]] = (record["iou"], record["exit_reason"])
    return ious, proc.stdout + proc.stderr


def part_ray_study(report, work: Path) -> None:
    print("raystudy: tools/servo_study.py --goals tilt --tools train_a --variants full --seeds 5, local "
          "(--parallel 2) vs the two-node Ray cluster")
    local, local_out = study_ious(work, "study-local", "--parallel", "2")
    try:
        with two_node_cluster() as address:
            on_ray, ray_out = study_ious(work, "study-ray", "--ray", address)
    except RuntimeError as exc:
        report.row("two-node Ray cluster started", str(exc), "yes", False)
        return
    for seed in sorted(set(local) | set(on_ray)):
        a, b = local.get(seed, (None, "missing")), on_ray.get(seed, (None, "missing"))
        fmt = lambda r: "-" if r[0] is None else f"{r[0]:.4f} ({r[1]})"  # noqa: E731
        report.row(f"tilt seed {seed}: IoU local | Ray", f"{fmt(a)} | {fmt(b)}", "equal",
                   a == b and a[0] is not None)
    complete = len(local) == 5 and len(on_ray) == 5
    report.row("runs on record, local | Ray", f"{len(local)} | {len(on_ray)}", "5 | 5", complete)
    if not complete:
        print(local_out[-800:], ray_out[-800:], sep="\n")
