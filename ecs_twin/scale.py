"""Scale-out on Ray (the optional [scale] extra): the twin's long jobs, collection and the studies, as Ray tasks.

Without --ray everything runs on this host as before, and Ray is never imported. With --ray auto|ADDRESS the work
items go to a Ray cluster, one CPU each. A task owns its twin (collection: one in its worker process, kept for the
next item as the local pool's workers keep theirs; a study run: its own ecs-runtime stack on its own LCM URL) and
returns what it made as bytes, so it may run on any node: the caller writes the files where the local path writes
them, and the outputs, resumption and records are the same. Every node needs the same ecs install (this venv with
its built bridge), as every local worker does.
"""
from __future__ import annotations

import io
import json
import socket
import tarfile
from pathlib import Path


class ScaleError(RuntimeError):
    """Ray is missing or the cluster cannot be reached; the message names it."""


LOCAL_OBJECT_STORE_BYTES = 512 * 1024**2  # a job's results pass through it one at a time: logs of a few MB
REACH_TIMEOUT_S = 5.0  # ray.init retries an absent head for minutes; one TCP connect says it at once


def _probe(address: str) -> None:
    """A head's HOST:PORT (or ray://HOST:PORT) must take a TCP connection before Ray is asked to use it."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        raise ScaleError(f"cannot reach the Ray cluster at {address!r}: expected auto, local, HOST:PORT or "
                         "ray://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=REACH_TIMEOUT_S).close()
    except OSError as exc:
        raise ScaleError(f"cannot reach the Ray cluster at {address!r}: {exc.strerror or exc}") from None


def connect(address: str):
    """ray, initialised against `address`: "auto" (the cluster `ray start` made on this host), a head's
    HOST:PORT or ray:// address, or "local" (a one-node Ray started for this job and gone with it)."""
    try:
        import ray
    except ImportError:
        raise ScaleError("--ray needs the [scale] extra (pip install 'ecs[scale]')") from None
    if not ray.is_initialized():
        if address not in ("auto", "local"):
            _probe(address)
        options = dict(log_to_driver=False, configure_logging=False)
        if address == "local":
            options.update(include_dashboard=False, object_store_memory=LOCAL_OBJECT_STORE_BYTES)
        try:
            ray.init(address=address, **options)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ScaleError(f"cannot reach the Ray cluster at {address!r}: {str(exc).splitlines()[0]}") from None
    return ray


def describe(ray) -> str:
    """Where a job's tasks run, for its first line: "on Ray (N nodes, M CPUs)"."""
    nodes = sum(1 for node in ray.nodes() if node.get("Alive"))
    return f"on Ray ({nodes} nodes, {int(ray.cluster_resources().get('CPU', 0))} CPUs)"


def imap_unordered(ray, fn, items, on_error):
    """fn(*item) on the cluster, one CPU each; yields results as they finish. A task that fails in Ray itself (its
    worker or node died, after Ray's retries) yields on_error(item, message) instead: one lost item, not the job."""
    remote = ray.remote(num_cpus=1, max_retries=2)(fn)
    pending = {remote.remote(*item): item for item in items}
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            item = pending.pop(done[0])
            try:
                value = ray.get(done[0])
            except ray.exceptions.RayError as exc:
                value = on_error(item, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
            yield value
    finally:  # closed early (the caller stopped taking results): what has not run yet does not
        for ref in pending:
            ray.cancel(ref)


def pack_dir(path: Path) -> bytes:
    """A folder as a gzipped tar, its own name at the top."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        tar.add(str(path), arcname=Path(path).name)
    return buf.getvalue()


def unpack_dir(data: bytes, parent: Path) -> Path:
    """pack_dir's bytes -> a folder under parent, renamed <name>-N when that name is taken there. Only plain
    files and folders inside it are taken (tarfile's data filter)."""
    parent = Path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        members = tar.getmembers()
        top = members[0].name.split("/")[0]
        dest, n = parent / top, 1
        while dest.exists():
            n += 1
            dest = parent / f"{top}-{n}"
        staging = parent / f".unpack-{dest.name}"
        tar.extractall(staging, filter="data")
    (staging / top).rename(dest)
    staging.rmdir()
    return dest


# --- collection: one trajectory per task, the twin kept in the worker for its next task --------------------------

def collect_task(config, spatula: str, source: str, seed: int) -> dict:
    """One collected trajectory, made in a scratch folder on whichever node runs it (ecs_twin.collection's worker:
    its twin kept in this Ray worker for the next task): its sidecar, and the log's and sidecar's bytes for the
    caller to write (write_collected). A trajectory that fails is reported, as locally."""
    import tempfile

    from ecs_twin.collection import collect_in_worker

    with tempfile.TemporaryDirectory(prefix="ecs-collect-") as tmp:
        out = Path(tmp) / f"traj_{seed}.lcmlog"
        result = collect_in_worker(config, spatula, source, seed, out)
        if result.get("status") != "complete":
            return result
        return {**result, "files": {".lcmlog": out.read_bytes(), ".json": out.with_suffix(".json").read_bytes()}}


def write_collected(result: dict, out: Path) -> dict:
    """collect_task's files written where the local path writes them (the log first, its sidecar last: a trajectory
    counts as done when both exist); the sidecar back."""
    files = result.pop("files", None)
    if files:
        out = Path(out)
        part = out.with_suffix(".lcmlog.part")
        part.write_bytes(files[".lcmlog"])
        part.replace(out)
        out.with_suffix(".json").write_bytes(files[".json"])
    return result


# --- the studies: one seeded ecs-runtime run per task, in its own stack -----------------------------------------

def study_task(job, goal_text: str, tool_text: str | None, overrides: tuple, extra: tuple) -> dict:
    """One study run on whichever node runs it: the goal (and the tool, when it is a file) written to a scratch
    folder, study.run_job there; the record, the scratch paths it names, and its run folder packed."""
    import dataclasses
    import tempfile

    from ecs_twin import study

    with tempfile.TemporaryDirectory(prefix="ecs-study-") as tmp:
        tmp = Path(tmp)
        goal_path = tmp / "goal.json"
        goal_path.write_text(goal_text)
        tool = job.tool
        if tool_text is not None:
            tool = str(tmp / "tool" / Path(job.tool).name)
            Path(tool).parent.mkdir()
            Path(tool).write_text(tool_text)
        record = study.run_job(dataclasses.replace(job, tool=tool), goal_path, tmp, overrides, extra)
        record["tool"] = job.tool
        packed = pack_dir(Path(record["run_dir"])) if record["run_dir"] else None
        return {"record": record, "run_dir": packed,
                "scratch": {"goal": str(goal_path), "tool": tool, "runs": str(tmp / "runs")}}


def place_study_run(result: dict, goal_path: Path, runs_dir: Path) -> dict:
    """study_task's run folder unpacked under runs_dir/runs, where the local runner's runs go, and every scratch
    path in its record and summary replaced by the path here: the record as the local runner writes it."""
    record, scratch = result["record"], result["scratch"]
    rename = {scratch["goal"]: str(goal_path), scratch["runs"]: str(Path(runs_dir) / "runs")}
    if scratch["tool"] != record["tool"]:
        rename[scratch["tool"]] = record["tool"]
    if result["run_dir"] is not None:
        dest = unpack_dir(result["run_dir"], Path(runs_dir) / "runs")
        rename[record["run_dir"]] = str(dest)
        summary = dest / "summary.json"
        if summary.exists():
            summary.write_text(_renamed(summary.read_text(), rename))
    return json.loads(_renamed(json.dumps(record), rename))


def _renamed(text: str, rename: dict) -> str:
    for old in sorted(rename, key=len, reverse=True):  # the run folder lies inside the runs folder: it goes first
        text = text.replace(old, rename[old])
    return text
