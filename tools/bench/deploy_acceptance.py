#!/usr/bin/env python3
"""Acceptance figures of the robot-PC deployment, each next to its target.

    .venv/bin/python tools/bench/deploy_acceptance.py [--skip lock,lean,bundle,memory,startup] [--keep DIR]

  lock     tools/lock.py check on the checked-in locks, and on a setup.cfg whose numpy requirement changed without a
           new lock (it must fail, naming it)
  lean     a fresh venv from requirements/robot-pc.txt alone (--no-deps --require-hashes) plus the project's wheel:
           its size, every ecs_runtime module imported in it, and the robot-PC test files run in it (pytest added)
  bundle   tools/bundle.py (make bundle), its install.sh into a fresh venv with no index and none of this host's
           pip set-up, then ecs-doctor and goals/straight.json on the twin from that venv
  memory   one twin run of goals/straight.json: the resident memory of ecs-runtime, ecs-ft, ecs-sim and the bridge,
           sampled every 0.25 s: the median (servoing) and the peak
  startup  ecs-runtime --attach to a stack started by hand and live: from its start to its first planned action

Needs the index for `lean` (pip downloads the pinned wheels). Not a test: it installs and runs for minutes.
"""
from __future__ import annotations

import argparse
import ast
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tools" / "bench"))
sys.path.insert(0, str(REPO))

from report import Report  # noqa: E402

BIN = REPO / ".venv" / "bin"
# A test file that imports any of these needs the twin, training or an optional extra: not the robot PC's.
NOT_ROBOT_PC = {"ecs_twin", "ecs_train", "mujoco", "torch", "onnx", "rerun", "ray", "bridge_harness", "test_runtime",
                "test_view"}
ROBOT_PC_MB, RUNTIME_RSS_MB, FT_RSS_MB = 500, 200, 60


def du_mb(path: Path) -> float:
    total = 0
    for root, _, files in os.walk(path):
        for name in files:
            p = Path(root) / name
            if not p.is_symlink():
                total += p.stat().st_size
    return total / 1e6


def robot_pc_test_files() -> list[Path]:
    keep = []
    for path in sorted((REPO / "tests").glob("test_*.py")):
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module:
                names.add(node.module.split(".")[0])
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):  # importorskip("mujoco")
                names.add(node.value)
        if not names & NOT_ROBOT_PC:
            keep.append(path)
    return keep


def part_lock(report: Report, work: Path) -> None:
    print("lock: tools/lock.py check")
    proc = subprocess.run([sys.executable, str(REPO / "tools" / "lock.py"), "check"], capture_output=True, text=True)
    report.row("checked-in locks match setup.cfg", "yes" if proc.returncode == 0 else proc.stderr.strip()[:40],
               "yes", proc.returncode == 0)
    changed = work / "setup.cfg"
    changed.write_text((REPO / "setup.cfg").read_text().replace("numpy>=1.26", "numpy>=1.26,<2", 1))
    proc = subprocess.run([sys.executable, str(REPO / "tools" / "lock.py"), "check", "--setup-cfg", str(changed)],
                          capture_output=True, text=True)
    print("    numpy>=1.26 -> numpy>=1.26,<2 in setup.cfg, no new lock:")
    for line in proc.stderr.strip().splitlines():
        print("      " + line)
    report.row("a changed requirement without a new lock fails", f"exit {proc.returncode}", "exit 1",
               proc.returncode == 1 and "numpy" in proc.stderr)


def part_lean(report: Report, work: Path) -> None:
    venv = work / "lean"
    print(f"lean: a venv at {venv} from requirements/robot-pc.txt alone")
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    wheel_dir = work / "wheel"
    steps = [[str(BIN / "pip"), "wheel", "--no-deps", "--quiet", "-w", str(wheel_dir), str(REPO)],
             [str(py), "-m", "pip", "install", "--quiet", "--no-deps", "--require-hashes", "-r",
              str(REPO / "requirements" / "robot-pc.txt")]]
    for args in steps:
        proc = subprocess.run(args, capture_output=True, text=True)
        if proc.returncode != 0:
            report.row("lean install", "failed", "ok", False)
            print(proc.stderr[-1500:])
            return
    wheel = next(wheel_dir.glob("ecs-*.whl"))
    subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--no-deps", str(wheel)], check=True,
                   capture_output=True)
    site = next((venv / "lib").glob("python3*/site-packages"))
    tooling = sum(du_mb(p) for p in site.glob("pip*")) + sum(du_mb(p) for p in site.glob("setuptools*"))
    size = du_mb(site) - tooling
    report.row("robot-PC install (site-packages, without pip) MB", f"{size:.0f}", f"<= {ROBOT_PC_MB}",
               size <= ROBOT_PC_MB)
    biggest = sorted(((du_mb(p), p.name) for p in site.iterdir() if p.is_dir() and not p.name.endswith("-info")),
                     reverse=True)[:6]
    print("    largest: " + ", ".join(f"{name} {mb:.0f}" for mb, name in biggest))
    imports = subprocess.run([str(py), "-c", (
        "import importlib, pkgutil, ecs_runtime\n"
        "mods = [m.name for m in pkgutil.walk_packages(ecs_runtime.__path__, 'ecs_runtime.')]\n"
        "bad = []\n"
        "for m in mods:\n"
        "    try: importlib.import_module(m)\n"
        "    except Exception as e: bad.append(f'{m}: {e}')\n"
        "print(len(mods), ecs_runtime.__file__); print('\\n'.join(bad))")], capture_output=True, text=True, cwd=work)
    lines = imports.stdout.strip().splitlines()
    count, where = lines[0].split(" ", 1) if lines else ("0", "")
    failed = lines[1:]
    for line in failed:
        print("    import failed:", line)
    report.row("ecs_runtime modules imported in it", f"{int(count) - len(failed)}/{count}", "all",
               not failed and int(count) > 0 and str(site) in where)
    subprocess.run([str(py), "-m", "pip", "install", "--quiet", "pytest"], check=True, capture_output=True)
    files = robot_pc_test_files()
    proc = subprocess.run([str(venv / "bin" / "pytest"), "-q", "-p", "no:cacheprovider", *map(str, files)],
                          capture_output=True, text=True, cwd=work)  # not the checkout's cwd: its ecs_runtime
    tail = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-200:]
    report.row(f"robot-PC test files ({len(files)}) in the lean venv", tail[-40:], "all pass", proc.returncode == 0)
    if proc.returncode != 0:
        print(proc.stdout[-3000:])


def _processes() -> dict[int, tuple[int, str, float]]:
    """pid -> (parent pid, command line, resident MB) of every process readable now."""
    table = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            status = dict(line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines()
                          if ":" in line)
        except (OSError, ValueError):
            continue
        rss = float(status.get("VmRSS", "0 kB").split()[0]) / 1024
        table[int(pid)] = (int(status.get("PPid", "0")), cmd, rss)
    return table


def part_memory(report: Report, work: Path) -> None:
    print("memory: goals/straight.json on the twin, resident memory sampled every 0.25 s")
    names = {"ecs-runtime": "ecs-runtime", "ecs-ft": "ecs_runtime.ft_node", "ecs-sim": "ecs_twin.process",
             "firmware_bridge": "firmware_bridge"}
    samples = {k: [] for k in names}
    done = threading.Event()
    proc = subprocess.Popen([str(BIN / "ecs-runtime"), "--goal", str(REPO / "goals" / "straight.json"), "--seed",
                             "1", "--set", f'runtime.out_dir="{work / "runs"}"'], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, cwd=REPO)

    def sample():  # the run's own processes only: the runtime and its descendants
        while not done.is_set():
            table = _processes()
            for pid, (_, cmd, rss) in table.items():
                chain, p = set(), pid
                while p in table and p not in chain and p != proc.pid:
                    chain.add(p)
                    p = table[p][0]
                if p != proc.pid:
                    continue
                for name, needle in names.items():
                    if needle in cmd:
                        samples[name].append(rss)
            time.sleep(0.25)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    out = proc.communicate()[0]
    done.set()
    thread.join()
    report.row("twin run of goals/straight.json", "done" if proc.returncode == 0 else "failed", "done",
               proc.returncode == 0)
    if proc.returncode != 0:
        print(out[-800:])
    # The median sample is the process while servoing (most of the run); the peak includes its start and the run's
    # end (the runtime draws swept.png with matplotlib after the last action).
    targets = {"ecs-runtime": RUNTIME_RSS_MB, "ecs-ft": FT_RSS_MB}
    for name, values in samples.items():
        target = targets.get(name)
        mb = statistics.median(values) if values else float("nan")
        report.row(f"{name} resident MB while servoing (median | peak)", f"{mb:.0f} | {max(values, default=0):.0f}",
                   f"<= {target}" if target else "figure", (mb <= target) if target else None)


def part_bundle(report: Report, work: Path) -> None:
    bundle, venv = work / "bundle", work / "offline-venv"
    print(f"bundle: tools/bundle.py --out {bundle}, then its install.sh into {venv} with no index")
    proc = subprocess.run([sys.executable, str(REPO / "tools" / "bundle.py"), "--out", str(bundle)],
                          capture_output=True, text=True)
    report.row("make bundle (tools/bundle.py)", "ok" if proc.returncode == 0 else "failed", "ok", proc.returncode == 0)
    if proc.returncode != 0:
        print(proc.stdout[-500:], proc.stderr[-1500:])
        return
    print("    " + proc.stdout.strip().splitlines()[-1])
    home = next(line.split("=", 1)[1].strip() for line in (REPO / ".venv" / "pyvenv.cfg").read_text().splitlines()
                if line.startswith("home"))
    # Nothing of this host's pip set-up (its find-links, extra indexes) and no index: the bundle alone
    env = {"PATH": "/usr/bin:/bin", "HOME": str(work), "PIP_NO_INDEX": "1", "PIP_CONFIG_FILE": "/dev/null",
           "PYTHON": str(Path(home) / "python3.11")}
    proc = subprocess.run(["bash", str(bundle / "install.sh"), str(venv)], capture_output=True, text=True, env=env,
                          cwd=work)
    report.row("install.sh in a fresh venv, index unreachable", "ok" if proc.returncode == 0 else "failed", "ok",
               proc.returncode == 0)
    if proc.returncode != 0:
        print(proc.stderr[-1500:])
        return
    run_env = {**env, "PATH": f"{venv / 'bin'}:/usr/bin:/bin"}
    doctor = subprocess.run([str(venv / "bin" / "ecs-doctor")], capture_output=True, text=True, env=run_env, cwd=work)
    print("    ecs-doctor: " + (doctor.stdout.strip().splitlines() or ["(no output)"])[-1])
    report.row("ecs-doctor from the bundle's venv", f"exit {doctor.returncode}", "exit 0", doctor.returncode == 0)
    run = subprocess.run([str(venv / "bin" / "ecs-runtime"), "--goal", str(bundle / "goals" / "straight.json"),
                          "--seed", "1", "--set", f'runtime.out_dir="{work / "offline-runs"}"'], capture_output=True,
                         text=True, env=run_env, cwd=work, timeout=900)
    line = next((x for x in reversed(run.stdout.splitlines()) if x.startswith("ecs-runtime:")),
                (run.stdout + run.stderr).strip()[-300:])  # its result line (stdout); the rest is logging
    print("    " + line[:200])
    report.row("goals/straight.json on the twin from the bundle", "done" if run.returncode == 0 else "failed",
               "done", run.returncode == 0 and "straight: done" in line)


def part_startup(report: Report, work: Path, repeats: int = 3) -> None:
    """ecs-runtime --attach to a stack already live (ecs-sim, the bridge, ecs-ft started by hand, as on hardware):
    from its start to its first planner status, i.e. its first planned action (imports, the ONNX session, the
    first cloud and plan)."""
    sys.path.insert(0, str(REPO / "tests"))
    from bridge_harness import (KEY_FILE, Processes, Recorder, free_udp_port, overrides, private_lcm_url,
                                stack_sets, start_bridge, start_sim)
    from ecs_runtime import channels

    print(f"startup: ecs-runtime --attach to a live stack, start -> first planned action, {repeats} times")
    times, motion = [], []
    for k in range(repeats):
        url, port = private_lcm_url(), free_udp_port()
        procs, rec = Processes(), Recorder(url, (channels.HEARTBEAT, channels.PLANNER_STATUS))
        try:
            start_sim(procs, url, port)
            start_bridge(procs, url, port)
            procs.start([sys.executable, "-m", "ecs_runtime.ft_node", *overrides(url, port)], "ecs-ft")
            rec.wait_for(lambda: {m.process for _, m in rec.get(channels.HEARTBEAT)} >=
                         {"ecs-sim", "firmware_bridge", "ecs-ft"}, 60.0, "the stack")
            cmd = [str(BIN / "ecs-runtime"), "--goal", str(REPO / "goals" / "straight.json"), "--attach"]
            for s in (*stack_sets(url, port), f"bridge.auth_key_file={KEY_FILE}",
                      f'runtime.out_dir="{work / "startup-runs"}"', "runtime.max_steps=2"):
                cmd += ["--set", s]
            t0 = time.monotonic()
            log = (work / f"startup-{k}.log").open("w")
            runtime = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=work)
            rec.wait_for(lambda: rec.latest(channels.PLANNER_STATUS) is not None or runtime.poll() is not None,
                         120.0, "the first planned action")
            if rec.latest(channels.PLANNER_STATUS) is None:
                raise AssertionError(f"ecs-runtime exited {runtime.returncode}: "
                                     f"{(work / f'startup-{k}.log').read_text().strip()[-300:]}")
            times.append(rec.get(channels.PLANNER_STATUS)[0][0] - t0)  # its arrival, as the recorder stamped it
            runtime.wait(timeout=300)
            runs = sorted((work / "startup-runs").glob("*/summary.json"), key=lambda f: f.stat().st_mtime)
            startup = json.loads(runs[-1].read_text()).get("startup_s", {}) if runs else {}
            motion.append(startup.get("approach_s", float("nan")))
        except AssertionError as exc:
            report.row("first planned action", "none", "<= 3 s", False)
            print(f"    {exc}")
            return
        finally:
            procs.stop_all()
            rec.close()
        print(f"    {k + 1}: {times[-1]:.2f} s, of which the approach's arm motion {motion[-1]:.2f} s")
    median = statistics.median(times)
    report.row("ecs-runtime start -> first planned action (median, s)", f"{median:.2f}", "<= 3 s", median <= 3.0)
    # The approach (above the first goal line, then pressed onto it) is the arm's motion at the bridge's speed limit,
    # on hardware as here; the rest is the software's: imports, the model, the wait for the stack, arming, the
    # first cloud and plan.
    report.row("  of it the approach's arm motion (median, s)", f"{statistics.median(motion):.2f}", "figure", None)
    report.row("  the rest: start -> first planned action less the approach (median, s)",
               f"{statistics.median(t - m for t, m in zip(times, motion)):.2f}", "figure", None)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--skip", default="", help="comma-separated parts to skip")
    parser.add_argument("--keep", type=Path, help="work here and keep it (default: a temporary folder)")
    args = parser.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    report = Report()
    with tempfile.TemporaryDirectory(prefix="deploy-acceptance-") as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for name, part in (("lock", part_lock), ("lean", part_lean), ("bundle", part_bundle),
                           ("memory", part_memory), ("startup", part_startup)):
            if name not in skip:
                part(report, work)
    return report.summary()


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
