"""In-process MuJoCo simulation of a WIP robot: efforts in, sensors and ground truth out.

No ROS here; ``sim_node`` wraps this core.  Conventions (REP-103/105, the paper's coordinates):

* ``odom`` is the MuJoCo world (z up, floor at z = 0); ``base_link`` has its origin at the axle
  midpoint, x forward, z up at zero pitch.
* Heading ``psi``: yaw of the axle frame, from the base y axis (the axle): the heading direction
  is ``y_base x z_world`` normalised, so it is defined for any pitch.  Base pitch ``q1``: angle of
  the base z axis from vertical, towards the heading (positive = leaning forward, eq. 1's q1).
* Efforts: one entry per actuated joint, wheels first then body joints in URDF order
  (``actuated_joint_names``), each clamped to the URDF effort limit.  A wheel effort acts on the
  wheel joint (relative to the base), so its reaction acts on the base, as in eq. (2).
* ``full_state`` x: wheel odometry ``R (mean relative wheel angle + q1)`` minus its value at
  reset (exact for rolling without slip; the planar robot uses its root slide instead).
* Divergence: MuJoCo flags a NaN, an Inf or a value beyond ``mjMAXVAL`` (1e10) in qpos, qvel or
  qacc with a warning (``mjWARN_BADQPOS`` / ``BADQVEL`` / ``BADQACC``: "Nan, Inf or huge value in
  QACC ...") and by default resets the state to the model's reference pose and steps on: the
  robot would teleport to the start.  Here that auto-reset is disabled (``mjDSBL_AUTORESET``):
  :meth:`Simulator.step` puts the state back to where the call began (the last state anyone
  read), records a :class:`wip_sim_bridge.sim.faults.Divergence` and raises
  :class:`wip_sim_bridge.sim.faults.SimulationDivergedError`; every later ``step`` raises it again
  until :meth:`Simulator.reset`.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import mujoco
import numpy as np
from wip_msgs_py.state import FloatArray, FullState

from wip_sim_bridge.sim.faults import BalanceModel, Divergence, SimulationDivergedError
from wip_sim_bridge.sim.scene import (
    CONTACT_SINK,
    DEFAULT_BODY_JOINTS,
    IMU_SENSORS,
    ROBOTS,
    WHEEL_JOINTS,
    actuated_joint_names,
    balanced_pitch,
    build_model,
    heading_and_pitch,
    set_body_joints,
    set_root_pose,
    urdf_text,
)

# Sensors are evaluated only when read (read_sensors/full_state run mj_forward at the current
# state); stepping without them saves the sensor and post-constraint passes of every step.
_SENSOR_BIT = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
# MuJoCo's reset-on-bad-numbers (module docstring) is replaced by a stop and a report.
_AUTORESET_BIT = int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
_BAD_NUMBER_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)
# what ``step`` saves and restores: time, qpos, qvel, act, warm start, ctrl and applied forces
_STEP_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


@dataclass(frozen=True)
class SimOptions:
    """What to simulate.

    Attributes:
        robot: "krang" (3-D, free root) or "krang_planar" (sagittal root).
        physics_dt: MuJoCo time step [s].
        tray, cup: scenario objects (see ``scene.build_model``).
        initial_body_joints: body joint positions [rad] by URDF name, overriding
            ``scene.DEFAULT_BODY_JOINTS[robot]`` entry by entry.
        initial_base_pitch: base pitch q1 [rad]; default: the pitch putting the whole-body COM
            above the axle (theta = 0 of eq. 5).
    """

    robot: str = "krang"
    physics_dt: float = 0.001
    tray: bool = False
    cup: bool = False
    initial_body_joints: dict[str, float] | None = None
    initial_base_pitch: float | None = None


@dataclass(frozen=True)
class SensorReadings:
    """One snapshot of the simulated sensors and of the ground truth (see module docstring).

    The arrays are the caller's: disjoint views of one buffer that no later call touches.
    """

    time_s: float
    joint_names: tuple[str, ...]  # the actuated joints (``Simulator.actuated_joint_names``)
    joint_positions: FloatArray  # [rad]
    joint_velocities: FloatArray  # [rad/s]
    joint_efforts: FloatArray  # applied after clamping [N m]
    imu_orientation_wxyz: FloatArray  # base_link in odom
    imu_angular_velocity: FloatArray  # base_link frame [rad/s]
    imu_linear_acceleration: FloatArray  # base_link frame, specific force incl. gravity [m/s^2]
    odom_position: FloatArray  # base_link origin in odom [m]
    odom_orientation_wxyz: FloatArray
    odom_linear_velocity: FloatArray  # base_link frame [m/s]
    odom_angular_velocity: FloatArray  # base_link frame [rad/s]


class Simulator:
    """MuJoCo simulation of ``options.robot`` with effort control, pushes and sensors."""

    def __init__(self, options: SimOptions) -> None:
        """Build the scene and reset to the initial state."""
        if options.robot not in ROBOTS:
            raise ValueError(f"unknown robot {options.robot!r}; expected one of {ROBOTS}")
        if not options.physics_dt > 0.0:
            raise ValueError(f"physics_dt must be > 0, got {options.physics_dt}")
        self.options = options
        self.urdf_text: str = urdf_text(options.robot)
        self.model = build_model(
            options.robot, tray=options.tray, cup=options.cup, physics_dt=options.physics_dt
        )
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.actuated_joint_names: tuple[str, ...] = actuated_joint_names(options.robot)
        self._planar = options.robot == "krang_planar"
        joint_ids = [m.joint(n).id for n in self.actuated_joint_names]
        self._qpos_adr = np.array([m.jnt_qposadr[j] for j in joint_ids])
        self._dof_adr = np.array([m.jnt_dofadr[j] for j in joint_ids])
        self.n_wheels: int = len(WHEEL_JOINTS[options.robot])
        """The first ``n_wheels`` actuated joints are the wheels."""
        actuator_ids = [m.actuator(n).id for n in self.actuated_joint_names]
        if actuator_ids != list(range(len(actuator_ids))):
            raise RuntimeError("scene actuators are not in actuated-joint order")
        self.effort_limits: FloatArray = m.actuator_ctrlrange[:, 1].copy()
        self._negative_limits = -self.effort_limits
        self._base = m.body("base_link").id
        wheel_body = m.jnt_bodyid[joint_ids[0]]
        self.wheel_radius = float(
            next(
                m.geom_size[g, 0]
                for g in range(m.ngeom)
                if m.geom_bodyid[g] == wheel_body and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
            )
        )
        imu_adr = [int(m.sensor(name).adr[0]) for name in IMU_SENSORS]
        imu_dims = [int(m.sensor(name).dim[0]) for name in IMU_SENSORS]
        imu_bounds = np.cumsum([imu_adr[0], *imu_dims]).tolist()
        if imu_adr != imu_bounds[:-1]:
            raise RuntimeError("scene IMU sensors are not contiguous in IMU_SENSORS order")
        # views into self.data read every control period (MjData keeps its arrays for its life)
        d = self.data
        self._qpos, self._qvel, self._ctrl = d.qpos, d.qvel, d.ctrl
        self._imu_values = d.sensordata[imu_bounds[0] : imu_bounds[-1]]
        self._base_position, self._base_quat = d.xpos[self._base], d.xquat[self._base]
        self._base_rotation = d.xmat[self._base].reshape(3, 3)
        # read_sensors' buffer: positions, velocities, efforts (one per actuated joint), IMU
        # (quaternion, gyro, accelerometer), base position, orientation, linear, angular velocity
        sizes = [len(joint_ids)] * 3 + imu_dims + [3, 4, 3, 3]
        bounds = np.cumsum([0, *sizes]).tolist()
        self._reading_slices = tuple(slice(a, b) for a, b in pairwise(bounds))
        if self._planar:
            self._root_qpos = [m.jnt_qposadr[m.joint(n).id] for n in ("root_x", "root_pitch")]
            self._root_dof = [m.jnt_dofadr[m.joint(n).id] for n in ("root_x", "root_pitch")]
        # base kinematics at the last mj_forward (``_forward`` clears them)
        self._heading_pitch: tuple[float, float, FloatArray] | None = None
        self._base_velocity: tuple[FloatArray, FloatArray] | None = None
        self._wheel_lateral_offsets = np.array(
            [m.body_pos[m.jnt_bodyid[j], 1] for j in joint_ids[: self.n_wheels]]
        )
        self._initial_qpos = self._initial_configuration()
        m.opt.disableflags |= _SENSOR_BIT | _AUTORESET_BIT
        self._step_state = np.empty(mujoco.mj_stateSize(m, _STEP_STATE))
        # live views of MuJoCo's bad-number warning counters, and their values after the last
        # step (they only change when the physics diverges, or on reset)
        self._warning_stats = [self.data.warning[w] for w in _BAD_NUMBER_WARNINGS]
        self._bad_counts = self._bad_number_counts()
        self.divergence: Divergence | None = None
        """Set when a ``step`` diverged; ``step`` then raises until ``reset``."""
        self.reset()

    # ----------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Back to the initial state: time 0, zero efforts, no pushes, counters 0, no
        divergence."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.divergence = None
        self._bad_counts = self._bad_number_counts()
        d.qpos[:] = self._initial_qpos
        self._fresh = False
        self._forward()
        self._applied = np.zeros(len(self.actuated_joint_names))
        self._pushes: list[tuple[int, FloatArray, int]] = []
        self.clamp_count = 0
        self._x_reference = 0.0
        self._x_reference = self._wheel_odometry_x()

    def _initial_configuration(self) -> FloatArray:
        """``qpos`` of the initial state: options' (or default) body joints, balanced pitch."""
        m, d = self.model, mujoco.MjData(self.model)
        joints = dict(DEFAULT_BODY_JOINTS[self.options.robot])
        joints.update(self.options.initial_body_joints or {})
        unknown = set(joints) - set(self.actuated_joint_names[self.n_wheels :])
        if unknown:
            raise ValueError(f"initial_body_joints: unknown body joints {sorted(unknown)}")
        set_body_joints(m, d, joints)
        pitch = self.options.initial_base_pitch
        if pitch is None:
            pitch = balanced_pitch(m, d)
        set_root_pose(m, d, 0.0, 0.0, 0.0, pitch)
        if self.options.cup:
            self._place_cup_on_tray(d)
        return d.qpos.copy()

    def _place_cup_on_tray(self, d: mujoco.MjData) -> None:
        m = self.model
        mujoco.mj_kinematics(m, d)
        site = m.site("tray_top").id
        rot = d.site_xmat[site].reshape(3, 3)
        half_height = float(m.geom_size[m.geom("cup").id, 1])
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, rot.flatten())
        adr = m.jnt_qposadr[m.joint("cup_root").id]
        d.qpos[adr : adr + 3] = d.site_xpos[site] + rot[:, 2] * (half_height - CONTACT_SINK)
        d.qpos[adr + 3 : adr + 7] = quat

    @property
    def time_s(self) -> float:
        """Simulation time [s]."""
        return float(self.data.time)

    # ----------------------------------------------------------------------------- inputs
    def apply_effort(self, effort: np.ndarray) -> int:
        """Clamp ``effort`` [N m] to the limits and hold it until the next call.

        Returns the number of entries clamped by this call (also added to ``clamp_count``).
        Raises ValueError on a wrong length or a non-finite entry (nothing is applied then).
        """
        effort = np.asarray(effort, dtype=float)
        if effort.shape != self.effort_limits.shape:
            raise ValueError(
                f"effort must have {self.effort_limits.shape[0]} entries "
                f"({', '.join(self.actuated_joint_names)}), got shape {effort.shape}"
            )
        if not np.isfinite(effort).all():
            raise ValueError("effort has non-finite entries")
        clamped = np.minimum(np.maximum(effort, self._negative_limits), self.effort_limits)
        count = int(np.count_nonzero(clamped != effort))
        self._ctrl[:] = clamped
        self._applied = clamped
        self.clamp_count += count
        self._fresh = False
        return count

    def apply_external_force(
        self, body: str, force_in_world: np.ndarray, duration_s: float
    ) -> None:
        """Push ``body`` at its COM with ``force_in_world`` [N] for ``duration_s`` [s].

        The push lasts ``round(duration_s / physics_dt)`` physics steps from now; pushes on the
        same body add up.
        """
        force = np.asarray(force_in_world, dtype=float)
        if force.shape != (3,) or not np.all(np.isfinite(force)):
            raise ValueError(f"force_in_world must be 3 finite values, got {force_in_world!r}")
        if not duration_s >= 0.0:
            raise ValueError(f"duration_s must be >= 0, got {duration_s}")
        body_id = self.model.body(body).id
        steps = round(duration_s / self.options.physics_dt)
        self._pushes.append((body_id, force, self._step_count() + steps))

    def _step_count(self) -> int:
        return round(self.data.time / self.options.physics_dt)

    # ----------------------------------------------------------------------------- stepping
    def step(self, n_steps: int = 1) -> None:
        """Advance ``n_steps`` physics steps with the held efforts and active pushes.

        Raises SimulationDivergedError (state back to where the call began, ``divergence`` set)
        when MuJoCo flags a bad qpos, qvel or qacc, and on every call after one.
        """
        if self.divergence is not None:
            raise SimulationDivergedError(self.divergence)
        remaining = int(n_steps)
        if remaining <= 0:
            return
        m, d = self.model, self.data
        bad_before = self._bad_counts
        mujoco.mj_getState(m, d, self._step_state, _STEP_STATE)
        pushes_before = list(self._pushes)
        self._fresh = False
        self._integrate(remaining)
        bad_after = self._bad_number_counts()
        if bad_after != bad_before:
            self._bad_counts = bad_after
            raised = [
                w
                for w, b, a in zip(_BAD_NUMBER_WARNINGS, bad_before, bad_after, strict=True)
                if a != b
            ]
            self.divergence = self._locate_divergence(remaining, pushes_before, raised)
            raise SimulationDivergedError(self.divergence)

    def _bad_number_counts(self) -> list[int]:
        return [stat.number for stat in self._warning_stats]

    def _restore(self, pushes: list[tuple[int, FloatArray, int]]) -> None:
        """Back to the state saved where ``step`` began."""
        mujoco.mj_setState(self.model, self.data, self._step_state, _STEP_STATE)
        self._pushes = list(pushes)
        self._fresh = False

    def _locate_divergence(
        self,
        n_steps: int,
        pushes: list[tuple[int, FloatArray, int]],
        raised: list[mujoco.mjtWarning],
    ) -> Divergence:
        """Replay the diverged call one physics step at a time (MuJoCo is deterministic) to
        find the first step it flagged and that step's first warning (MuJoCo checks qpos, qvel,
        then qacc); end at the state where the call began.  ``raised``: the warnings of the
        call, reported at its start time should the replay flag none."""
        m = self.model
        self._restore(pushes)
        kept_time_s = time_s = float(self.data.time)
        flagged = raised
        for _ in range(n_steps):
            before, step_time_s = self._bad_number_counts(), float(self.data.time)
            self._integrate(1)
            after = self._bad_number_counts()
            replayed = [
                w for w, b, a in zip(_BAD_NUMBER_WARNINGS, before, after, strict=True) if a != b
            ]
            if replayed:
                flagged, time_s = replayed, step_time_s
                break
        self._restore(pushes)
        self._forward()
        warning = flagged[0]
        info = int(self.data.warning[warning].lastinfo)
        if warning == mujoco.mjtWarning.mjWARN_BADQPOS:
            # lastinfo is a qpos index: the joint whose qpos block holds it
            joint_id = max(j for j in range(m.njnt) if m.jnt_qposadr[j] <= info)
            dof = -1
        else:
            joint_id, dof = int(m.dof_jntid[info]), info
        return Divergence(
            time_s=time_s,
            kept_time_s=kept_time_s,
            warning=warning.name,
            dof=dof,
            joint=m.joint(joint_id).name,
            text=mujoco.mju_warningText(warning, info),
        )

    def _integrate(self, n_steps: int) -> None:
        """``n_steps`` physics steps (> 0) with the held efforts and active pushes."""
        m, d = self.model, self.data
        remaining = n_steps
        if not self._pushes:  # fast path
            mujoco.mj_step(m, d, nstep=remaining)
            return
        while remaining > 0:
            now = self._step_count()
            self._pushes = [p for p in self._pushes if p[2] > now]
            d.xfrc_applied[:] = 0.0
            chunk = remaining
            for body_id, force, end in self._pushes:
                d.xfrc_applied[body_id, :3] += force
                chunk = min(chunk, end - now)
            mujoco.mj_step(m, d, nstep=chunk)
            remaining -= chunk
        now = self._step_count()
        self._pushes = [p for p in self._pushes if p[2] > now]
        if not self._pushes:  # the fast path then runs with no force held
            d.xfrc_applied[:] = 0.0

    def set_full_state(self, state: FullState) -> None:
        """Put the robot in ``state`` (paper coordinates), wheels on the floor rolling without slip.

        Wheel angles are set so that the wheel odometry reads ``state.x``; objects (cup) keep
        their pose.  Time and counters are unchanged.
        """
        n_wheels = self.n_wheels
        if state.planar != self._planar or state.q.shape[0] != len(self._qpos_adr) - n_wheels + 1:
            raise ValueError("set_full_state: state does not match the simulated robot")
        m, d = self.model, self.data
        R = self.wheel_radius
        q1, q1_dot = float(state.q[0]), float(state.q_dot[0])
        set_root_pose(m, d, state.x0, state.y0, state.psi, q1)
        wheel_y = self._wheel_lateral_offsets
        d.qpos[self._qpos_adr[:n_wheels]] = (state.x - wheel_y * state.psi) / R - q1
        d.qvel[self._dof_adr[:n_wheels]] = (state.x_dot - wheel_y * state.psi_dot) / R - q1_dot
        d.qpos[self._qpos_adr[n_wheels:]] = state.q[1:]
        d.qvel[self._dof_adr[n_wheels:]] = state.q_dot[1:]
        if self._planar:
            d.qvel[self._root_dof] = [state.x_dot, q1_dot]
            d.qvel[m.jnt_dofadr[m.joint("root_z").id]] = 0.0
        else:
            heading = np.array([np.cos(state.psi), np.sin(state.psi), 0.0])
            lateral = np.array([-heading[1], heading[0], 0.0])
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, d.qpos[3:7])
            d.qvel[0:3] = state.x_dot * heading
            omega_world = state.psi_dot * np.array([0.0, 0.0, 1.0]) + q1_dot * lateral
            d.qvel[3:6] = rot.reshape(3, 3).T @ omega_world
        self._x_reference = 0.0
        self._fresh = False
        self._forward()
        self._x_reference = self._wheel_odometry_x() - state.x

    def nu_dot(self) -> FloatArray:
        """Ground-truth ``nu_dot`` (paper coordinates) at the current state and held efforts."""
        self._forward()
        d = self.data
        body = d.qacc[self._dof_adr[self.n_wheels :]]
        if self._planar:
            return np.concatenate((d.qacc[self._root_dof], body))
        heading = self._heading_and_pitch()[2]
        lateral = np.array([-heading[1], heading[0], 0.0])
        rot = d.xmat[self._base].reshape(3, 3)
        omega = rot @ d.qvel[3:6]
        omega_dot = rot @ d.qacc[3:6]
        x_ddot = d.qacc[0:3] @ heading + omega[2] * (d.qvel[0:3] @ lateral)
        return np.concatenate(([x_ddot, omega_dot[2], omega_dot @ lateral], body))

    # ----------------------------------------------------------------------------- outputs
    def _forward(self) -> None:
        """``mj_forward`` at the current state, sensors included (``step`` runs without them).

        Runs only when the state changed since the last call; it clears the cached base
        kinematics of :meth:`_heading_and_pitch` and :meth:`_base_velocity_local`.
        """
        if not self._fresh:
            options = self.model.opt
            options.disableflags &= ~_SENSOR_BIT
            mujoco.mj_forward(self.model, self.data)
            options.disableflags |= _SENSOR_BIT
            self._fresh = True
            self._heading_pitch = None
            self._base_velocity = None

    def _heading_and_pitch(self) -> tuple[float, float, FloatArray]:
        """``scene.heading_and_pitch`` of the base at the current state: heading psi [rad], base
        pitch q1 [rad], unit heading vector (world); computed once per state (read-only)."""
        self._forward()
        if self._heading_pitch is None:
            self._heading_pitch = heading_and_pitch(self._base_rotation)
        return self._heading_pitch

    def base_pitch(self) -> float:
        """Base pitch q1 [rad]: base z axis from vertical, positive towards the heading."""
        return self._heading_and_pitch()[1]

    def fallen(self, pitch_limit_rad: float) -> bool:
        """True when the base pitch or roll exceeds ``pitch_limit_rad`` in magnitude."""
        pitch = self._heading_and_pitch()[1]
        # roll: asin of the base rotation's (z, y) entry, clipped to [-1, 1]
        roll = float(np.arcsin(min(max(float(self._base_rotation[2, 1]), -1.0), 1.0)))
        return abs(pitch) > pitch_limit_rad or abs(roll) > pitch_limit_rad

    def _base_velocity_local(self) -> tuple[FloatArray, FloatArray]:
        """Base linear [m/s] and angular [rad/s] velocity in the base frame at the current state;
        computed once per state (read-only)."""
        self._forward()
        if self._base_velocity is None:
            velocity6 = np.empty(6)  # (angular, linear)
            mujoco.mj_objectVelocity(
                self.model, self.data, mujoco.mjtObj.mjOBJ_XBODY, self._base, velocity6, 1
            )
            self._base_velocity = (velocity6[3:], velocity6[:3])
        return self._base_velocity

    def read_sensors(self) -> SensorReadings:
        """Sensors and ground truth at the current time (consistent with the current state)."""
        self._forward()
        linear, angular = self._base_velocity_local()
        values = np.concatenate(  # one copy of everything read
            (
                self._qpos[self._qpos_adr],
                self._qvel[self._dof_adr],
                self._applied,
                self._imu_values,
                self._base_position,
                self._base_quat,
                linear,
                angular,
            )
        )
        return SensorReadings(
            float(self.data.time),
            self.actuated_joint_names,
            *[values[s] for s in self._reading_slices],
        )

    def bias_torques(self) -> FloatArray:
        """C(q, nu) nu + g(q) at the actuated joints (MuJoCo's ``qfrc_bias``) [N m]: the efforts
        that hold each body joint against gravity and the velocity terms."""
        self._forward()
        return self.data.qfrc_bias[self._dof_adr].copy()

    def balance_model(self) -> BalanceModel:
        """The two-body WIP of the robot with its body joints locked at the current pose
        (:class:`wip_sim_bridge.sim.faults.BalanceModel`), from the description the simulation
        runs: what the robot-side fallback controller balances."""
        self._forward()
        m, d = self.model, self.data
        heading = self._heading_and_pitch()[2]
        lateral = np.array([-heading[1], heading[0], 0.0])
        up = np.array([0.0, 0.0, 1.0])
        axle = d.xpos[self._base]
        wheel_joints = [m.joint(n).id for n in self.actuated_joint_names[: self.n_wheels]]
        wheel_bodies = [int(m.jnt_bodyid[j]) for j in wheel_joints]
        root = m.body_rootid[self._base]
        robot = [b for b in range(1, m.nbody) if m.body_rootid[b] == root]
        body = [b for b in robot if b not in wheel_bodies]

        def inertia_about(bodies: list[int], axis: FloatArray) -> float:
            """Inertia of ``bodies`` about ``axis`` through the axle midpoint [kg m^2]."""
            total = 0.0
            for b in bodies:
                rot = d.ximat[b].reshape(3, 3)
                r = d.xipos[b] - axle
                own = float(((rot.T @ axis) ** 2) @ m.body_inertia[b])
                total += own + float(m.body_mass[b]) * float(r @ r - (r @ axis) ** 2)
            return total

        masses = m.body_mass[body]
        com = masses @ (d.xipos[body] - axle) / masses.sum()
        theta = float(np.arctan2(com @ heading, com @ up))
        wheel_axial = sum(
            float(((d.ximat[b].reshape(3, 3).T @ d.xaxis[j]) ** 2) @ m.body_inertia[b])
            for j, b in zip(wheel_joints, wheel_bodies, strict=True)
        )
        track = (
            float(np.linalg.norm(d.xpos[wheel_bodies[0]] - d.xpos[wheel_bodies[1]]))
            if len(wheel_bodies) == 2
            else 0.0
        )
        mass_matrix = np.empty((m.nv, m.nv))
        mujoco.mj_fullM(m, d, mass_matrix)
        body_dofs = self._dof_adr[self.n_wheels :]
        return BalanceModel(
            body_mass_kg=float(masses.sum()),
            com_distance_m=float(np.hypot(com @ heading, com @ up)),
            com_offset_rad=theta - self._heading_and_pitch()[1],
            pitch_inertia_kgm2=inertia_about(body, lateral),
            yaw_inertia_kgm2=inertia_about(robot, up),
            wheel_mass_kg=float(m.body_mass[wheel_bodies].sum()),
            wheel_inertia_kgm2=wheel_axial,
            wheel_radius_m=self.wheel_radius,
            axle_track_m=track,
            joint_inertia_kgm2=1.0 / np.linalg.inv(mass_matrix)[body_dofs, body_dofs],
            gravity_mps2=float(-m.opt.gravity[2]),
        )

    def _wheel_odometry_x(self) -> float:
        """Wheel odometry x [m] (module docstring); mean wheel angle [rad] as np.mean: sum / n."""
        wheels = self.data.qpos[self._qpos_adr[: self.n_wheels]]
        mean_wheel = float(np.add.reduce(wheels)) / self.n_wheels
        return self.wheel_radius * (mean_wheel + self._heading_and_pitch()[1]) - self._x_reference

    def full_state(self) -> FullState:
        """Ground-truth state in the paper's coordinates (see module docstring)."""
        self._forward()
        d = self.data
        body = self.n_wheels
        q_body = d.qpos[self._qpos_adr[body:]]
        qd_body = d.qvel[self._dof_adr[body:]]
        if self._planar:
            x0, pitch = (float(d.qpos[a]) for a in self._root_qpos)
            x_dot, pitch_rate = (float(d.qvel[a]) for a in self._root_dof)
            return FullState(
                x=x0,
                psi=0.0,
                x0=x0,
                y0=0.0,
                q=np.concatenate(([pitch], q_body)),
                nu=np.concatenate(([x_dot, pitch_rate], qd_body)),
                planar=True,
            )
        psi, pitch, heading = self._heading_and_pitch()
        rot = d.xmat[self._base].reshape(3, 3)
        linear, angular = self._base_velocity_local()
        v_world, w_world = rot @ linear, rot @ angular
        lateral = np.array([-heading[1], heading[0], 0.0])
        position = d.xpos[self._base]
        return FullState(
            x=self._wheel_odometry_x(),
            psi=psi,
            x0=float(position[0]),
            y0=float(position[1]),
            q=np.concatenate(([pitch], q_body)),
            nu=np.concatenate(([v_world @ heading, w_world[2], w_world @ lateral], qd_body)),
        )
