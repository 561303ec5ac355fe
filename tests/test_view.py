"""ecs-view: a run's log becomes a Rerun recording that Rerun's own reader reads back with every entity, at the
counts the run implies; bad input is a line, never a traceback."""
import json
import re
import subprocess
import sys
from collections import Counter

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from conftest import REPO
from ecs_runtime import channels, ecs_lcm, view
from ecs_runtime.config import EcsConfig, load_config
from ecs_runtime.planning.iou import swept_area
from ecs_runtime.runtime import main as runtime_main


def entity_rows(path) -> tuple[Counter, dict]:
    """Rows per entity path, and the record batches of each (static ones included)."""
    rows, batches = Counter(), {}
    for chunk in RrdReader(str(path)).stream():
        rows[chunk.entity_path.lstrip("/")] += chunk.num_rows
        batches.setdefault(chunk.entity_path.lstrip("/"), []).append(chunk.to_record_batch())
    return rows, batches


def strips_per_row(batches) -> list[int]:
    out = []
    for rb in batches:
        name = next(n for n in rb.schema.names if n.endswith(":strips"))
        out += [len(x) for x in rb.column(name).to_pylist()]
    return out


def test_a_twin_run_records_every_entity_and_the_log_replays_to_the_same(tmp_path):
    pytest.importorskip("mujoco")
    from test_runtime import run_runtime, short_goal
    goal = short_goal(tmp_path, lines=4)
    proc, run = run_runtime(tmp_path, goal, "runtime.model.kind=rigid", flags=("--record-view",))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"view {run / 'view.rrd'}" in proc.stdout
    summary = json.loads((run / "summary.json").read_text())
    steps, horizon = summary["steps"], load_config(EcsConfig, None, []).runtime.mppi.horizon
    rows, batches = entity_rows(run / "view.rrd")
    assert rows[view.MEASURED] == steps + 1  # one measured line per action, and the one it ended on
    assert rows[view.REALIZED_AREA] == rows[view.IOU] == steps + 1
    assert rows[view.PREDICTED] == steps and set(strips_per_row(batches[view.PREDICTED])) == {horizon}
    assert rows[view.COST] == rows[view.PLANNING_MS] == rows[view.P_CONTACT] == steps
    assert strips_per_row(batches[view.GOAL_LINES]) == [4] and rows[view.GOAL_AREA] == 1
    assert rows[view.GOAL_TRACKED] == steps + 1  # each status, the closing one too
    assert rows[view.CLOUD] >= steps + 1 and rows[view.TOOL] > steps and rows[view.CAMERA] == 1
    assert all(rows[path] > steps for path in view.WRENCH.values())
    assert rows[view.FAULTS] >= 1  # the closing status says why the run ended
    # The command on the same log gives the same recording, entity by entity.
    out = tmp_path / "again.rrd"
    cli = subprocess.run([sys.executable, "-m", "ecs_runtime.view", "--log", str(run / "run.lcmlog"), "--save",
                          str(out)], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert cli.returncode == 0, cli.stderr
    assert entity_rows(out)[0] == rows


def measured_message(index: int, line, in_contact: bool = True) -> bytes:
    msg = ecs_lcm.contact_state_t()
    msg.utime, msg.source, msg.producer, msg.action_index = 1_000_000 + index, msg.SOURCE_MEASURED, "labeler", index
    msg.num_steps, msg.contact_probability = 1, [1.0 if in_contact else 0.0]
    msg.line_world_m, msg.wrench = [list(np.ravel(line))], [[0.0] * 6]
    return msg.encode()


def test_a_message_that_does_not_decode_is_counted_and_skipped(tmp_path):
    rec = rr.RecordingStream("test", recording_id="malformed")
    rec.save(str(tmp_path / "v.rrd"))
    goal = np.array([[[0.55 + 0.01 * i, -0.04, 0.0], [0.55 + 0.01 * i, 0.04, 0.0]] for i in range(3)])
    logger = view.ViewLogger(rr, rec, view.Scene(None, goal, []))
    logger.handle(channels.CONTACT_MEASURED, b"\x00\x01 not a message")
    logger.handle(channels.CAMERA_CLOUD, b"")
    for i in range(3):
        logger.handle(channels.CONTACT_MEASURED, measured_message(i, goal[i]))
    rec.flush()
    rec.disconnect()
    assert logger.malformed == {channels.CONTACT_MEASURED: 1, channels.CAMERA_CLOUD: 1}
    rows, batches = entity_rows(tmp_path / "v.rrd")
    assert rows[view.MEASURED] == 3
    iou = [v for rb in batches[view.IOU] for v in rb.column(next(n for n in rb.schema.names
                                                                  if n.endswith(":scalars"))).to_pylist()]
    assert iou[-1] == [pytest.approx(1.0)]  # the measured lines swept exactly the goal's area


def test_the_area_swept_so_far_grows_by_pieces_to_the_whole_runs_area(tmp_path):
    rec = rr.RecordingStream("test", recording_id="area")
    rec.save(str(tmp_path / "v.rrd"))
    logger = view.ViewLogger(rr, rec, view.Scene(None, None, []))
    rng = np.random.default_rng(3)
    lines = np.array([[[0.5 + 0.01 * i, -0.04, 0.0], [0.5 + 0.01 * i, 0.04, 0.0]] for i in range(12)])
    lines[:, :, :2] += rng.normal(0.0, 0.004, (12, 2, 2))
    contact = np.array([1, 1, 1, 0, 1, 1, 0, 0, 1, 1, 1, 1], bool)  # gaps: no piece across a line out of contact
    for i, (line, c) in enumerate(zip(lines, contact)):
        logger.handle(channels.CONTACT_MEASURED, measured_message(i, line, c))
    rec.disconnect()
    whole = swept_area(lines, contact)
    assert whole.area > 0.004
    assert logger.realized_area.symmetric_difference(whole).area < 1e-9 * whole.area


def test_a_live_view_holds_what_arrives_while_the_runtime_plans_until_the_bridge_has_the_action():
    shown, now = [], [0.0]
    feed = view.HoldWhilePlanning(lambda channel, data: shown.append(channel), max_hold_s=0.5, clock=lambda: now[0])
    feed(channels.WRENCH_RAW, b"")  # the arm's time: shown at once
    assert shown == [channels.WRENCH_RAW]
    feed(channels.CAMERA_REQUEST, b"")  # the runtime's action opens
    for channel in (channels.CAMERA_CLOUD, channels.WRENCH_RAW, channels.CONTACT_PREDICTED, channels.CONTACT_MEASURED):
        now[0] += 0.02
        feed(channel, b"")
    assert shown == [channels.WRENCH_RAW]
    feed(channels.PLANNER_STATUS, b"")  # the bridge has the action: everything, in the order it came
    assert shown == [channels.WRENCH_RAW, channels.CAMERA_CLOUD, channels.WRENCH_RAW, channels.CONTACT_PREDICTED,
                     channels.CONTACT_MEASURED, channels.PLANNER_STATUS]
    feed(channels.FAULT, b"")
    assert shown[-1] == channels.FAULT
    # A runtime that asks and never sends its status (it refused the goal, it died) holds the view at most 0.5 s
    shown.clear()
    feed(channels.CAMERA_REQUEST, b"")
    feed(channels.CAMERA_CLOUD, b"")
    now[0] += 0.4
    feed.poll()
    assert shown == []
    now[0] += 0.2
    feed.poll()
    assert shown == [channels.CAMERA_CLOUD]


def test_the_rate_limited_streams_carry_their_stamp_where_the_view_reads_it_before_decoding():
    for channel in view.RATE_LIMIT_HZ:
        msg = channels.MESSAGE_TYPES[channel]()
        msg.utime = 1_766_500_000_123_456
        assert view.encoded_utime(msg.encode()) == msg.utime, channel


def test_the_rate_limit_thins_a_stream_on_its_own_stamps(tmp_path):
    rec = rr.RecordingStream("test", recording_id="rate")
    rec.save(str(tmp_path / "v.rrd"))
    logger = view.ViewLogger(rr, rec, view.Scene(None, None, []), rate_limit_hz={channels.WRENCH_RAW: 250.0})
    for k in range(100):  # 100 ms of a 1 kHz stream
        msg = ecs_lcm.wrench_t()
        msg.utime, msg.kind, msg.frame = 5_000_000 + 1000 * k, msg.KIND_RAW, "sensor"
        logger.handle(channels.WRENCH_RAW, msg.encode())
    logger.flush()
    rec.flush()
    rec.disconnect()
    assert entity_rows(tmp_path / "v.rrd")[0][view.WRENCH[0, "force"]] == 25 + 1  # every 4th, and the names


def test_bad_input_is_one_line(tmp_path):
    missing = subprocess.run([sys.executable, "-m", "ecs_runtime.view", "--log", str(tmp_path / "none.lcmlog"),
                              "--save", str(tmp_path / "v.rrd")], capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and "no LCM log at" in missing.stderr and "Traceback" not in missing.stderr
    junk = tmp_path / "junk.lcmlog"
    junk.write_bytes(b"not an lcm log at all" * 10)
    cut = subprocess.run([sys.executable, "-m", "ecs_runtime.view", "--log", str(junk), "--save",
                          str(tmp_path / "v.rrd")], capture_output=True, text=True, timeout=60)
    assert cut.returncode == 2 and "no LCM events in it" in cut.stderr and "Traceback" not in cut.stderr


def test_without_rerun_the_view_and_record_view_refuse_before_anything_starts(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "rerun", None)
    with pytest.raises(view.ViewError, match=r"\[view\] extra"):
        view.import_rerun()
    assert runtime_main(["--goal", str(REPO / "goals/straight.json"), "--record-view"]) == 2
    assert "--record-view: Rerun is not installed" in capsys.readouterr().err


def test_a_live_view_takes_only_its_channels_and_a_signal_ends_it_cleanly(tmp_path, monkeypatch):
    class InterruptedBus:  # lcm's handle_timeout raises OSError when a signal lands during its wait
        def __init__(self):
            self.subscribed = []

        def subscribe(self, pattern, handler):
            self.subscribed.append(pattern)

        def handle_timeout(self, ms):
            stopping.append(True)
            raise OSError("lcm_handle_timeout() returned -1")

    bus, stopping = InterruptedBus(), []
    monkeypatch.setattr(view, "open_bus", lambda url: bus)
    rec = rr.RecordingStream("test", recording_id="live")
    rec.save(str(tmp_path / "v.rrd"))
    logger = view.ViewLogger(rr, rec, view.Scene(None, None, []))
    assert view.follow_bus(logger, "memq://", stop=lambda: bool(stopping)) == 0
    assert sorted(bus.subscribed) == sorted(map(re.escape, [*logger.handlers, channels.CAMERA_REQUEST]))
    assert re.escape(channels.WRENCH_RAW) in bus.subscribed and ".*" not in bus.subscribed
    stopping.clear()
    monkeypatch.setattr(InterruptedBus, "handle_timeout", lambda self, ms: (_ for _ in ()).throw(OSError("bus gone")))
    with pytest.raises(view.ViewError, match="reading the bus memq://: bus gone"):
        view.follow_bus(logger, "memq://", stop=lambda: False)
    rec.disconnect()
