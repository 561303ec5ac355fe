"""ecs-view: the servoing loop in Rerun, live from the bus or afterwards from a run's run.lcmlog.

    ecs-view                                      # live: the bus of the config (--config/--set), a native viewer
    ecs-view --web                                # live, served to a browser (the web viewer's address is printed)
    ecs-view --log runs/<run>/run.lcmlog --save view.rrd [--speed 0]

What it shows, in the base frame on one timeline of the messages' own stamps (twin time on the twin): the camera
cloud, the tool at its measured pose, the goal lines and the area they sweep, the predicted contact line of every
planned step (coloured by step), the measured line of every action and the area swept so far, the raw and filtered
wrench, MPPI's cost, p(contact), planning time and the swept-area IoU so far, and every fault as a text event.
Live, it is an observer that keeps off the loop's way: it runs at idle priority, and what arrives while the runtime
works on an action (from its camera request to the planner status that says the bridge has the action, ~0.1 s) is
shown once the arm moves (--no-hold shows it at once).

A run folder's summary.json names its goal file, config and overrides; --log takes them from there unless --goal /
--config / --set say otherwise. Rerun is the optional [view] extra (pip install 'ecs[view]'); nothing else in ecs
needs it. A message that does not decode is counted and skipped, never the end of the view.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import re
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import lcm
import numpy as np

from ecs_runtime import channels, ecs_lcm, se3
from ecs_runtime.bus import BusError, open_bus
from ecs_runtime.calibration.files import CalibrationFileError, load_camera
from ecs_runtime.config import ConfigError, EcsConfig, add_config_args, load_config
from ecs_runtime.messages import cloud_points
from ecs_runtime.planning.goals import GoalError, GoalLimits, load_goal
from ecs_runtime.planning.iou import iou, swept_area, swept_piece
from ecs_runtime.spatula import SpatulaError, blade_frame_in_tool, load_spatula

PROCESS = "ecs-view"
log = logging.getLogger(PROCESS)

# Entity paths, one place: the tests read recordings back by these.
CLOUD = "world/camera/cloud"
CAMERA = "world/camera"
TOOL = "world/ee"
TOOL_OUTLINE = "world/ee/tool"
GOAL_LINES = "world/goal/lines"
GOAL_TRACKED = "world/goal/tracked"
GOAL_AREA = "world/goal/swept"
PREDICTED = "world/contact/predicted"
MEASURED = "world/contact/measured"
REALIZED_AREA = "world/contact/swept"
WRENCH = {(ecs_lcm.wrench_t.KIND_RAW, "force"): "wrench/raw/force_n", (ecs_lcm.wrench_t.KIND_RAW, "torque"):
          "wrench/raw/torque_nm", (ecs_lcm.wrench_t.KIND_FILTERED, "force"): "wrench/filtered/force_n",
          (ecs_lcm.wrench_t.KIND_FILTERED, "torque"): "wrench/filtered/torque_nm"}
COST = "planner/cost"
PLANNING_MS = "planner/planning_time_ms"
P_CONTACT = "planner/p_contact"
IOU = "planner/swept_iou"
FAULTS = "faults"
TIMELINE = "stamp"  # the messages' utime
ACTIONS = "action"  # the runtime's action index

# The 1 kHz raw wrench and the 200 Hz robot state, thinned on their own stamps so a live view costs the loop little
# (--full-rate keeps every message).
RATE_LIMIT_HZ = {channels.WRENCH_RAW: 250.0, channels.ROBOT_STATE: 50.0}
# The wrench and robot-state streams go to Rerun as columns of this much message time: one call per batch, not per
# message (a call per message was most of a live view's CPU). The view lags them by as much.
STREAM_BATCH_S = 0.1
BATCHED = frozenset({channels.ROBOT_STATE, channels.WRENCH_RAW, channels.WRENCH_FILTERED})


GOAL_COLOR, MEASURED_COLOR, TOOL_COLOR = (60, 120, 255), (40, 200, 80), (200, 200, 200)
FIRST_STEP_COLOR, LAST_STEP_COLOR = np.array([255, 220, 0]), np.array([220, 40, 40])
SEVERITY = {ecs_lcm.fault_t.SEVERITY_INFO: "INFO", ecs_lcm.fault_t.SEVERITY_WARNING: "WARN",
            ecs_lcm.fault_t.SEVERITY_ERROR: "ERROR"}


class ViewError(RuntimeError):
    """What the view cannot start without (Rerun missing, a log that cannot be read); the message names it."""


def import_rerun():
    try:
        import rerun
    except ImportError:
        raise ViewError("Rerun is not installed: ecs-view needs the [view] extra (pip install 'ecs[view]')") from None
    return rerun


@dataclass(frozen=True)
class Scene:
    """What the bus does not carry: the camera's pose, the goal, the tool's shape."""
    T_base_camera: np.ndarray | None
    goal_lines: np.ndarray | None  # (N, 2, 3), base frame
    tool_strips_ee: list[np.ndarray]  # the unbent tool as line strips, EE frame


def tool_strips(spatula, flange_to_tool_m: float) -> list[np.ndarray]:
    """The handle and the blade's outline, EE frame (the unbent tool: the bend is seen in the cloud)."""
    T_ee_root = se3.make_pose(np.eye(3), [0.0, 0.0, flange_to_tool_m]) @ blade_frame_in_tool(spatula)
    half = spatula.width_m / 2
    corners = np.array([[0, -half, 0], [spatula.length_m, -half, 0], [spatula.length_m, half, 0], [0, half, 0],
                        [0, -half, 0]], float)
    handle = np.array([[0.0, 0.0, 0.0], T_ee_root[:3, 3]])
    return [handle, se3.transform_points(T_ee_root, corners)]


def area_mesh(area) -> tuple[np.ndarray, np.ndarray]:
    """A shapely (multi)polygon, top view -> (vertices (V, 3), triangles (F, 3)) at z = 0, by shapely's
    constrained Delaunay triangulation (holes and concave outlines come out right)."""
    from shapely import constrained_delaunay_triangles
    vertices, faces = [], []
    geoms = getattr(constrained_delaunay_triangles(area), "geoms", [])
    for tri in geoms:
        xy = np.asarray(tri.exterior.coords)[:3]
        faces.append(len(vertices) + np.arange(3))
        vertices.extend(xy)
    if not faces:
        return np.zeros((0, 3)), np.zeros((0, 3), np.uint32)
    v = np.asarray(vertices, float)
    return np.column_stack([v, np.zeros(len(v))]), np.asarray(faces, np.uint32)


def step_colors(n: int) -> np.ndarray:
    """(n, 3) uint8, the first planned step yellow to the last red."""
    w = np.linspace(0.0, 1.0, n)[:, None] if n > 1 else np.zeros((n, 1))
    return ((1 - w) * FIRST_STEP_COLOR + w * LAST_STEP_COLOR).astype(np.uint8)


def default_blueprint(rr, scene: Scene, *extra_parts):
    """The layout a person servoing wants: the cell large, looking at the goal from the front left; the loop's
    numbers beside it; faults below."""
    import rerun.blueprint as rrb
    centre = (scene.goal_lines.reshape(-1, 3).mean(axis=0) if scene.goal_lines is not None
              else np.array([0.55, 0.0, 0.0]))
    eye = rrb.EyeControls3D(position=centre + [-0.20, -0.28, 0.22], look_target=centre, eye_up=[0.0, 0.0, 1.0])
    series = lambda name, *paths: rrb.TimeSeriesView(name=name, contents=list(paths))  # noqa: E731
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(name="cell", origin="world", eye_controls=eye),
                         rrb.TextLogView(name="faults", origin=FAULTS), row_shares=[5, 1]),
            rrb.Vertical(series("cost", COST), series("swept IoU, p(contact)", IOU, P_CONTACT),
                         series("planning ms", PLANNING_MS), series("force (filtered), N", WRENCH[1, "force"]),
                         series("force (raw), N", WRENCH[0, "force"]),
                         series("torque (filtered), Nm", WRENCH[1, "torque"])),
            column_shares=[3, 2]),
        *extra_parts, collapse_panels=True)


class ViewLogger:
    """Bus messages -> Rerun entities on one recording. handle(channel, data) is the whole interface, so the live
    bus and a log file feed it alike."""

    def __init__(self, rr, recording, scene: Scene, max_cloud_points: int = 20_000, rate_limit_hz=RATE_LIMIT_HZ):
        self.rr, self.rec, self.scene = rr, recording, scene
        self.max_cloud_points = max_cloud_points
        self.min_period_us = {ch: 1e6 / hz for ch, hz in rate_limit_hz.items()}
        self.last_logged_us: dict[str, int] = {}
        self.malformed: dict[str, int] = {}
        self.last_measured: tuple[np.ndarray, bool] | None = None  # the previous action's line, in contact
        self.realized_area = swept_area(np.zeros((0, 2, 3)))  # grown one piece an action, not rebuilt
        self.goal_area = swept_area(scene.goal_lines) if scene.goal_lines is not None else None
        self.action: int | None = None  # the runtime's latest action index (the "action" timeline)
        self.batches: dict = {}  # TOOL or a wrench kind -> [(utime, ...), ...], not yet sent
        self.handlers = {
            channels.CAMERA_CLOUD: self.on_cloud, channels.ROBOT_STATE: self.on_robot_state,
            channels.WRENCH_RAW: self.on_wrench, channels.WRENCH_FILTERED: self.on_wrench,
            channels.CONTACT_PREDICTED: self.on_predicted, channels.CONTACT_MEASURED: self.on_measured,
            channels.PLANNER_STATUS: self.on_status, channels.FAULT: self.on_fault,
        }
        self.log_static()

    def log_static(self) -> None:
        rr, rec, s = self.rr, self.rec, self.scene
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if s.T_base_camera is not None:
            rec.log(CAMERA, self.transform(s.T_base_camera), static=True)
        rec.log(TOOL_OUTLINE, rr.LineStrips3D(s.tool_strips_ee, colors=TOOL_COLOR, radii=0.002), static=True)
        if s.goal_lines is not None:
            rec.log(GOAL_LINES, rr.LineStrips3D(list(s.goal_lines), colors=GOAL_COLOR, radii=0.0015), static=True)
            vertices, faces = area_mesh(self.goal_area)
            rec.log(GOAL_AREA, rr.Mesh3D(vertex_positions=vertices + [0, 0, self.table_z()],
                                         triangle_indices=faces, albedo_factor=(*GOAL_COLOR, 60)), static=True)
        for path in WRENCH.values():  # fx fy fz, tx ty tz
            rec.log(path, rr.SeriesLines(names=[f"{path.rsplit('/', 1)[-1][0]}{a}" for a in "xyz"]), static=True)

    def table_z(self) -> float:
        return float(self.scene.goal_lines[..., 2].mean()) if self.scene.goal_lines is not None else 0.0

    def transform(self, T: np.ndarray):
        q = se3.matrix_to_quat(T[:3, :3])  # wxyz
        return self.rr.Transform3D(translation=T[:3, 3], quaternion=self.rr.Quaternion(xyzw=[*q[1:], q[0]]))

    def handle(self, channel: str, data: bytes) -> None:
        handler = self.handlers.get(channel)
        if handler is None:
            return
        period = self.min_period_us.get(channel)
        if period is not None and self.thinned_out(channel, data, period):
            return  # before decoding: most of a 1 kHz stream's cost in Python was its decoder
        try:
            msg = channels.decode_as(channels.MESSAGE_TYPES[channel], data, channel)
        except ValueError as exc:
            self.malformed[channel] = self.malformed.get(channel, 0) + 1
            if self.malformed[channel] == 1:
                log.warning("%s (skipped; later ones counted)", exc)
            return
        if period is not None:
            self.last_logged_us[channel] = msg.utime
        if channel not in BATCHED:  # a batch carries its own stamps
            self.rec.set_time(TIMELINE, timestamp=msg.utime * 1e-6)
        handler(msg)

    def thinned_out(self, channel: str, data: bytes, period_us: float) -> bool:
        """Whether a rate-limited message falls within period_us of the last one shown, by its stamp read from the
        encoding (every rate-limited type starts with int64 utime after lcm's 8-byte fingerprint). A message too short
        to hold one is left to the decoder, which counts it as malformed."""
        last = self.last_logged_us.get(channel)
        if last is None or len(data) < 16:
            return False
        return 0 <= encoded_utime(data) - last < period_us

    def on_cloud(self, msg) -> None:
        points = cloud_points(msg)
        if len(points) > self.max_cloud_points:  # a fixed stride keeps the view cheap and the same on every replay
            points = points[:: -(-len(points) // self.max_cloud_points)]
        path = CLOUD if self.scene.T_base_camera is not None else "camera/cloud"
        self.rec.log(path, self.rr.Points3D(points, radii=0.0008, colors=(150, 150, 150)))

    def on_robot_state(self, msg) -> None:
        q = np.asarray(msg.ee_quaternion_wxyz, float)
        self.batch(TOOL, msg.utime, (tuple(msg.ee_position_m), (*q[1:], q[0])))  # Rerun's quaternions are xyzw

    def on_wrench(self, msg) -> None:
        self.batch(msg.kind, msg.utime, (tuple(msg.force_n), tuple(msg.torque_nm)))

    def batch(self, key, utime: int, row: tuple) -> None:
        rows = self.batches.setdefault(key, [])
        if rows and utime - rows[0][0] >= STREAM_BATCH_S * 1e6:
            self.send(key)
            rows = self.batches.setdefault(key, [])
        rows.append((utime, *row))

    def send(self, key) -> None:
        """A batch of a high-rate stream as columns: the robot state's tool poses, or one wrench kind's samples."""
        rows = self.batches.pop(key, [])
        if not rows:
            return
        rr = self.rr
        indexes = [rr.TimeColumn(TIMELINE, timestamp=np.array([r[0] for r in rows]) * 1e-6)]
        if self.action is not None:
            indexes.append(rr.TimeColumn(ACTIONS, sequence=[self.action] * len(rows)))
        first, second = np.array([r[1] for r in rows]), np.array([r[2] for r in rows])
        if key == TOOL:
            self.rec.send_columns(TOOL, indexes=indexes, columns=rr.Transform3D.columns(translation=first,
                                                                                          quaternion=second))
            return
        for part, values in (("force", first), ("torque", second)):
            self.rec.send_columns(WRENCH[key, part], indexes=indexes, columns=rr.Scalars.columns(scalars=values))

    def flush(self) -> None:
        """What is still batched, sent (at the end of a log or a live view)."""
        for key in list(self.batches):
            self.send(key)

    def set_action(self, index: int) -> None:
        if index != self.action:
            self.flush()  # a batch's samples share one action index
            self.action = index
        self.rec.set_time(ACTIONS, sequence=index)

    def on_predicted(self, msg) -> None:
        """Step 0 is the model's reading of now; steps 1..T the planned ones."""
        rr = self.rr
        self.set_action(msg.action_index)
        lines = np.asarray(msg.line_world_m, float).reshape(-1, 2, 3)[1:]
        if len(lines):
            self.rec.log(PREDICTED, rr.LineStrips3D(list(lines), colors=step_colors(len(lines)), radii=0.001))
            self.rec.log(P_CONTACT, rr.Scalars([msg.contact_probability[1]]))

    def on_measured(self, msg) -> None:
        rr = self.rr
        self.set_action(msg.action_index)
        in_contact = bool(msg.num_steps and msg.contact_probability[0] >= 0.5)
        line = np.asarray(msg.line_world_m[0], float).reshape(2, 3) if msg.num_steps else np.zeros((2, 3))
        if in_contact and self.last_measured is not None and self.last_measured[1]:
            self.realized_area = self.realized_area.union(swept_piece(self.last_measured[0], line))
        self.last_measured = (line, in_contact)
        realized = self.realized_area
        self.rec.log(MEASURED, rr.LineStrips3D([line] if in_contact else [], colors=MEASURED_COLOR, radii=0.002))
        vertices, faces = area_mesh(realized)
        self.rec.log(REALIZED_AREA, rr.Mesh3D(vertex_positions=vertices + [0, 0, self.table_z() + 0.0005],
                                              triangle_indices=faces, albedo_factor=(*MEASURED_COLOR, 90)))
        if self.goal_area is not None:
            self.rec.log(IOU, rr.Scalars([iou(self.goal_area, realized)]))

    def on_status(self, msg) -> None:
        rr = self.rr
        self.set_action(msg.action_index)
        if np.isfinite(msg.cost):  # the closing status carries no plan
            self.rec.log(COST, rr.Scalars([msg.cost]))
            self.rec.log(PLANNING_MS, rr.Scalars([msg.planning_time_ms]))
        lines = self.scene.goal_lines
        if lines is not None:  # past the last line (goal reached) nothing is tracked
            tracked = [lines[msg.goal_index]] if 0 <= msg.goal_index < len(lines) else []
            self.rec.log(GOAL_TRACKED, rr.LineStrips3D(tracked, colors=(255, 255, 255), radii=0.003))
        if msg.message:
            self.rec.log(FAULTS, rr.TextLog(f"planner: {msg.message}", level="INFO"))

    def on_fault(self, msg) -> None:
        level = "INFO" if msg.code == ecs_lcm.fault_t.FAULT_CLEARED else SEVERITY.get(msg.severity, "ERROR")
        self.rec.log(FAULTS, self.rr.TextLog(f"{msg.source}: fault {msg.code}: {msg.message}", level=level))


def encoded_utime(data: bytes) -> int:
    """The utime of an encoded message whose first field is int64 utime (lcm: big-endian, after the 8-byte
    fingerprint)."""
    return int.from_bytes(data[8:16], "big", signed=True)


class HoldWhilePlanning:
    """Live: what arrives while the runtime works on an action -- from its camera request, which opens the action's
    own phases, to the planner status that says the bridge has the action -- waits, and is shown once the arm moves
    (the view lags the bus by those ~0.1 s). On a 2-core host a view at idle priority beside those phases still
    slowed them (the camera's cloud and the bridge's confirmation came later; the runtime's own time per action
    +9 %); held, a message costs them a list append. A runtime that sends no status (it refused, stopped, or is gone)
    holds the view at most max_hold_s."""

    def __init__(self, handle, max_hold_s: float = 0.5, clock=time.monotonic):
        self.handle, self.max_hold_s, self.clock = handle, max_hold_s, clock
        self.held: list[tuple[str, bytes]] = []
        self.since: float | None = None  # when the runtime's request opened the hold

    def __call__(self, channel: str, data: bytes) -> None:
        if channel == channels.CAMERA_REQUEST:
            if self.since is None:
                self.since = self.clock()
        elif self.since is None:
            self.handle(channel, data)
        else:
            self.held.append((channel, data))
            if channel == channels.PLANNER_STATUS:
                self.release()
            else:
                self.poll()

    def poll(self) -> None:
        if self.since is not None and self.clock() - self.since > self.max_hold_s:
            self.release()

    def release(self) -> None:
        held, self.held, self.since = self.held, [], None
        for channel, data in held:
            self.handle(channel, data)


def yield_cpu() -> None:
    """A live view is an observer: it runs only when the stack it watches (ecs-sim, the bridge, the runtime) leaves
    the CPU idle (SCHED_IDLE; niceness 19 where that policy is missing). Messages wait in the socket's buffer
    meanwhile; where the bus outruns it for longer, the kernel drops datagrams and the view misses them, never the
    loop."""
    try:
        for task in Path("/proc/self/task").iterdir():  # every thread: numpy's BLAS pool exists since import
            os.sched_setscheduler(int(task.name), os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        os.nice(19)


def replay(view: ViewLogger, path: Path, speed: float = 0.0, stop=lambda: False) -> int:
    """Feeds a run.lcmlog to the view; speed 1 plays it at its own pace (by the log's receive stamps), 0 as fast as
    it reads. -> events read."""
    try:
        events = lcm.EventLog(str(path), "r")
    except (OSError, ValueError) as exc:
        raise ViewError(f"cannot read LCM log {path}: {exc}") from None
    count, first, start = 0, None, time.monotonic()
    try:
        for event in events:
            if stop():
                break
            if speed > 0:
                first = event.timestamp if first is None else first
                ahead = (event.timestamp - first) * 1e-6 / speed - (time.monotonic() - start)
                if ahead > 0:
                    time.sleep(ahead)
            view.handle(event.channel, event.data)
            count += 1
    except (OSError, ValueError) as exc:  # a log cut short by a crash: what was read is shown
        log.warning("%s: read stopped after %d events: %s", path, count, exc)
    finally:
        events.close()
        view.flush()
    if count == 0 and not stop():
        raise ViewError(f"{path}: no LCM events in it (empty, or not an LCM log)")
    return count


def follow_bus(view: ViewLogger, url: str, stop, duration_s: float | None = None, hold: bool = True) -> int:
    """Feeds every message on the bus to the view until stop() or duration_s, held while the runtime plans
    (HoldWhilePlanning) unless hold is False. -> messages seen."""
    try:
        bus = open_bus(url)
    except BusError as exc:
        raise ViewError(str(exc)) from None
    count = 0
    feed = HoldWhilePlanning(view.handle) if hold else None

    def on_message(channel, data):
        nonlocal count
        count += 1
        (feed or view.handle)(channel, data)
    # Only what it shows (and the runtime's camera request, which opens a hold): the rest never reaches Python
    for channel in [*view.handlers, *([channels.CAMERA_REQUEST] if hold else [])]:
        bus.subscribe(re.escape(channel), on_message)
    end = None if duration_s is None else time.monotonic() + duration_s
    while not stop() and (end is None or time.monotonic() < end):
        try:
            bus.handle_timeout(100)
        except OSError as exc:  # a signal (SIGTERM, Ctrl-C) interrupts the wait: that is the stop it asks for
            if stop():
                break
            raise ViewError(f"reading the bus {url}: {exc}") from None
        if feed is not None:
            feed.poll()
    if feed is not None:
        feed.release()
    view.flush()
    return count


def read_run_summary(log_path: Path) -> dict:
    """The summary.json beside a run's log, or {} (a log copied out of its folder, or a run cut off)."""
    path = Path(log_path).parent / "summary.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def build_scene(config: EcsConfig, goal_path: Path | None) -> Scene:
    """The camera calibration, goal and tool of a config; each that cannot be had is left out with one warning."""
    try:
        T_base_camera = load_camera(Path(config.calibration.camera_file))
    except CalibrationFileError as exc:
        log.warning("no camera calibration (%s): the cloud is shown in the camera frame", exc)
        T_base_camera = None
    goal_lines = None
    if goal_path is not None:
        try:
            goal_lines = load_goal(Path(goal_path), GoalLimits.of(config)).lines
        except GoalError as exc:
            log.warning("no goal lines: %s", exc)
    try:
        strips = tool_strips(load_spatula(config.cell.tool), config.cell.flange_to_tool_m)
    except SpatulaError as exc:
        log.warning("no tool outline: %s", exc)
        strips = []
    return Scene(T_base_camera, goal_lines, strips)


def record_log(log_path: Path, out_path: Path, config: EcsConfig, goal_path: Path | None, *blueprint_parts) -> int:
    """run.lcmlog -> an .rrd file (ecs-runtime --record-view); blueprint_parts (a time panel, say) join the default
    layout. -> events read."""
    rr = import_rerun()
    rec = rr.RecordingStream(PROCESS, recording_id=Path(log_path).parent.name)
    scene = build_scene(config, goal_path)
    rec.save(str(out_path), default_blueprint=default_blueprint(rr, scene, *blueprint_parts))
    try:
        return replay(ViewLogger(rr, rec, scene), log_path)
    finally:
        rec.flush()
        rec.disconnect()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=PROCESS, description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--log", type=Path, help="a run.lcmlog to show instead of the live bus")
    parser.add_argument("--speed", type=float, default=0.0,
                        help="with --log: 1 plays it at its own pace, 2 twice as fast, 0 as fast as it reads")
    parser.add_argument("--goal", type=Path, help="goal file (default with --log: the run's, from its summary.json)")
    parser.add_argument("--save", type=Path, help="write the recording to this .rrd file instead of showing it")
    parser.add_argument("--web", action="store_true", help="serve the web viewer (its address is printed)")
    parser.add_argument("--web-port", type=int, default=None)
    parser.add_argument("--duration", type=float, default=None, help="live: stop after this many seconds")
    parser.add_argument("--max-cloud-points", type=int, default=20_000)
    parser.add_argument("--normal-priority", action="store_true",
                        help="live: run at normal priority (default: SCHED_IDLE, so that on a busy host the loop it "
                             "watches keeps the CPU and the view takes what is left)")
    parser.add_argument("--no-hold", action="store_true",
                        help="live: show each message at once, also while the runtime plans (default: what arrives "
                             "between the runtime's camera request and its planner status waits for the status)")
    parser.add_argument("--full-rate", action="store_true",
                        help=f"every raw wrench and robot state (default: at most {RATE_LIMIT_HZ[channels.WRENCH_RAW]:g}"
                             f" and {RATE_LIMIT_HZ[channels.ROBOT_STATE]:g} Hz)")
    add_config_args(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    summary = read_run_summary(args.log) if args.log else {}
    config_path = args.config or (Path(summary["config"]) if summary.get("config") else None)
    overrides = list(args.overrides) or [o for o in summary.get("overrides", []) if isinstance(o, str)]
    try:
        config = load_config(EcsConfig, config_path if config_path is None or config_path.exists() else None,
                             overrides)
    except ConfigError as exc:
        print(f"{PROCESS}: config error: {exc}", file=sys.stderr)
        return 2
    goal = args.goal or (Path(summary["goal_file"]) if summary.get("goal_file") else None)
    if args.log and not args.log.is_file():
        print(f"{PROCESS}: no LCM log at {args.log}", file=sys.stderr)
        return 2
    stopping = False

    def request_stop(*_):
        nonlocal stopping
        stopping = True
    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    if not args.log and not args.normal_priority:
        yield_cpu()  # before Rerun starts its threads: they inherit the policy
    try:
        rr = import_rerun()
        rec = rr.RecordingStream(PROCESS, recording_id=args.log.parent.name if args.log else None)
        scene = build_scene(config, goal)
        layout = default_blueprint(rr, scene)
        if args.save:
            rec.save(str(args.save), default_blueprint=layout)
        elif args.web:
            url = rec.serve_grpc(default_blueprint=layout)
            rr.serve_web_viewer(web_port=args.web_port, open_browser=False, connect_to=url)
            print(f"{PROCESS}: web viewer on http://127.0.0.1:{args.web_port or 9090} (data: {url})", flush=True)
        else:
            rec.spawn(default_blueprint=layout)
        view = ViewLogger(rr, rec, scene, args.max_cloud_points,
                          {} if args.full_rate else RATE_LIMIT_HZ)
        if args.log:
            count = replay(view, args.log, args.speed, lambda: stopping)
        else:
            count = follow_bus(view, config.lcm.url, lambda: stopping, args.duration, hold=not args.no_hold)
        rec.flush()
    except ViewError as exc:
        print(f"{PROCESS}: {exc}", file=sys.stderr)
        return 2
    skipped = sum(view.malformed.values())
    print(f"{PROCESS}: {count} messages" + (f", {skipped} malformed skipped" if skipped else "")
          + (f"; recording {args.save}" if args.save else ""), flush=True)
    if args.web and not args.save:  # the browser needs the server: it runs until asked to stop
        while not stopping:
            time.sleep(0.2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
