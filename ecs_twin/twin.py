"""The digital twin, in process: reset(seed, spatula, scene), step(action) -> Observation. No network.

The EE is a free body driven to a target pose by a Cartesian impedance controller (with gravity compensation of
the arm and the configured tool load, as a Panda does), so commands are not executed exactly: in contact the EE
stops short of its target by about force / stiffness. The F/T sensor sits between flange and tool and reads the
tool's weight at rest, plus bias and noise.

Frames: world = robot base; table top at z = 0 (model.TABLE_TOP_Z_M). EE = flange, z along the flange axis. The
F/T sensor frame is the flange frame moved cell.flange_to_tool_m along z. Wrenches from the sensor are what the tool
exerts on the sensor, in the sensor frame (a hanging tool reads its weight along world -z).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np

from ecs_runtime import se3
from ecs_runtime.config import EcsConfig
from ecs_runtime.geometry import furthest_pair
from ecs_twin import material
from ecs_twin import model as cell
from ecs_twin.camera import RayCastSensor
from ecs_runtime.spatula import Spatula, blade_frame_in_tool, ee_pose_for_tip, load_spatula

GRAVITY = np.array([0.0, 0.0, -9.81])
CONTROL_PERIOD_S = 0.001  # the Panda's torque loop
FACE_SAMPLES = 9  # per side of each blade cell face, for the geometric contact line


@dataclasses.dataclass(frozen=True)
class GroundTruth:
    in_contact: bool  # the tool touches the table (MuJoCo contacts with positive normal force)
    line_world_m: np.ndarray | None  # (2, 3) furthest pair of blade points on the table, or None
    contact_force_world_n: np.ndarray  # (3,) total force of the table on the tool
    normal_force_n: float  # its component along the table normal
    max_penetration_m: float  # deepest tool-table contact
    obstacle_contacts: int  # tool-obstacle contacts now


@dataclasses.dataclass(frozen=True)
class Observation:
    time_s: float
    T_world_ee: np.ndarray  # realized EE pose (4, 4)
    T_world_target: np.ndarray  # commanded target of the last action (4, 4)
    ee_twist: np.ndarray  # (6,) linear m/s, angular rad/s, world frame
    wrench: np.ndarray  # (6,) F/T reading now: N, N*m, sensor frame (noise and bias included)
    wrench_stream: np.ndarray  # (n, 7) [time_s, fx, fy, fz, tx, ty, tz] sampled at rdt_rate_hz during the step
    truth: GroundTruth
    settle_s: float  # how long the last action took to settle after its move (0 if none)
    settled: bool  # whether it settled before settle_max_s
    move_end_time_s: float  # when the setpoint reached the target (the action "completed"; settling follows)
    T_world_ee_at_move_end: np.ndarray  # (4, 4) realized EE pose then


class TwinError(RuntimeError):
    """Raised for bad input to the twin (the message says what)."""


class Twin:
    def __init__(self, config: EcsConfig):
        """The twin of config.cell (its tool, sensor stack, table and arm impedance), simulated as config.sim says."""
        self.cfg, self.cell = config.sim, config.cell
        if self.cell.table_height_m != cell.TABLE_TOP_Z_M:
            raise TwinError(f"cell.table_height_m: the twin's table top is at z = {cell.TABLE_TOP_Z_M} m, "
                            f"got {self.cell.table_height_m}")
        self.camera = RayCastSensor(self.cfg.camera)
        self.scanner = RayCastSensor(self.cfg.scanner)
        self._models: dict[tuple, tuple[mujoco.MjModel, Spatula]] = {}
        self.model = self.data = self.spatula = None
        self.scene = None
        self.rng = np.random.default_rng(self.cfg.seed)
        self.reset(self.cfg.seed, self.cell.tool, self.cfg.scene)

    # ---------------------------------------------------------------------------------------------------------
    # Building and resetting

    def _build(self, spatula: Spatula, scene: str) -> mujoco.MjModel:
        c = self.cfg
        sphere = None
        if c.tool == "sphere":
            s = c.calibration_sphere
            sphere = cell.CalibrationSphere(s.radius_m, s.offset_in_ee_m, s.rod_radius_m)
        xml = cell.build_mjcf(spatula, scene, c.layout, timestep_s=c.timestep_s, ee_mass_kg=c.arm.ee_mass_kg,
                              ee_inertia_kgm2=c.arm.ee_inertia_kgm2, ft_offset_m=self.cell.flange_to_tool_m,
                              damping_time_s=c.blade_damping_time_s,
                              contact_solref=(c.contact_timeconst_s, c.contact_dampratio), sphere=sphere)
        return mujoco.MjModel.from_xml_string(xml)

    def reset(self, seed: int, spatula: str | Path | Spatula | None = None, scene: str | None = None,
              T_world_ee: np.ndarray | None = None) -> Observation:
        """Starts an episode: the tool hovers at the configured start pose (or T_world_ee), at rest."""
        if spatula is None:
            spatula = self.spatula or self.cell.tool
        if not isinstance(spatula, Spatula):
            spatula = load_spatula(spatula)
        scene = scene or self.scene or self.cfg.scene
        if scene not in cell.SCENES:
            raise TwinError(f"unknown scene {scene!r}; expected one of {', '.join(cell.SCENES)}")
        key = (spatula, scene)
        if key not in self._models:
            self._models[key] = self._build(spatula, scene)
        self.model, self.spatula, self.scene = self._models[key], spatula, scene
        self.data = mujoco.MjData(self.model)
        self.rng = np.random.default_rng(seed)
        self._index_model()
        T = self.start_pose() if T_world_ee is None else np.asarray(T_world_ee, float)
        self._set_ee_pose(T)
        self.T_target = T.copy()
        self.T_setpoint = T
        mujoco.mj_forward(self.model, self.data)
        self._material_before = self.material_state() if self.paste is not None else None
        return self._observe(np.zeros((0, 7)), 0.0, True, self.data.time, self.ee_pose())

    def _index_model(self):
        m = self.model
        self.ee_body = m.body("ee").id
        self.tool_body = m.body("tool").id
        self.ft_site = m.site("ft").id
        self.table_geom = m.geom("table").id
        if self.cfg.tool == "sphere":
            self.blade_geoms = np.zeros(0, int)
            self.tool_geoms = {m.geom("calib_rod").id, m.geom("calib_sphere").id}
        else:
            names = cell.blade_cell_names(self.spatula)
            self.blade_geoms = np.array([m.geom(n).id for n in names])
            self.tool_geoms = set(self.blade_geoms.tolist()) | {m.geom("handle").id}
        self.obstacle_geoms = {g for g in range(m.ngeom) if m.geom(g).name.startswith("obstacle")}
        self._index_paste()
        half = np.array([self.spatula.cell_length_m / 2, self.spatula.cell_width_m / 2, self.spatula.thickness_m / 2])
        s = np.linspace(-1.0, 1.0, FACE_SAMPLES)
        gx, gy = np.meshgrid(s, s)
        face = np.stack([gx.ravel(), gy.ravel()], axis=1) * half[:2]
        self._cell_points = np.concatenate([np.column_stack([face, np.full(len(face), z)]) for z in (-half[2], half[2])])
        self.tool_mass_kg = float(m.body_subtreemass[self.tool_body])
        c = self.cfg.arm
        total_mass = c.ee_mass_kg + self.tool_mass_kg
        mujoco.mj_forward(m, self.data)
        lever = np.linalg.norm(self.data.subtree_com[self.tool_body] - self.data.xpos[self.ee_body])
        total_inertia = c.ee_inertia_kgm2 + self.tool_mass_kg * lever**2
        self._kp = self.cell.arm.translational_stiffness_n_per_m
        self._kr = self.cell.arm.rotational_stiffness_nm_per_rad
        self._dp = 2.0 * c.damping_ratio * math.sqrt(self._kp * total_mass)
        self._dr = 2.0 * c.damping_ratio * math.sqrt(self._kr * total_inertia)
        self._ee_dof = m.jnt_dofadr[m.body_jntadr[self.ee_body]]
        self._scratch = np.zeros((6, 3))
        self._force, self._torque = np.zeros(3), np.zeros(3)
        self._bind_views()
        self._lift = -self.tool_mass_kg * GRAVITY
        ft = self.cfg.ft
        self._ft_bias = np.concatenate([ft.force_bias_n, ft.torque_bias_nm])
        self._ft_noise_std = np.array([ft.force_noise_n] * 3 + [ft.torque_noise_nm] * 3)
        self._control_period_steps = max(1, int(round(CONTROL_PERIOD_S / self.cfg.timestep_s)))
        self._control_countdown = 0
        self._ft_period_steps = max(1, int(round(1.0 / (self.cfg.ft.rdt_rate_hz * self.cfg.timestep_s))))

    def _bind_views(self):
        """Views into mjData that the control loop reads and writes (valid for the life of self.data)."""
        d, ee, dof = self.data, self.ee_body, self._ee_dof
        self._ee_xquat, self._ee_xpos, self._ee_xfrc = d.xquat[ee], d.xpos[ee], d.xfrc_applied[ee]
        self._ee_linvel, self._ee_angvel_local = d.qvel[dof:dof + 3], d.qvel[dof + 3:dof + 6]
        self._tool_com = d.subtree_com[self.tool_body]
        self._sensor_force, self._sensor_torque = d.sensordata[0:3], d.sensordata[3:6]

    def start_pose(self) -> np.ndarray:
        """EE pose that puts the blade tip centre at start_tip_position_m, blade pitched down, pointing +x.

        With the calibration sphere: flange pointing down above the work area, the sphere hanging below it."""
        if self.cfg.tool == "sphere":
            return se3.make_pose(se3.rotvec_to_matrix([math.pi, 0.0, 0.0]), self.cfg.calibration_sphere.start_ee_position_m)
        tip = self.cfg.arm.start_tip_position_m if self.scene == "empty" else self.cfg.layout.start_tip_position_m
        return ee_pose_for_tip(self.spatula, self.cell.flange_to_tool_m, tip, [1.0, 0.0, 0.0],
                               self.cfg.arm.start_blade_pitch_deg)

    def _set_ee_pose(self, T: np.ndarray):
        p, q = se3.pose_to_pq(T)
        adr = self.model.jnt_qposadr[self.model.body_jntadr[self.ee_body]]
        self.data.qpos[adr:adr + 3] = p
        self.data.qpos[adr + 3:adr + 7] = q
        self.data.qvel[:] = 0

    # ---------------------------------------------------------------------------------------------------------
    # Control and physics

    @property
    def T_setpoint(self) -> np.ndarray:
        return se3.pose_from_pq(self._p_setpoint, self._q_setpoint)

    @T_setpoint.setter
    def T_setpoint(self, T: np.ndarray):
        self._p_setpoint = np.array(T[:3, 3], float)
        self._q_setpoint = se3.matrix_to_quat(T[:3, :3])

    def _set_setpoint_pq(self, p: np.ndarray, q: np.ndarray):
        self._p_setpoint, self._q_setpoint = p, q

    def ee_pose(self) -> np.ndarray:
        return se3.make_pose(self.data.xmat[self.ee_body].reshape(3, 3), self.data.xpos[self.ee_body])

    def ee_twist(self) -> np.ndarray:
        adr = self.model.jnt_dofadr[self.model.body_jntadr[self.ee_body]]
        v = self.data.qvel[adr:adr + 3]
        w_local = self.data.qvel[adr + 3:adr + 6]
        return np.concatenate([v, self.data.xmat[self.ee_body].reshape(3, 3) @ w_local])

    def _apply_control(self):
        # Runs every control tick, so it sticks to MuJoCo's 3-vector helpers on preallocated views.
        d, s, f, tq = self.data, self._scratch, self._force, self._torque
        xquat, xpos = self._ee_xquat, self._ee_xpos
        mujoco.mju_subQuat(s[0], self._q_setpoint, xquat)  # orientation error, EE frame
        mujoco.mju_rotVecQuat(s[1], s[0], xquat)  # ... in the world frame
        mujoco.mju_rotVecQuat(s[2], self._ee_angvel_local, xquat)  # angular velocity, world
        mujoco.mju_sub3(s[3], self._p_setpoint, xpos)
        mujoco.mju_scl3(f, s[3], self._kp)
        mujoco.mju_addToScl3(f, self._ee_linvel, -self._dp)
        mujoco.mju_scl3(tq, s[1], self._kr)
        mujoco.mju_addToScl3(tq, s[2], -self._dr)
        # Load compensation: the arm holds up the configured tool mass at the tool's centre of mass.
        mujoco.mju_addTo3(f, self._lift)
        mujoco.mju_sub3(s[4], self._tool_com, xpos)
        mujoco.mju_cross(s[5], s[4], self._lift)
        mujoco.mju_addTo3(tq, s[5])
        self._ee_xfrc[:3] = f
        self._ee_xfrc[3:] = tq

    def _index_paste(self):
        """The paste on the target (scenes but empty): its grids, its height field, the blade edge that scrapes it."""
        m, lay = self.model, self.cfg.layout
        self.paste = None
        self._paste_body = -1
        self._paste_countdown = 0
        self.obstacle_touches, self.obstacle_peak_force_n = 0, 0.0
        if self.scene == "empty" or not len(self.blade_geoms):
            return
        self.paste = material.Paste.patch(lay.target_center_m, lay.target_size_m, lay.material_thickness_m,
                                          lay.material_margin_m, lay.material_cell_m)
        self._paste_params = material.PasteParams(lay.cutting_pressure_pa, lay.adhesion_n_per_m, lay.pile_friction,
                                                  lay.lift_ratio, lay.material_density_kg_m3, lay.residue_m,
                                                  lay.pile_depth_m)
        hf = m.hfield(cell.PASTE_HFIELD).id
        self._hfield = (int(m.hfield_adr[hf]), int(m.hfield_nrow[hf] * m.hfield_ncol[hf]))
        self._paste_shown = False
        cols = self.spatula.blade_cols
        self._edge_geoms = self.blade_geoms[(self.spatula.blade_rows - 1) * cols:]
        dl, dw, t = self.spatula.cell_length_m, self.spatula.cell_width_m, self.spatula.thickness_m
        # Per tip cell (geom frame at its centre): the front edge's two corners on either face; the lower one scrapes.
        self._edge_local = np.array([[[dl / 2, -dw / 2, -t / 2], [dl / 2, -dw / 2, t / 2]],
                                     [[dl / 2, dw / 2, -t / 2], [dl / 2, dw / 2, t / 2]]])
        self._paste_period_steps = max(1, int(round(lay.material_period_s / self.cfg.timestep_s)))
        self._edge_before = None

    def blade_edge(self) -> np.ndarray:
        """(cols + 1, 3) points along the blade's tip edge, world frame, its lower face, across the width."""
        d = self.data
        xpos = d.geom_xpos[self._edge_geoms]
        xmat = d.geom_xmat[self._edge_geoms].reshape(-1, 3, 3)
        corners = np.einsum("gij,abj->gabi", xmat, self._edge_local) + xpos[:, None, None, :]  # (cols, side, face, 3)
        lower = np.take_along_axis(corners, corners[..., 2:3].argmin(axis=2)[..., None], axis=2)[:, :, 0]
        return np.concatenate([lower[:, 0], lower[-1:, 1]])

    def _act_on_paste(self):
        """The edge scrapes the paste since the last time; its reaction is held on the nearest tip cell until next."""
        edge = self.blade_edge()
        d = self.data
        if self._paste_body >= 0:
            d.xfrc_applied[self._paste_body] = 0.0
            self._paste_body = -1
        before, self._edge_before = self._edge_before, edge
        if before is None:
            return
        result = material.scrape(self.paste, before, edge, self._paste_params)
        if result.cut_m3 == 0.0 and result.pushed_m3 == 0.0:
            return
        self._paste_shown = False
        nearest = self._edge_geoms[np.argmin(np.linalg.norm(d.geom_xpos[self._edge_geoms] - result.point_m, axis=1))]
        body = int(self.model.geom_bodyid[nearest])
        d.xfrc_applied[body, :3] = result.force_n
        d.xfrc_applied[body, 3:] = np.cross(result.point_m - d.xipos[body], result.force_n)
        self._paste_body = body

    def _watch_obstacles(self):
        """Counts the scene ticks with the tool on an obstacle and keeps the largest contact force: a touch between
        two camera frames counts too."""
        if not self.obstacle_geoms:
            return
        total = sum(float(np.linalg.norm(force)) for _, other, force, _ in self._tool_contacts()
                    if other in self.obstacle_geoms)
        if total > 0.0:
            self.obstacle_touches += 1
            self.obstacle_peak_force_n = max(self.obstacle_peak_force_n, total)

    def _show_paste(self):
        """Writes the paste's heights into its height field, so the camera and the scanner see it as it is."""
        if self.paste is None or self._paste_shown:
            return
        adr, n = self._hfield
        self.model.hfield_data[adr:adr + n] = np.clip(self.paste.height / self.cfg.layout.material_max_height_m,
                                                      0.0, 1.0).ravel()
        self._paste_shown = True

    def physics_step(self, n: int = 1):
        # The controller runs at the Panda's 1 kHz and holds its wrench between ticks (zero-order hold).
        for _ in range(n):
            if self._control_countdown <= 0:
                self._apply_control()
                self._control_countdown = self._control_period_steps
            if self.paste is not None:
                if self._paste_countdown <= 0:
                    self._act_on_paste()
                    self._watch_obstacles()
                    self._paste_countdown = self._paste_period_steps
                self._paste_countdown -= 1
            self._control_countdown -= 1
            mujoco.mj_step(self.model, self.data)

    def set_setpoint(self, T_world_setpoint: np.ndarray):
        """Low-level: the pose the impedance controller tracks from now on (the bridge's interpolated setpoint)."""
        T = np.asarray(T_world_setpoint, float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise TwinError("setpoint must be a finite 4x4 pose")
        self.T_setpoint = T

    def true_wrench(self) -> np.ndarray:
        """(6,) what the tool exerts on the sensor, sensor frame, noise-free and unbiased."""
        mujoco.mj_rnePostConstraint(self.model, self.data)
        out = np.empty(6)
        out[:3], out[3:] = self._sensor_force, self._sensor_torque
        return -out

    def ft_reading(self) -> np.ndarray:
        """(6,) the sensor's reading: true wrench + bias + white noise."""
        return self.true_wrench() + self._ft_bias + self._ft_noise_std * self.rng.standard_normal(6)

    def step(self, action: np.ndarray) -> Observation:
        """One quasi-static action: target = T_world_ee * exp(action), interpolated over move_s, then settle.

        action: (6,) EE-frame delta (dx, dy, dz in m; rotation vector in rad).
        """
        action = np.asarray(action, float)
        if action.shape != (6,) or not np.all(np.isfinite(action)):
            raise TwinError(f"action must be 6 finite numbers, got {action!r}")
        start = self.ee_pose()
        target = start @ se3.exp6(action)
        return self.move_to(target)

    def move_to(self, T_world_target: np.ndarray) -> Observation:
        c = self.cfg.arm
        T_world_target = np.asarray(T_world_target, float)
        if T_world_target.shape != (4, 4) or not np.all(np.isfinite(T_world_target)):
            raise TwinError("target must be a finite 4x4 pose")
        self.T_target = T_world_target
        # Linear translation and constant-rate rotation about one axis: no discontinuous setpoint, as the bridge.
        p0, q0 = self._p_setpoint.copy(), self._q_setpoint.copy()
        p1, q1 = T_world_target[:3, 3].copy(), se3.matrix_to_quat(T_world_target[:3, :3])
        rotvec = np.zeros(3)
        mujoco.mju_subQuat(rotvec, q1, q0)  # q0 * exp(rotvec) = q1, rotvec in the setpoint frame
        angle = float(np.linalg.norm(rotvec))
        axis = rotvec / angle if angle > 0 else np.array([1.0, 0.0, 0.0])
        stream = []
        dt = self.cfg.timestep_s
        n_move = max(1, int(round(c.move_s / dt)))
        dq = np.zeros(4)
        for i in range(1, n_move + 1):
            s = i / n_move
            q = np.zeros(4)
            mujoco.mju_axisAngle2Quat(dq, axis, angle * s)
            mujoco.mju_mulQuat(q, q0, dq)
            self._set_setpoint_pq(p0 + (p1 - p0) * s, q)
            self._tick(stream)
        move_end, T_move_end = self.data.time, self.ee_pose()
        n_min, n_max = int(round(c.settle_min_s / dt)), int(round(c.settle_max_s / dt))
        v_tol2, w_tol2 = c.settle_speed_m_per_s**2, c.settle_angular_speed_rad_per_s**2
        settled, n = False, 0
        while n < n_max:
            self._tick(stream)
            n += 1
            # Checked once per control tick; the angular speed is frame-independent, so the local one will do.
            if n >= n_min and n % self._control_period_steps == 0 and \
                    self._ee_linvel @ self._ee_linvel < v_tol2 and self._ee_angvel_local @ self._ee_angvel_local < w_tol2:
                settled = True
                break
        return self._observe(np.array(stream).reshape(-1, 7), n * dt, settled, move_end, T_move_end)

    def _tick(self, stream: list):
        self.physics_step()
        if self.data.time and int(round(self.data.time / self.cfg.timestep_s)) % self._ft_period_steps == 0:
            stream.append([self.data.time, *self.ft_reading()])

    def warnings(self) -> int:
        return int(sum(w.number for w in self.data.warning))

    # ---------------------------------------------------------------------------------------------------------
    # Ground truth

    def blade_points(self) -> np.ndarray:
        """(n, 3) points on both faces of every blade cell, world frame."""
        xpos = self.data.geom_xpos[self.blade_geoms]
        xmat = self.data.geom_xmat[self.blade_geoms].reshape(-1, 3, 3)
        return (np.einsum("gij,pj->gpi", xmat, self._cell_points) + xpos[:, None, :]).reshape(-1, 3)

    def _tool_contacts(self):
        """(contact index, other geom, force in world) for contacts between tool and anything else."""
        out = []
        force6 = np.zeros(6)
        for i in range(self.data.ncon):
            con = self.data.contact[i]
            g1, g2 = int(con.geom[0]), int(con.geom[1])
            if (g1 in self.tool_geoms) == (g2 in self.tool_geoms):
                continue
            mujoco.mj_contactForce(self.model, self.data, i, force6)
            frame = con.frame.reshape(3, 3)  # rows: normal, tangent1, tangent2; force on geom2 from geom1 ... 
            f_world = frame.T @ force6[:3]
            # The contact force acts on geom[1] along +normal (which points from geom[0] to geom[1]).
            on_tool = f_world if g2 in self.tool_geoms else -f_world
            out.append((i, g2 if g1 in self.tool_geoms else g1, on_tool, float(con.dist)))
        return out

    def ground_truth(self) -> GroundTruth:
        contacts = self._tool_contacts()
        table = [(f, dist) for _, other, f, dist in contacts if other == self.table_geom]
        force = np.sum([f for f, _ in table], axis=0) if table else np.zeros(3)
        in_contact = bool(table) and force[2] > 1e-6
        penetration = max([-dist for _, dist in table], default=0.0)
        line = None
        if in_contact and len(self.blade_geoms):
            pts = self.blade_points()
            # Touching = within the tolerance of the contact surface. MuJoCo's contacts are soft: the blade sinks
            # up to ~0.6 mm into the table, so the surface under it is where its deepest point is, not z = 0
            # (on a rigid table the two agree, and so does the labeler's "lowest visible layer").
            surface = min(cell.TABLE_TOP_Z_M, float(pts[:, 2].min()))
            touching = pts[pts[:, 2] <= surface + self.cfg.contact_tolerance_m]
            if len(touching) >= 1:
                line = furthest_pair(touching)
        obstacles = sum(1 for _, other, _, _ in contacts if other in self.obstacle_geoms)
        return GroundTruth(in_contact, line, force, float(force[2]), max(0.0, penetration), obstacles)

    def tip_deflection_m(self) -> float:
        """How far the blade's tip-edge centre has moved from where an unbent blade would put it (tool frame)."""
        tip_local = np.array([self.spatula.cell_length_m / 2, 0.0, 0.0])  # far edge of the last spine cell
        g = self.blade_geoms[len(self.blade_geoms) - 1 - self.spatula.blade_cols // 2]
        tip_world = self.data.geom_xpos[g] + self.data.geom_xmat[g].reshape(3, 3) @ tip_local
        T_world_tool = se3.make_pose(self.data.xmat[self.tool_body].reshape(3, 3), self.data.xpos[self.tool_body])
        tip_tool = se3.transform_points(se3.inverse(T_world_tool), tip_world[None])[0]
        rest = se3.transform_points(blade_frame_in_tool(self.spatula), [[self.spatula.length_m, 0, 0]])[0]
        return float(np.linalg.norm(tip_tool - rest))

    def material_mask(self) -> np.ndarray:
        """Top view of the paste over its grid (rows along y, columns along x): thicker than the residue threshold."""
        if self.paste is None:
            raise TwinError("scene has no target material")
        return self.paste.mask(self._paste_params)

    def material_state(self) -> dict:
        """Mass (kg) of paste still on the target's original footprint, and the area of that footprint it covers."""
        if self.paste is None:
            return {"mass_kg": 0.0, "footprint_m2": 0.0}
        region = self.paste.footprint0
        covered = self.paste.mask(self._paste_params) & region
        return {"mass_kg": self.paste.mass_kg(self._paste_params, region),
                "footprint_m2": float(covered.sum() * self.paste.cell_m**2)}

    def material_removed(self) -> dict:
        """Percent of the target's mass and footprint no longer in the original region."""
        if self._material_before is None:
            raise TwinError("scene has no target material")
        now = self.material_state()
        before = self._material_before
        return {"mass_removed_pct": 100.0 * (1.0 - now["mass_kg"] / before["mass_kg"]),
                "footprint_removed_pct": 100.0 * (1.0 - now["footprint_m2"] / before["footprint_m2"])}

    # ---------------------------------------------------------------------------------------------------------
    # Sensors

    def camera_cloud(self) -> np.ndarray:
        """(N, 3) float32, camera optical frame, D435-like noise."""
        self._show_paste()
        return self.camera.cloud(self.model, self.data, self.rng, "sensor")

    def scan(self, box_world: tuple | None = None) -> np.ndarray:
        """(M, 3) float32, world frame, noise-free dense scan; box_world = (min, max) limits it to a 3-D ROI."""
        self._show_paste()
        return self.scanner.cloud(self.model, self.data, None, "world", box_world)

    def _observe(self, stream: np.ndarray, settle_s: float, settled: bool, move_end_time_s: float,
                 T_move_end: np.ndarray) -> Observation:
        return Observation(self.data.time, self.ee_pose(), self.T_target.copy(), self.ee_twist(), self.ft_reading(),
                           stream, self.ground_truth(), settle_s, settled, move_end_time_s, T_move_end)

