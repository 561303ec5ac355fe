"""Files a user names cannot hang or crash a process; files a run leaves are never half-written or misplaced."""
import errno
import json
import os
import threading

import pytest

from ecs_runtime import files
from ecs_runtime.config import ConfigError, EcsConfig, load_config
from ecs_runtime.planning.goals import GoalError, GoalLimits, load_goal
from ecs_runtime.recorder import Recorder
from ecs_runtime.runtime import SUMMARY_RESERVE_BYTES, make_run_dir, reserve_room

LIMITS = GoalLimits([0.2, -0.4, -0.05], [0.8, 0.4, 0.3], 0.0, 0.01, 0.01, 20.0)


@pytest.mark.parametrize("kind, message", [
    ("directory", "is a directory"),
    ("fifo", "not a regular file"),
    ("device", "not a regular file"),
    ("loop", "symbolic link loop"),
    ("missing", "file not found"),
    ("binary", "not a UTF-8 text file"),
    ("huge", "more than the 1000"),
])
def test_an_unusable_input_is_one_clear_error(tmp_path, kind, message):
    path = tmp_path / "goal.json"
    if kind == "directory":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)  # reading it naively waits forever for a writer
    elif kind == "device":
        path = "/dev/zero"  # reading it naively never ends
    elif kind == "loop":
        os.symlink(tmp_path / "b", tmp_path / "a")
        os.symlink(tmp_path / "a", tmp_path / "b")
        path = tmp_path / "a"
    elif kind == "binary":
        path.write_bytes(b"\xff\xfe\x00garbage")
    elif kind == "huge":
        path.write_text("x" * 1001)
    result = {}
    reader = threading.Thread(target=lambda: result.update(error=_error(path)), daemon=True)
    reader.start()
    reader.join(timeout=10)
    assert not reader.is_alive(), f"reading a {kind} hangs"
    assert message in result["error"] and str(path) in result["error"]


def _error(path):
    try:
        files.read_text(path, "goal", max_bytes=1000)
    except files.InputFileError as exc:
        return str(exc)
    return "no error"


def test_a_goal_nested_too_deeply_is_named(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(GoalError, match="nested too deeply"):
        load_goal(path, LIMITS)


def test_a_config_that_is_a_directory_is_named(tmp_path):
    with pytest.raises(ConfigError, match="is a directory"):
        load_config(EcsConfig, tmp_path)


@pytest.mark.parametrize("name", ["../../etc/passwd", "..", "a/b\\c", "", "...hidden", "ok-name_1.2"])
def test_slugs_are_safe_file_name_parts(name):
    out = files.slug(name)
    assert out and "/" not in out and "\\" not in out and ".." not in out and not out.startswith(".")
    if name == "ok-name_1.2":
        assert out == name


def test_run_folders_are_unique_and_stay_inside_the_output_folder(tmp_path):
    made = [make_run_dir(tmp_path / "runs", "../../escape", "onnx:full") for _ in range(3)]
    assert len(set(made)) == 3
    for d in made:
        assert d.is_dir() and d.parent == tmp_path / "runs"
    assert not (tmp_path / "escape").exists()


def test_an_atomic_write_that_fails_leaves_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "summary.json"
    path.write_text(json.dumps({"old": True}))

    def full_disk(*_):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(files.os, "replace", full_disk)
    with pytest.raises(OSError):
        files.write_text_atomic(path, json.dumps({"new": True}))
    assert json.loads(path.read_text()) == {"old": True}
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_a_log_that_cannot_be_written_stops_the_log_not_the_run(tmp_path):
    from ecs_runtime.clock import WallClock
    recorder = Recorder(tmp_path / "run.lcmlog", WallClock())
    recorder.write("ECS_X", b"first")

    class FullDisk:
        def write_event(self, *_):
            raise OSError(errno.ENOSPC, "No space left on device")

        def close(self):
            pass
    recorder.log = FullDisk()
    recorder.write("ECS_X", b"second")
    recorder.write("ECS_X", b"third")
    assert recorder.count == 1 and "No space left on device" in recorder.error


def test_a_run_keeps_real_room_for_its_summary(tmp_path):
    """The reserve is allocated blocks, not a sparse file: a disk the log fills still has room for the summary."""
    path = reserve_room(tmp_path)
    assert path is not None and path.stat().st_blocks * 512 >= SUMMARY_RESERVE_BYTES
