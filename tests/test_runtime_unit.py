"""The runtime's loop without a process: Runtime against an in-process bus (memq://) and a simulated clock, with a
scripted cell on the other side that speaks the bridge's, ecs-ft's and the camera's messages. One test per way a run
ends; each takes well under a second."""
import dataclasses
import json
import subprocess
import types

import numpy as np
import pytest

from ecs_runtime import channels, ecs_lcm, se3
from ecs_runtime.bus import open_bus
from ecs_runtime.clock import WallClock
from ecs_runtime.config import EcsConfig, load_config
from ecs_runtime import launcher
from ecs_runtime.launcher import CellError
from ecs_runtime.messages import cloud_message
from ecs_runtime.model.rigid import RigidContactModel
from ecs_runtime.planning.goals import Goal
from ecs_runtime.model.base import ModelInput
from ecs_runtime.planning import cost as eq3
from ecs_runtime.planning.mppi import Mppi
from ecs_runtime.planning.report import (PLANNER_INPUT_FIELDS, PLANNER_INPUTS, RunRecord, action_phases,
                                         footprint_picture, write_report)
from ecs_runtime.runtime import Recorder, Runtime
from ecs_runtime.spatula import load_spatula

FAULT = ecs_lcm.fault_t
STATE = ecs_lcm.robot_state_t
TICK_US = 5_000  # the simulated clock's step: one robot state per step
QUICK = ["lcm.url=memq://", "runtime.mppi.num_samples=64", "runtime.mppi.iterations=1", "runtime.max_steps=4",
         "runtime.measure_with_scanner=false", "runtime.settle_s=0.02"]


class SimulatedClock(WallClock):
    """Time that passes only while the runtime waits: each step is TICK_US, after which the cell answers."""

    twin = True

    def __init__(self):
        self.utime = 1_700_000_000_000_000
        self.cell = None

    def now_s(self) -> float:
        return self.utime * 1e-6

    def now_utime(self) -> int:
        return self.utime

    def step(self, bus) -> None:
        self.utime += TICK_US
        self.cell.tick(self.utime)
        while bus.handle_timeout(0) > 0:
            pass


class ScriptedCell:
    """The bridge (arms, takes signed targets, reaches each at once, a raw F/T record every step), ecs-ft (a filtered
    wrench every 10 ms) and the camera (a cloud of the table every 100 ms), on the runtime's bus. The knobs make each
    way of ending happen."""

    def __init__(self, config: EcsConfig, bus, clock: SimulatedClock):
        self.config, self.bus, self.clock = config, bus, clock
        clock.cell = self
        self.auth_key = b"k" * 32
        self.session, self.accepted, self.rejected, self.guard = 0, 0, 0, STATE.GUARD_DISARMED
        self.T = se3.make_pose(se3.rotvec_to_matrix([np.pi, 0, 0]), [0.5, 0.0, 0.2])
        self.force_n = np.array([0.0, 0.0, 3.0])  # what the tool is pressed with: in contact
        self.reject_targets = self.silent_wrench = self.silent_ft = self.latch_fault = False
        self.arm_requests = 0
        # Each target is reached lift_m higher than commanded (a tool that does not go as low as asked); every
        # target reached is kept, and on_target(T_before, T_after), when set, is called with it.
        self.lift_m, self.targets, self.on_target = 0.0, [], None
        # After each target the contact force rings: +-ring_n on z, alternating reading by reading, for ring_us.
        self.ring_n, self.ring_us, self.target_utime = 0.0, 0, 0
        self.dead: str | None = None
        self.states_sent = 0
        bus.subscribe(channels.EE_TARGET, self._on_target)
        bus.subscribe(channels.BRIDGE_REQUEST, self._on_request)

    # the Cell the runtime is given
    def check(self) -> None:
        if self.dead:
            raise CellError(f"{self.dead} died")

    def logs(self) -> dict:
        return {}

    def _on_request(self, _channel, data):
        req = ecs_lcm.bridge_request_t.decode(data)
        if req.request == req.REQUEST_ARM:
            self.session, self.guard = req.session_id, STATE.GUARD_ARMED
            self.arm_requests += 1
        elif req.request == req.REQUEST_DISARM:
            self.guard = STATE.GUARD_DISARMED

    def _on_target(self, _channel, data):
        msg = ecs_lcm.ee_target_t.decode(data)
        if self.reject_targets or msg.session_id != self.session:
            self.rejected = msg.seq
            return
        self.accepted = msg.seq
        before, self.T = self.T, se3.pose_from_pq(msg.position_m, msg.quaternion_wxyz)
        self.T[2, 3] += self.lift_m
        self.target_utime = self.clock.utime
        self.targets.append(self.T.copy())
        if self.on_target is not None:
            self.on_target(before, self.T)

    def tick(self, utime: int) -> None:
        if self.latch_fault and self.guard != STATE.GUARD_FAULT:
            self.guard = STATE.GUARD_FAULT
            self._fault(FAULT.FAULT_FORCE_LIMIT, True, "force 45.0 N above the tare (max_force_n = 30)")
        s = STATE()
        p, q = se3.pose_to_pq(self.T)
        s.utime, s.session_id, s.guard_state = utime, self.session, self.guard
        s.ee_position_m, s.ee_quaternion_wxyz = list(p), list(q)
        s.target_position_m, s.target_quaternion_wxyz = list(p), list(q)
        s.last_accepted_seq, s.last_rejected_seq, s.setpoint_at_target = self.accepted, self.rejected, True
        self.bus.publish(channels.ROBOT_STATE, s.encode())
        self.states_sent += 1
        if not self.silent_ft:
            raw = ecs_lcm.wrench_t()
            raw.utime, raw.kind, raw.frame, raw.force_n = utime, raw.KIND_RAW, "ft_sensor", list(self.force_n)
            self.bus.publish(channels.WRENCH_RAW, raw.encode())
        if utime % 10_000 == 0 and not self.silent_wrench:
            w = ecs_lcm.wrench_t()
            w.utime, w.kind = utime, w.KIND_FILTERED
            ringing = utime - self.target_utime < self.ring_us
            w.force_n = list(self.force_n + [0.0, 0.0, self.ring_n * (-1) ** (utime // 10_000) * ringing])
            w.torque_nm = [0.0, 0.0, 0.0]
            self.bus.publish(channels.WRENCH_FILTERED, w.encode())
        if utime % 100_000 == 0:
            self.bus.publish(channels.CAMERA_CLOUD, self._table_cloud(utime).encode())

    def _fault(self, code, latched, message):
        f = ecs_lcm.fault_t()
        f.utime, f.source, f.code, f.severity = self.clock.now_utime(), "firmware_bridge", code, FAULT.SEVERITY_ERROR
        f.latched, f.message = latched, message
        self.bus.publish(channels.FAULT, f.encode())

    def _table_cloud(self, utime):
        """The table around the tool, seen from a camera at the base frame's origin (calibration = identity)."""
        x, y = np.meshgrid(np.linspace(-0.1, 0.2, 40), np.linspace(-0.12, 0.12, 40))
        points = np.column_stack([x.ravel() + self.T[0, 3], y.ravel() + self.T[1, 3], np.full(x.size, 0.0)])
        return cloud_message(points, utime // 100_000, ecs_lcm.point_cloud_t.SOURCE_CAMERA, "camera", utime)


def goal(lines) -> Goal:
    return Goal("unit", 0.008, np.asarray(lines, float), "empty", "unit.json")


STRAIGHT = [[[0.55 + 0.01 * i, -0.04, 0.0], [0.55 + 0.01 * i, 0.04, 0.0]] for i in range(4)]


@pytest.fixture(autouse=True)
def no_process(monkeypatch):
    """None of these starts a cell process: the launcher's way of starting one fails the test. (Only the launcher's:
    matplotlib runs fc-list once, the first time a machine draws the swept-area picture.)"""
    def refuse(*args, **kwargs):
        raise AssertionError(f"a process was started: {args[0] if args else kwargs}")
    refusing = types.ModuleType("subprocess")
    refusing.__dict__.update(vars(subprocess))
    refusing.Popen = refuse
    monkeypatch.setattr(launcher, "subprocess", refusing)


@pytest.fixture
def runtime(tmp_path):
    def make(lines=STRAIGHT, *overrides, model=None):
        config = load_config(EcsConfig, None, [*QUICK, *overrides])
        bus, clock = open_bus("memq://"), SimulatedClock()
        cell = ScriptedCell(config, bus, clock)
        tool = load_spatula(config.cell.tool)
        model = model or RigidContactModel(tool, config.cell.flange_to_tool_m, config.cell.table_height_m, 0.004)
        g = goal(lines)
        record = RunRecord(goal=g, model=model.name, config_path="unit", overrides=[])
        rt = Runtime(config, g, model, cell, np.eye(4), config.cell.tool, record, Recorder(tmp_path / "run.lcmlog"))
        return rt, cell
    return make


class NanModel(RigidContactModel):
    name = "nan"

    def current(self, state):
        f = super().current(state)
        return type(f)(f.probability, np.full_like(f.line_ee, np.nan), f.wrench)


class MisplacedModel(RigidContactModel):
    """A model that puts the contact `shift` (EE frame) from where the tool's geometry has it, in every state: an
    encoder reading a tool unlike those it was trained on."""
    name = "misplaced"

    def __init__(self, *args, shift):
        super().__init__(*args)
        self.shift = np.asarray(shift, float)

    def features_at(self, T_world_ee):
        f = super().features_at(T_world_ee)
        return type(f)(f.probability, f.line_ee + self.shift, f.wrench)


def misplaced(runtime_config_tool, shift):
    config, tool = runtime_config_tool
    return MisplacedModel(tool, config.cell.flange_to_tool_m, config.cell.table_height_m, 0.004, shift=shift)


@pytest.fixture
def config_tool():
    config = load_config(EcsConfig, None, QUICK)
    return config, load_spatula(config.cell.tool)


def test_the_line_anchor_moves_a_misplaced_models_lines_back_onto_the_geometry(runtime, config_tool):
    """line_anchor = approach: at the first plan the offset between the model's contact and the geometry's is taken
    and every line after it is moved by it; the record keeps it, so a recorded decision replays. The offset is the
    model's own: taken before its lines are held within the blade (the shift across puts one endpoint past an edge)."""
    shift = np.array([0.015, 0.006, -0.004])
    rt, _ = runtime(STRAIGHT, "runtime.model.line_anchor=approach", model=misplaced(config_tool, shift))
    stop = rt.run()
    assert stop.reason in ("goal reached", "max steps"), stop.message
    np.testing.assert_allclose(rt.line_offset, -shift, atol=1e-9)
    column = PLANNER_INPUT_FIELDS.index("line_offset")
    assert all(np.allclose(row[column], -shift) for row in rt.record.planner_inputs)
    state = rt.model.encode(ModelInput(None, None, rt.arm.pose()))
    np.testing.assert_allclose(rt.model.current(state).line_ee, rt.geometry.current(rt.arm.pose()).line_ee,
                               atol=1e-9)


def test_without_the_line_anchor_the_models_lines_stay_as_they_are(runtime, config_tool):
    rt, _ = runtime(STRAIGHT, "runtime.model.line_anchor=none", "runtime.model.line_within_blade=false",
                    model=misplaced(config_tool, [0.015, 0.0, 0.0]))
    rt.run()
    assert not rt.line_offset.any() and rt.model.name == "misplaced" and not hasattr(rt.model, "offset")


def test_the_models_endpoints_are_held_within_the_blades_width(runtime, config_tool):
    """line_within_blade: an endpoint the model puts past the blade's edge (EE y beyond +-width/2) is planned with
    at the edge; the other endpoint, inside, stays where the model put it."""
    _, tool = config_tool
    shift = np.array([0.0, 0.01, 0.0])
    rt, _ = runtime(STRAIGHT, "runtime.model.line_anchor=none", "runtime.model.line_within_blade=true",
                    model=misplaced(config_tool, shift))
    stop = rt.run()
    assert stop.reason in ("goal reached", "max steps"), stop.message
    pose = rt.arm.pose()  # the blade on the table, as the run left it
    state = rt.model.encode(ModelInput(None, None, pose))
    unbounded = rt.learned.current(state).line_ee
    assert unbounded[:, 1].max() > 0.5 * tool.width_m + 0.005  # the shift does reach past the edge
    held = rt.model.current(state).line_ee
    np.testing.assert_allclose(np.sort(held[:, 1]), [unbounded[:, 1].min(), 0.5 * tool.width_m], atol=1e-12)
    rolled = rt.model.plan_rollout(state, np.zeros((4, 3, 6)))
    assert np.abs(rolled.line_ee[..., 1]).max() <= 0.5 * tool.width_m + 1e-12


def test_a_model_far_from_the_tools_geometry_is_refused_before_any_action(runtime, config_tool):
    rt, cell = runtime(STRAIGHT, "runtime.model.line_anchor=approach",
                       "runtime.model.line_anchor_max_m=0.02", model=misplaced(config_tool, [0.03, 0.0, 0.0]))
    accepted_after_approach = []
    approach = rt.approach

    def approach_and_count():
        move_end = approach()
        accepted_after_approach.append(cell.accepted)
        return move_end
    rt.approach = approach_and_count
    stop = rt.run()
    assert stop.reason == "model refused" and "30.0 mm" in stop.message and "--spatula" in stop.message
    assert not rt.record.plans and cell.accepted == accepted_after_approach[0] > 0  # no target after the approach


def test_goal_lines_the_current_line_has_reached_are_passed_before_planning(runtime):
    """goal_advance = current: where the approach put the blade on every line of a goal, the first action is
    planned for the last one; the paper's rule (predicted) plans it for line 1, since it only looks at the line after
    an action. The last line is reached by the prediction in both: one action."""
    here = [STRAIGHT[0]] * 4
    for advance, tracked in (("current", 3), ("predicted", 1)):
        rt, _ = runtime(here, f"runtime.goal_advance={advance}", "runtime.goal_spacing_m=0")
        # wide enough for the unbent blade's contact at the approach, a few mm behind the edge it is aimed with
        rt.goal = dataclasses.replace(rt.goal, epsilon_m=0.02)
        assert rt.run().reason == "goal reached"
        assert [p["goal_index"] for p in rt.record.plans] == [tracked], advance


def test_the_last_line_is_passed_only_from_within_epsilon_of_it(runtime):
    """goal_advance = current: an action predicted to reach the last line does not end the run while the current
    line is still further than epsilon from it (the prediction may over-state the motion); the paper's rule ends it
    on that prediction."""
    far = [STRAIGHT[0], [[0.562, -0.04, 0.0], [0.562, 0.04, 0.0]]]
    plans = {}
    for advance in ("current", "predicted"):
        rt, _ = runtime(far, f"runtime.goal_advance={advance}", "runtime.goal_spacing_m=0")
        assert rt.run().reason == "goal reached"
        plans[advance] = len(rt.record.plans)
    # one goal line ahead, so both modes differ only in how the last line is passed
    assert plans["current"] > plans["predicted"], plans


def test_the_record_and_the_status_speak_of_the_goal_files_lines_whatever_the_resampling(runtime):
    """goal_spacing_m: the planner tracks 10 mm goals as 4 mm steps (three per goal), but what it publishes and
    records counts the file's lines."""
    rt, _ = runtime(STRAIGHT, "runtime.goal_spacing_m=0.004", "runtime.max_steps=8")
    statuses = []
    rt.bus.subscribe(channels.PLANNER_STATUS, lambda _c, data: statuses.append(ecs_lcm.planner_status_t.decode(data)))
    assert len(rt.track) == 1 + 3 * (len(STRAIGHT) - 1) and rt.track_source.tolist() == [0, 1, 1, 1, 2, 2, 2, 3, 3, 3]
    rt.run()
    indices = [p["goal_index"] for p in rt.record.plans]
    assert indices and indices == sorted(indices) and set(indices) <= {1, 2, 3}
    assert statuses and {m.num_goals for m in statuses} == {len(STRAIGHT)}
    assert all(0 <= m.goal_index <= len(STRAIGHT) for m in statuses)


def test_a_goal_the_rigid_model_tracks_is_reached(runtime):
    rt, cell = runtime([STRAIGHT[0], STRAIGHT[0]])  # the approach puts the blade on line 0, which is line 1 too
    stop = rt.run()
    assert (stop.reason, stop.code) == ("goal reached", FAULT.FAULT_CLEARED), stop.message
    assert cell.accepted >= 2 and len(rt.record.plans) >= 1


def test_the_contact_pivot_follows_the_contact_and_keeps_the_warm_start_the_same_motion(runtime):
    """runtime.mppi.pivot = contact: the samples turn about the contact line's midpoint once p(contact) >= psi; the
    warm start re-expressed about the new pivot is, in the EE frame, the motion it was."""
    from types import SimpleNamespace
    rt, _ = runtime(STRAIGHT, "runtime.mppi.pivot=contact")
    ee_motion = np.tile([0.002, 0.001, 0.0, 0.03, 0.0, 0.05], (rt.rc.mppi.horizon, 1))
    rt.mppi.mean = ee_motion.copy()
    line = np.array([[0.0, -0.04, 0.27], [0.0, 0.04, 0.27]])
    assert not rt.move_pivot(SimpleNamespace(probability=0.1, line_ee=line)).any()  # no contact: the EE origin
    np.testing.assert_allclose(rt.mppi.mean, ee_motion)
    pivot = rt.move_pivot(SimpleNamespace(probability=0.9, line_ee=line))
    np.testing.assert_allclose(pivot, [0.0, 0.0, 0.27])
    np.testing.assert_allclose(se3.action_about_point(rt.mppi.mean, pivot), ee_motion, atol=1e-12)
    assert np.abs(rt.mppi.mean[:, :3] - ee_motion[:, :3]).max() > 1e-3  # a roll about the tip moves the origin otherwise
    stop = rt.run()
    assert stop.reason in ("goal reached", "max steps"), stop.message


def test_the_planner_inputs_recorded_replay_the_decision(runtime, tmp_path):
    """planner_inputs.npz holds what the planner saw at each action: planned again from it, with the run's seed and
    warm start, the first action comes out as the run chose it (what ecs_train.planner's check relies on)."""
    rt, _ = runtime(STRAIGHT, "runtime.max_steps=2")
    rt.run()
    write_report(rt.record, tmp_path, "max steps", "", 1.0, 0)
    with np.load(tmp_path / PLANNER_INPUTS) as d:
        inputs = {name: d[name] for name in PLANNER_INPUT_FIELDS}
    n, P, T = len(rt.record.plans), rt.cfg.dataset.cloud.num_points, rt.rc.mppi.horizon
    assert n == 2 and inputs["cloud_ee"].shape == (n, P, 3) and inputs["goal_window"].shape == (n, T, 2, 3)
    assert inputs["warm_start"].shape == (n, T, 6) and not inputs["warm_start"][0].any()
    mppi = Mppi(rt.rc.mppi)
    pivot = inputs["pivot"][0]
    mppi.mean = se3.action_at_point(inputs["warm_start"][0], pivot)
    T0 = inputs["T_world_ee"][0]
    state = rt.model.encode(ModelInput(inputs["cloud_ee"][0], inputs["wrench_history"][0], T0))
    plan = mppi.plan(lambda A: eq3.rollout_cost(rt.model, state, T0, se3.action_about_point(A, pivot),
                                                inputs["goal_window"][0], rt.rc.cost, rt.workspace, full=False)[0])
    np.testing.assert_allclose(se3.action_about_point(plan.action, pivot), inputs["action"][0], atol=1e-12)
    np.testing.assert_allclose(inputs["action"][0], rt.record.plans[0]["action"], atol=1e-6)


def test_each_executed_action_says_where_its_time_went(runtime, tmp_path):
    rt, _ = runtime(STRAIGHT, "runtime.max_steps=2")
    rt.run()
    for plan in rt.record.plans:
        assert list(plan["phases_ms"]) == ["cloud", "wrench", "plan", "measure", "send", "publish", "move", "settle",
                                           "dwell"]
        assert all(v >= 0 for v in plan["phases_ms"].values())
        assert plan["cpu_ms"] > 0  # it planned: the process did work
    summary = json.loads(write_report(rt.record, tmp_path, "max steps", "", 1.0, 0)[0].read_text())
    assert set(summary["action_phases_ms_median"]) == set(rt.record.plans[0]["phases_ms"])
    assert summary["actions_per_s"] > 0 and summary["action_cpu_ms_median"] > 0
    assert set(summary["startup_s"]) == {"arm_s", "approach_s"} and summary["startup_s"]["approach_s"] > 0


@pytest.mark.parametrize("band_n", [0.0, 0.2])
def test_the_force_criterion_waits_for_a_ringing_contact(runtime, band_n):
    """With settle_force_band_n, the model's wrench input is taken once the force has stopped ringing; without it
    (0), the fixed dwell alone lets the ringing through."""
    rt, cell = runtime(STRAIGHT, "runtime.max_steps=2", f"runtime.settle_force_band_n={band_n}", "runtime.settle_s=0")
    cell.ring_n, cell.ring_us = 1.0, 300_000
    rt.run()
    spread = [np.ptp(history[:, 2]) for history in (r[1] for r in rt.record.planner_inputs[1:])]
    assert len(spread) == 1
    assert (spread[0] <= band_n) if band_n else (spread[0] == pytest.approx(2.0))


def test_a_contact_that_never_settles_ends_the_run_saying_so(runtime):
    rt, cell = runtime(STRAIGHT, "runtime.settle_force_band_n=0.2", "runtime.step_timeout_s=0.5")
    cell.ring_n, cell.ring_us = 1.0, 10**12
    stop = rt.run()
    assert stop.reason == "bridge fault" and "contact force did not settle within 0.2 N in 0.5 s" in stop.message


def test_action_phases_known_numbers():
    plans = [{"phases_ms": {"cloud": 10.0, "move": 40.0, "settle": 200.0, "plan": 50.0, "dwell": 100.0},
              "cpu_ms": 30.0},
             {"phases_ms": {"cloud": 30.0, "move": 60.0, "settle": 240.0, "plan": 70.0, "dwell": 100.0},
              "cpu_ms": 50.0}, {"index": 2}]
    figures = action_phases(plans)
    assert figures["action_phases_ms_median"] == {"cloud": 20.0, "move": 50.0, "settle": 220.0, "plan": 60.0,
                                                  "dwell": 100.0}
    assert figures["action_overhead_ms_median"] == 80.0  # (60 + 100) / 2: everything but move, settle and dwell
    assert figures["action_cpu_ms_median"] == 40.0
    assert figures["actions_per_s"] == round(2 / 0.9, 3)  # 2 actions in 400 + 500 ms
    assert action_phases([{"index": 0}]) == {}


def test_max_steps(runtime):
    rt, _ = runtime(STRAIGHT, "runtime.max_steps=1")
    stop = rt.run()
    assert stop.reason == "max steps" and "max_steps = 1" in stop.message
    assert len(rt.record.plans) == 1


def test_contact_lost_without_recoveries_stops_the_run(runtime):
    rt, cell = runtime(STRAIGHT, "runtime.max_steps_without_contact=2", "runtime.contact_recoveries=0")
    cell.force_n = np.zeros(3)  # the F/T measures no contact
    stop = rt.run()
    assert (stop.reason, stop.code) == ("contact lost", FAULT.FAULT_CONTACT_LOST), stop.message
    assert stop.message == "no measured contact for 2 actions (max_steps_without_contact = 2)"
    assert rt.record.recoveries == [] and len(rt.record.plans) == 1  # the plan made without contact was not sent


def pressed_down(before, after, press_m):
    """after is before moved press_m straight down, nothing else."""
    expected = before.copy()
    expected[2, 3] -= press_m
    return np.allclose(after, expected, atol=1e-9)


def test_a_run_that_lost_contact_presses_the_blade_back_down_then_stops_when_its_presses_are_spent(runtime):
    """runtime.contact_recoveries: contact lost for max_steps_without_contact actions -> the blade is pressed straight
    down until the unbent blade's lowest point is approach_depth_m below the table, as the approach left it; a press
    that finds no contact counts as one more action without it; once the run's presses are spent it stops."""
    rt, cell = runtime(STRAIGHT + [[[0.59 + 0.01 * i, -0.04, 0.0], [0.59 + 0.01 * i, 0.04, 0.0]] for i in range(4)],
                       "runtime.max_steps_without_contact=2", "runtime.contact_recoveries=2", "runtime.max_steps=20")
    cell.force_n, cell.lift_m = np.zeros(3), 0.003  # no contact, and the arm stops 3 mm above every target
    stop = rt.run()
    assert (stop.reason, stop.code) == ("contact lost", FAULT.FAULT_CONTACT_LOST), stop.message
    assert "no measured contact for 2 actions" in stop.message and "2 contact recoveries are spent" in stop.message
    assert [r["index"] for r in rt.record.recoveries] == [1, 2]  # the second press found no contact either
    geometry = rt.geometry.points_ee
    for recovery in rt.record.recoveries:
        k = recovery["index"]
        before = rt.record.measurements[k]["ee_position_m"]
        T_before = next(T for T in cell.targets if np.allclose(T[:3, 3], before, atol=1e-5))
        lowest = se3.transform_points(T_before, geometry)[:, 2].min() - rt.cfg.cell.table_height_m
        press_m = lowest + rt.rc.approach_depth_m
        assert recovery["press_mm"] == pytest.approx(1e3 * press_m, abs=0.01) and press_m > 0.002
        reached = cell.targets[next(i for i, T in enumerate(cell.targets) if T is T_before) + 1]
        assert pressed_down(T_before, reached, press_m - cell.lift_m)  # commanded press_m down, reached 3 mm higher
    assert len(rt.record.plans) == 1  # nothing planned without contact was sent


def test_a_press_that_finds_the_contact_again_lets_the_run_go_on(runtime):
    rt, cell = runtime(STRAIGHT, "runtime.max_steps_without_contact=2", "runtime.contact_recoveries=1",
                       "runtime.max_steps=6")
    cell.force_n = np.zeros(3)
    presses = []

    def contact_when_pressed(before, after):  # only a straight-down move after the approach brings it back
        if rt.record.plans and np.allclose(before[:3, :3], after[:3, :3]) and \
                np.allclose(before[:2, 3], after[:2, 3]) and after[2, 3] < before[2, 3]:
            presses.append(after)
            cell.force_n = np.array([0.0, 0.0, 3.0])
    cell.on_target = contact_when_pressed
    stop = rt.run()
    assert stop.reason in ("goal reached", "max steps"), stop.message
    assert len(presses) == 1 and [r["index"] for r in rt.record.recoveries] == [1]
    assert [m["in_contact"] for m in rt.record.measurements][:3] == [False, False, True]
    assert len(rt.record.plans) == len(rt.record.measurements) - 2 - (stop.reason == "goal reached")


def test_a_blade_too_far_above_the_table_is_not_pressed(runtime):
    rt, cell = runtime(STRAIGHT, "runtime.max_steps_without_contact=1", "runtime.contact_recovery_max_m=0.004")
    cell.force_n, cell.lift_m = np.zeros(3), 0.008  # the approach left the blade 8 - 6 mm above the table
    stop = rt.run()
    assert (stop.reason, stop.code) == ("contact lost", FAULT.FAULT_CONTACT_LOST), stop.message
    assert stop.message.startswith("no measured contact for 1 actions (max_steps_without_contact = 1); the blade is ")
    assert stop.message.endswith(" mm above the table, further than a recovery presses (contact_recovery_max_m = "
                                 "0.004)")
    assert rt.record.recoveries == [] and rt.record.plans == []


def test_a_bridge_streaming_no_raw_f_t_is_not_asked_to_arm(runtime):
    """The bridge arms on the mean of its last bridge.tare_samples raw records (its force tare): without them the run
    stops before arming, naming the sensor, and nothing is sent."""
    rt, cell = runtime()
    cell.silent_ft = True
    stop = rt.run()
    assert (stop.reason, stop.code) == ("bridge fault", FAULT.FAULT_DEVICE_MISSING)
    assert "no force tare: 0 of the 50 raw F/T records" in stop.message
    assert cell.arm_requests == 0 and cell.accepted == 0


def test_no_filtered_wrench_is_stale_input(runtime):
    rt, cell = runtime()
    cell.silent_wrench = True
    stop = rt.run()
    assert (stop.reason, stop.code) == ("stale input", FAULT.FAULT_STALE_INPUT)
    assert "filtered wrench" in stop.message


def test_a_non_finite_model_stops_the_run(runtime):
    config = load_config(EcsConfig)
    rt, _ = runtime(STRAIGHT, model=NanModel(load_spatula("train_a"), config.cell.flange_to_tool_m))
    stop = rt.run()
    assert (stop.reason, stop.code) == ("model not finite", FAULT.FAULT_MODEL_NOT_FINITE), stop.message
    # The state it could not plan from was measured and recorded all the same; nothing was planned or sent.
    assert [m["index"] for m in rt.record.measurements] == [0] and rt.record.plans == []


def test_a_rejected_target_is_a_bridge_fault(runtime):
    rt, cell = runtime()
    cell.reject_targets = True
    stop = rt.run()
    assert (stop.reason, stop.code) == ("bridge fault", FAULT.FAULT_COMMAND_REJECTED), stop.message
    assert cell.accepted == 0  # nothing moved


def test_a_latched_guard_fault_names_its_reason(runtime):
    rt, cell = runtime()
    original_tick = cell.tick

    def tick(utime):
        if cell.accepted >= 1:
            cell.latch_fault = True
        original_tick(utime)
    cell.tick = tick
    stop = rt.run()
    assert stop.reason == "bridge fault" and "force 45.0 N" in stop.message, stop.message


def test_a_dead_process_ends_the_run(runtime):
    rt, cell = runtime()
    original_tick = cell.tick

    def tick(utime):
        if cell.accepted >= 1:
            cell.dead = "ecs-ft"
        original_tick(utime)
    cell.tick = tick
    stop = rt.run()
    assert (stop.reason, stop.code) == ("process died", FAULT.FAULT_PROCESS_DIED) and "ecs-ft died" in stop.message


def test_an_interrupt_ends_the_run_cleanly(runtime):
    rt, cell = runtime()
    original_tick = cell.tick

    def tick(utime):
        if cell.accepted >= 1:
            rt.request_stop()
        original_tick(utime)
    cell.tick = tick
    stop = rt.run()
    assert (stop.reason, stop.code) == ("interrupted", FAULT.FAULT_CLEARED)


def test_no_bridge_is_a_missing_device(runtime):
    rt, cell = runtime()
    cell.tick = lambda utime: None  # nothing answers
    stop = rt.run()
    assert (stop.reason, stop.code) == ("bridge fault", FAULT.FAULT_DEVICE_MISSING)
    assert "robot state from firmware_bridge" in stop.message


def test_a_stalled_goal_is_planned_at_the_stall_temperature_and_recorded_so(runtime, tmp_path, monkeypatch):
    """runtime.mppi.stall_actions: once the tracked goal line has not advanced for that many actions, the plans weigh
    their samples at stall_temperature (and sample stall_sigma_scale x sigma) until it advances; each plan records
    whether it was planned so."""
    weighed = []
    plan = Mppi.plan
    monkeypatch.setattr(Mppi, "plan", lambda self, cost_fn: weighed.append(self.temperature) or plan(self, cost_fn))
    # Lines 3 cm apart, a step at most 1 cm: the goal cannot advance on every action.
    far = [[[0.55 + 0.03 * i, -0.04, 0.0], [0.55 + 0.03 * i, 0.04, 0.0]] for i in range(3)]
    rt, _ = runtime(far, "runtime.max_steps=6", "runtime.goal_spacing_m=0", "runtime.mppi.stall_actions=2",
                    "runtime.mppi.stall_sigma_scale=1.0", "runtime.mppi.stall_temperature=0.0005")
    rt.run()
    stalled = [p["stalled"] for p in rt.record.plans]
    assert not stalled[0] and any(stalled)
    assert weighed == [0.0005 if s else rt.rc.mppi.temperature for s in stalled]
    summary = json.loads(write_report(rt.record, tmp_path, "max steps", "", 1.0, 0)[0].read_text())
    assert summary["stalled_steps"] == sum(stalled)


def test_a_goal_with_a_normal_force_and_the_rigid_model_is_refused_before_anything_starts(repo, tmp_path, capsys):
    from ecs_runtime.runtime import main as runtime_main
    goal = json.loads((repo / "goals/scrape_target.json").read_text())
    goal["normal_force_n"] = 3.0
    path = tmp_path / "pressed.json"
    path.write_text(json.dumps(goal))
    assert runtime_main(["--goal", str(path), "--set", 'runtime.model.kind="rigid"']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "normal_force_n needs a model that predicts the wrench" in err[0], err


def test_the_footprint_picture_outlines_the_scenes_obstacles_and_draws_the_goal(tmp_path):
    """Red hatching where the scene's obstacles stand, blue goal lines: what the paste was scraped between."""
    import matplotlib.image
    from ecs_runtime.config import Obstacle
    before = np.zeros((40, 60), bool)
    before[10:20, 20:40] = True
    masks = {"before": before, "after": before & False, "extent_m": (0.5, 0.56, -0.02, 0.02)}
    scrape = {"mass_removed_pct": 100.0, "footprint_removed_pct": 100.0}
    goal_lines = np.array([[[0.52, -0.01, 0.0], [0.52, 0.01, 0.0]]])

    def colour_pixels(path, rgb):
        img = matplotlib.image.imread(path)[..., :3]
        return int((np.abs(img - np.array(rgb) / 255.0).max(axis=-1) < 0.08).sum())
    red, blue = (214, 39, 40), (31, 119, 180)  # tab:red, tab:blue
    footprint_picture(masks, scrape, "bare", tmp_path / "bare.png")
    footprint_picture(masks, scrape, "scene", tmp_path / "scene.png", goal_lines,
                      (Obstacle("obstacle_0", (0.53, 0.015, 0.00025), (0.02, 0.01, 0.0005)),))
    assert colour_pixels(tmp_path / "bare.png", red) == 0 and colour_pixels(tmp_path / "bare.png", blue) == 0
    assert colour_pixels(tmp_path / "scene.png", red) > 50 and colour_pixels(tmp_path / "scene.png", blue) > 10
