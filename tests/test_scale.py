"""Scale-out on Ray: a trajectory collected as a Ray task is the one the local workers collect, byte for byte; a study
run made on a Ray node lands where the local runner puts it, naming only paths here."""
import io
import json
import subprocess
import sys
import tarfile
import types

import pytest

from conftest import REPO
from ecs_twin import scale


def collect(out, *flags):
    args = [sys.executable, str(REPO / "tools" / "collect.py"), "--set", f"collect.out_dir={out}",
            "--set", "collect.spatulas=[\"train_a\"]", "--set", "collect.trajectories_per_spatula=1",
            "--set", "collect.heldout_trajectories=0", "--set", "collect.family_trajectories_per_spatula=0",
            "--set", "collect.actions_per_trajectory=4", "--set", "collect.workers=1", *flags]
    return subprocess.run(args, capture_output=True, text=True, timeout=600)


def test_collection_on_ray_writes_what_the_local_workers_write(tmp_path):
    pytest.importorskip("mujoco")
    local, on_ray = collect(tmp_path / "local"), collect(tmp_path / "ray", "--ray", "local")
    assert local.returncode == 0, local.stdout + local.stderr
    assert on_ray.returncode == 0, on_ray.stdout + on_ray.stderr
    assert "on Ray (1 nodes" in on_ray.stdout and "finished 1 trajectories" in on_ray.stdout
    [log_local], [log_ray] = (sorted((tmp_path / d / "train_a").glob("*.lcmlog")) for d in ("local", "ray"))
    assert log_local.name == log_ray.name and log_local.read_bytes() == log_ray.read_bytes()  # twin time: seeded
    side_local, side_ray = (json.loads(p.with_suffix(".json").read_text()) for p in (log_local, log_ray))
    side_local.pop("wall_s"), side_ray.pop("wall_s")
    assert side_local == side_ray
    again = collect(tmp_path / "ray", "--ray", "local")
    assert "0 trajectories to do" in again.stdout  # resumable, as locally


def test_an_unreachable_cluster_or_no_ray_is_one_line(tmp_path, monkeypatch):
    proc = collect(tmp_path, "--ray", "127.0.0.1:9")
    assert proc.returncode == 2 and "collect: cannot reach the Ray cluster at '127.0.0.1:9'" in proc.stderr
    assert "Traceback" not in proc.stderr
    pytest.importorskip("ray")
    with pytest.raises(scale.ScaleError, match="expected auto, local, HOST:PORT"):
        scale.connect("headnode")
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(scale.ScaleError, match=r"\[scale\] extra"):
        scale.connect("auto")


def test_a_packed_folder_unpacks_beside_one_of_its_name(tmp_path):
    src = tmp_path / "src" / "20261221-straight"
    (src / "sub").mkdir(parents=True)
    (src / "summary.json").write_text("{}")
    (src / "sub" / "run.lcmlog").write_bytes(b"\x00\x01")
    data = scale.pack_dir(src)
    first, second = scale.unpack_dir(data, tmp_path / "dest"), scale.unpack_dir(data, tmp_path / "dest")
    assert first.name == "20261221-straight" and second.name == "20261221-straight-2"
    assert (second / "sub" / "run.lcmlog").read_bytes() == b"\x00\x01"
    assert sorted(p.name for p in (tmp_path / "dest").iterdir()) == [first.name, second.name]  # no staging left


def test_a_packed_folder_with_a_path_outside_it_is_refused(tmp_path):
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        info = tarfile.TarInfo("run/../../escaped")
        info.size = 1
        tar.addfile(info, io.BytesIO(b"x"))
    with pytest.raises(tarfile.FilterError):
        scale.unpack_dir(buf.getvalue(), tmp_path / "dest")
    assert not (tmp_path / "escaped").exists()


def test_a_study_run_from_a_ray_node_names_only_paths_here(tmp_path):
    scratch = tmp_path / "node" / "ecs-study-x"
    run = scratch / "runs" / "20261221-120000-straight"
    run.mkdir(parents=True)
    summary = {"goal_file": str(scratch / "goal.json"), "log": str(run / "run.lcmlog"),
               "overrides": [f'runtime.out_dir="{scratch / "runs"}"', f'cell.tool="{scratch / "tool" / "t1.json"}"']}
    (run / "summary.json").write_text(json.dumps(summary))
    record = {"goal": "straight", "tool": "/here/tools/t1.json", "variant": "full", "seed": 1, "run_dir": str(run),
              "line": f"ecs-runtime: straight: goal reached; summary {run / 'summary.json'}"}
    result = {"record": record, "run_dir": scale.pack_dir(run),
              "scratch": {"goal": str(scratch / "goal.json"), "tool": str(scratch / "tool" / "t1.json"),
                          "runs": str(scratch / "runs")}}
    runs_dir, goal = tmp_path / "study", tmp_path / "study" / "goals" / "t1" / "straight.json"
    placed = scale.place_study_run(result, goal, runs_dir)
    here = runs_dir / "runs" / run.name
    assert placed["run_dir"] == str(here) and placed["line"].endswith(f"summary {here / 'summary.json'}")
    written = json.loads((here / "summary.json").read_text())
    assert written == {"goal_file": str(goal), "log": str(here / "run.lcmlog"),
                       "overrides": [f'runtime.out_dir="{runs_dir / "runs"}"', 'cell.tool="/here/tools/t1.json"']}
    assert str(tmp_path / "node") not in json.dumps(placed) + json.dumps(written)


class FakeRay:
    """ray's remote / wait / get / cancel, run in process: each task runs when it is waited for."""

    class exceptions:
        RayError = RuntimeError

    def __init__(self):
        self.cancelled, self.ran = [], []

    class Ref:  # an object ref: hashable, by identity
        def __init__(self, fn, item):
            self.fn, self.item = fn, item

    def remote(self, **_options):
        def wrap(fn):
            return types.SimpleNamespace(remote=lambda *item: FakeRay.Ref(fn, item))
        return wrap

    def wait(self, refs, num_returns):
        return refs[:num_returns], refs[num_returns:]

    def get(self, ref):
        self.ran.append(ref.item[0])
        return ref.fn(*ref.item)

    def cancel(self, ref):
        self.cancelled.append(ref.item[0])


def test_a_ray_study_records_nothing_once_the_disk_is_full_and_cancels_the_rest(tmp_path, monkeypatch):
    from ecs_twin import study
    ray = FakeRay()
    placed = []
    monkeypatch.setattr(scale, "study_task", lambda job, *a: {"record": {**study.dataclasses.asdict(job), "iou": 0.9,
                                                                        "exit_reason": "goal reached", "wall_s": 1.0}})
    monkeypatch.setattr(scale, "place_study_run", lambda result, *a: placed.append(result) or result["record"])
    free = iter([1 << 40, 0])  # room for the first result, none for the second
    monkeypatch.setattr(study.shutil, "disk_usage", lambda path: types.SimpleNamespace(free=next(free)))
    monkeypatch.setattr(study, "source_state", lambda repo=None: study.Source("a" * 40, (), "f"))
    (tmp_path / "g.json").write_text("{}")
    jobs = study.plan_jobs(study.goal_specs(["straight"]), ["train_a"], ["full"], [1, 2, 3, 4])
    lines = []
    done = study.run_study(jobs, {("straight", "train_a"): tmp_path / "g.json"}, tmp_path, {"full": ()}, 1,
                           log=lines.append, ray=ray)
    assert [r["seed"] for r in done] == [1] and len(placed) == 1
    assert [j.seed for j in ray.ran] == [1, 2] and [j.seed for j in ray.cancelled] == [3, 4]
    said = [line for line in lines if "no more runs recorded" in line]
    assert len(said) == 1 and "0 MB free in" in said[0] and "3 left" in said[0]
