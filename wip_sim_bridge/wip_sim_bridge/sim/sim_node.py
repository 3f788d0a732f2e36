"""ROS 2 node around the MuJoCo simulator: sensors out, effort commands in, sim time as the clock.

Publishes ``/clock``, ``/joint_states``, ``/imu/data`` (``base_link``), ``/odom`` (``odom`` ->
``base_link``), latched ``/robot_description`` and ``/diagnostics``; subscribes
``/wbc/effort_command`` (JointState: names + effort, stamped with the state it answers).

Stepping modes (parameter ``mode``):

- ``lockstep``: the state at sim time ``t`` is published, then nothing moves until the effort
  command stamped ``t`` arrives; it is applied and the physics steps one control period
  (``control_period / physics_dt`` substeps), then the state at ``t + control_period`` is
  published.  Until the first command arrives the initial state is re-published every
  ``republish_period`` wall seconds, so nodes may start in any order.
  A silent low level stops the sim: nothing moves, so the robot cannot fall; after
  ``command_timeout`` wall seconds of waiting the stepping status turns WARN and the state
  waiting for its answer is re-published every ``republish_period`` (same stamp, same values):
  a state or an answer lost on the way (a reader's keep-last queue overrun by a second
  publisher) is sent again instead of stalling the loop for good.
- ``realtime``: like lockstep, the initial state is re-published until the first command
  arrives; from then on a wall-clock timer steps one control period every ``control_period``
  seconds and applies the newest valid command.  Watchdog (:mod:`wip_sim_bridge.sim.faults`): when
  the newest command is older than ``command_timeout`` (sim seconds between its stamp and the
  current state), the last command is held (WARN) for at most ``command_hold`` more sim
  seconds; after that the robot-side fallback takes over and the watchdog reports ERROR, until
  a fresh command arrives (OK again).  ``command_fallback: balance`` (default): the body joints
  are held where they are and the robot balances on its wheels at the physics rate
  (:class:`wip_sim_bridge.sim.faults.FallbackController`), standing indefinitely;
  ``command_fallback: zero``: zero effort (it falls within about half a second).

A diverged physics step (MuJoCo's "Nan, Inf or huge value in QACC", or in qpos / qvel) stops
stepping: the sim logs one ERROR, the stepping status turns ERROR with the cause and the sim
time (re-published every ``republish_period``), and nothing is published any more: ``/odom``
and the states end at the last good state instead of MuJoCo's reset to its reference pose.

``/joint_states`` and ``/imu/data`` go out with every state, published serialized (and
``/wbc/effort_command`` taken serialized) through :mod:`wip_msgs_py.cdr`, with the same
validation as the message conversions; so does ``/odom`` (building a nav_msgs/Odometry object
and converting it took more CPU than the physics of a 100 Hz control period).  ``/clock`` and
the ground-truth ``/odom`` go out with the first state at or after each multiple of
``clock_period`` / ``odom_period`` (0: every state; the initial state always, re-published with
it; :class:`wip_msgs_py.sync.PeriodGate`): at 1 kHz control each extra message per step costs
every subscriber a dispatch, and nothing in the stack needs the clock or the ground truth at the
control rate (outputs are stamped with the state they answer).

After ``end_time`` (both modes) the sim stops stepping, holds the final state and re-publishes
it (``/joint_states``, ``/imu/data``, ``/odom``, ``/clock`` at ``end_time``) and its diagnostics
("finished (end_time reached)") every ``republish_period`` wall seconds until it is stopped, so a
reader that comes late (``ros2 topic echo --once odom``) gets the final state.

Both modes report the achieved real-time factor (sim seconds per wall second, over the last
``rtf_window`` wall seconds and since the first command) on ``/diagnostics``; in realtime mode
the stepping status turns WARN when it falls below ``min_real_time_factor``.

Bad commands (NaN/Inf, unknown or missing joints, mismatched lengths) are rejected with one log
line per burst of each cause, counted per cause on ``/diagnostics`` and never applied; so are
stamps the stamp rules reject (:mod:`wip_msgs_py.stamps`): a wall-clock stamp, a stamp going
backwards, and a stamp after the newest published state (the sim is the clock: a command can
only answer a state it published, so its future tolerance is 0).  The effort input status is
WARN while commands are being rejected and while ``/wbc/effort_command`` has more than one
publisher.  Efforts beyond the description's
limits are clamped by the simulator and reported.  Every output carries the sim time in integer
nanoseconds (``step_count * control_period``), so lockstep runs are reproducible bit for bit.

The stepping itself is :class:`wip_sim_bridge.sim.stepping.SimStepper` (ROS-free); this module
declares the parameters, validates and admits the commands, runs the timers and publishes what
the stepper decides.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from std_msgs.msg import String
from wip_msgs_py.cdr import ImuEncoder, JointStateEncoder, OdometryEncoder, decode_joint_state
from wip_msgs_py.diagnostics import DiagLevel, input_status, make_array, make_status
from wip_msgs_py.node_cli import node_arg_parser, parameter_value, parameters_epilog, user_args
from wip_msgs_py.qos import stream_overriding_options, topic_specs
from wip_msgs_py.realtime import (
    DEFAULT_REALTIME_PRIORITY,
    REALTIME_PRIORITY_DESCRIPTION,
    REALTIME_PRIORITY_PARAMETER,
)
from wip_msgs_py.rejections import InputGuard
from wip_msgs_py.simtime import NS_PER_S, ns_to_seconds, seconds_to_ns
from wip_msgs_py.stamps import StampRules
from wip_msgs_py.sync import PeriodGate
from wip_msgs_py.sync_ros import apply_realtime_priority, run_node
from wip_msgs_py.validation import InvalidInputError, validate_command
from wip_msgs_py.values import OdometryState

from wip_msgs_py import conversions as cv
from wip_msgs_py import names
from wip_sim_bridge.sim.faults import CommandWatchdog, Divergence, WatchdogState
from wip_sim_bridge.sim.stepping import (
    Actions,
    Log,
    PublishDiagnostics,
    PublishDiagnosticsIfDue,
    PublishState,
    SimStepper,
    SteppingReport,
    SteppingSettings,
    parse_pushes,
)

if TYPE_CHECKING:
    from wip_sim_bridge.sim.simulator import Simulator

START_SETTLE_NS = 300_000_000
"""wait_for_nodes: wall time the subscriptions must stay matched before the first state."""

# name -> (default, description); the same defaults as config/sim.yaml.
PARAMETERS: dict[str, tuple[object, str]] = {
    "robot": ("krang", "robot: krang or krang_planar (config/robots/<robot>.urdf)"),
    "mode": ("lockstep", "stepping mode: lockstep or realtime"),
    "physics_dt": (0.001, "MuJoCo time step [s]"),
    "control_period": (0.01, "sim time advanced per effort command [s]; multiple of physics_dt"),
    "fall_pitch_limit": (1.0, "|base pitch| beyond which the robot counts as fallen [rad]"),
    "command_timeout": (
        0.05,
        "realtime: command age (sim s, state time - command stamp) beyond which the last command "
        "is only held; lockstep: wall seconds waiting for a command before the stepping status "
        "turns WARN",
    ),
    "command_hold": (
        0.1,
        "realtime: sim seconds a stale command is held (WARN) before the fallback and ERROR",
    ),
    "command_fallback": (
        "balance",
        "realtime: what the robot does once the command is older than command_timeout + "
        "command_hold: balance (body joints held, balancing on the wheels) or zero (zero "
        "effort: it falls)",
    ),
    "rtf_window": (1.0, "wall seconds over which the reported real-time factor is measured"),
    "min_real_time_factor": (
        0.9,
        "realtime: achieved real-time factor below which the stepping status turns WARN",
    ),
    "republish_period": (
        0.5,
        "wall period re-publishing the initial state (until the first command), the final "
        "state (after end_time) and, in lockstep, a state whose answer is command_timeout late "
        "[s]",
    ),
    "diagnostics_period": (0.1, "sim-time period of /diagnostics [s]"),
    "clock_period": (
        0.01,
        "/clock goes out with the first state at or after each multiple of this sim time [s]; "
        "0 = every state",
    ),
    "odom_period": (
        0.01,
        "/odom goes out with the first state at or after each multiple of this sim time [s]; "
        "0 = every state",
    ),
    "log_quiet_period": (1.0, "wall seconds without events that end a burst of log lines [s]"),
    "tray": (False, "add the tray to the left hand"),
    "cup": (False, "add a cup on the tray"),
    "initial_base_pitch": (math.nan, "initial base pitch [rad]; NaN = the simulator's default"),
    "push_body": ("base_link", "body that the scheduled pushes act on (at its COM)"),
    "push_start_times": (
        Parameter.Type.DOUBLE_ARRAY,
        "sim times of scheduled pushes [s]; each starts at the first control step at or after it",
    ),
    "push_forces": (
        Parameter.Type.DOUBLE_ARRAY,
        "push forces in odom (world), 3 values (x, y, z) per push [N]",
    ),
    "push_durations": (Parameter.Type.DOUBLE_ARRAY, "push durations, one per push [s]"),
    "end_time": (
        0.0,
        "sim time [s] after which the sim stops stepping and re-publishes the final state "
        "(/clock stays there) every republish_period; 0 = never",
    ),
    "wait_for_nodes": (
        Parameter.Type.STRING_ARRAY,
        "node names (e.g. the bag recorder) that must subscribe each of /joint_states, "
        "/imu/data and /odom before the initial state is published (unset: publish at once)",
    ),
    "initial_joint_names": (
        Parameter.Type.STRING_ARRAY,
        "body joints given initial positions (unset: the simulator's default pose)",
    ),
    "initial_joint_positions": (
        Parameter.Type.DOUBLE_ARRAY,
        "initial positions of initial_joint_names, same order [rad or m]",
    ),
    REALTIME_PRIORITY_PARAMETER: (DEFAULT_REALTIME_PRIORITY, REALTIME_PRIORITY_DESCRIPTION),
}


def _throttle_period_ns(pname: str, period_s: float) -> int:
    """A throttle parameter in integer ns (0 = every state); rejects negative values."""
    if not period_s >= 0.0:
        raise ValueError(f"{pname} must be >= 0, got {period_s}")
    return seconds_to_ns(period_s)


def _wall_ns() -> int:
    return time.monotonic_ns()


def _wall_s() -> float:
    return time.monotonic_ns() / NS_PER_S


class SimNode(Node):
    """The simulation node; see the module docstring."""

    def __init__(
        self,
        simulator: Simulator | None = None,
        topic_qos: Mapping[str, QoSProfile] | None = None,
        node_name: str = names.SIM_NODE,
        **node_kwargs: object,
    ) -> None:
        """Declare parameters, build (or adopt) the simulator, create endpoints, publish t=0.

        Args:
            simulator: an already built simulator (tests); by default one is built from the
                parameters.
            topic_qos: ``{topic: QoSProfile}`` overriding :func:`wip_msgs_py.qos.topic_specs`.
            node_name: ROS node name.
            node_kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
        """
        super().__init__(node_name, **node_kwargs)
        for pname, (default, description) in PARAMETERS.items():
            self.declare_parameter(pname, default, ParameterDescriptor(description=description))
        p = {pname: parameter_value(self, pname) for pname in PARAMETERS}
        apply_realtime_priority(self, p[REALTIME_PRIORITY_PARAMETER])
        settings = SteppingSettings(
            mode=p["mode"],
            control_period_s=float(p["control_period"]),
            physics_dt_s=float(p["physics_dt"]),
            fall_pitch_limit_rad=float(p["fall_pitch_limit"]),
            command_timeout_s=float(p["command_timeout"]),
            command_hold_s=float(p["command_hold"]),
            command_fallback=p["command_fallback"],
            rtf_window_s=float(p["rtf_window"]),
            min_real_time_factor=float(p["min_real_time_factor"]),
            end_time_s=float(p["end_time"]),
            push_body=str(p["push_body"]),
            pushes=parse_pushes(
                p["push_start_times"] or [], p["push_forces"] or [], p["push_durations"] or []
            ),
        )
        self._diag_period_ns = max(1, seconds_to_ns(p["diagnostics_period"]))
        self._clock_gate = PeriodGate(_throttle_period_ns("clock_period", p["clock_period"]))
        self._odom_gate = PeriodGate(_throttle_period_ns("odom_period", p["odom_period"]))

        if simulator is None:
            from wip_sim_bridge.sim.simulator import SimOptions, Simulator  # MuJoCo: import late

            joint_names = list(p["initial_joint_names"] or [])
            joint_pos = list(p["initial_joint_positions"] or [])
            if len(joint_pos) != len(joint_names):
                raise ValueError("initial_joint_names and initial_joint_positions differ in length")
            pitch = float(p["initial_base_pitch"])
            simulator = Simulator(
                SimOptions(
                    robot=p["robot"],
                    physics_dt=float(p["physics_dt"]),
                    tray=bool(p["tray"]),
                    cup=bool(p["cup"]),
                    initial_body_joints=dict(zip(joint_names, joint_pos, strict=True)) or None,
                    initial_base_pitch=None if math.isnan(pitch) else pitch,
                )
            )
        self._sim = simulator
        self.stepper = SimStepper(simulator, settings, _wall_ns(), p["log_quiet_period"], _wall_s)
        """The stepping (ROS-free): what each command and timer tick does."""
        self._actuated = self.stepper.actuated

        qos = {t: s.qos for t, s in topic_specs().items()}
        qos.update(topic_qos or {})
        self._pub_clock = self.create_publisher(_msg(names.CLOCK), names.CLOCK, qos[names.CLOCK])
        self._pub_joints = self.create_publisher(
            _msg(names.JOINT_STATES), names.JOINT_STATES, qos[names.JOINT_STATES]
        )
        self._pub_imu = self.create_publisher(_msg(names.IMU), names.IMU, qos[names.IMU])
        # the control-rate topics travel serialized (wip_msgs_py.cdr): no message objects; the
        # joint names are the readings' (the actuated joints) in every state
        self._imu_encoder = ImuEncoder(names.BASE_LINK_FRAME)
        self._odom_encoder = OdometryEncoder(names.ODOM_FRAME, names.BASE_LINK_FRAME)
        self._joints_encoder = JointStateEncoder(self._actuated)
        self._pub_odom = self.create_publisher(_msg(names.ODOM), names.ODOM, qos[names.ODOM])
        self._pub_diag = self.create_publisher(
            _msg(names.DIAGNOSTICS), names.DIAGNOSTICS, qos[names.DIAGNOSTICS]
        )
        self._pub_description = self.create_publisher(
            String, names.ROBOT_DESCRIPTION, qos[names.ROBOT_DESCRIPTION]
        )
        self._effort_sub = self.create_subscription(
            _msg(names.EFFORT_COMMAND),
            names.EFFORT_COMMAND,
            self._on_effort_command,
            qos[names.EFFORT_COMMAND],
            raw=True,
            qos_overriding_options=stream_overriding_options(names.EFFORT_COMMAND),
        )
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._next_diag_ns = 0
        # the sim is the clock: a command answers a state already published (future tolerance 0)
        self.inputs = InputGuard(
            StampRules(sim_time=True, future_tolerance_ns=0),
            self.get_logger().warn,
            p["log_quiet_period"],
            _wall_s,
        )
        """Stamp rules, per-cause rejection counts and the input status of the effort command."""
        self._effort_gate = self.inputs.gate(names.EFFORT_COMMAND.lstrip("/"))

        self._pub_description.publish(String(data=simulator.urdf_text))
        self._wait_for_nodes = [n for n in (p["wait_for_nodes"] or []) if n]
        self._start_timer = None
        self._start_ready_since: int | None = None
        if self._wait_for_nodes:
            self._start_timer = self.create_timer(0.02, self._check_start, clock=self._steady)
        else:
            self._carry_out(self.stepper.start(_wall_ns()))
        self._timer = self.create_timer(
            p["republish_period"],
            lambda: self._carry_out(self.stepper.republish(_wall_ns())),
            clock=self._steady,
        )
        if settings.mode == "realtime":
            self._step_timer = self.create_timer(
                p["control_period"],
                lambda: self._carry_out(self.stepper.pace(_wall_ns())),
                clock=self._steady,
            )
        self.get_logger().info(
            f"{p['robot']} in {settings.mode} mode: control period {p['control_period']} s = "
            f"{self.stepper.substeps} x {p['physics_dt']} s; {len(self._actuated)} actuated joints"
        )

    # --- properties for tests and tools ------------------------------------------------------

    @property
    def sim_time_ns(self) -> int:
        """Sim time of the last published state [ns]."""
        return self.stepper.sim_time_ns

    @property
    def step_count(self) -> int:
        """Control periods stepped so far."""
        return self.stepper.step_count

    @property
    def stale_count(self) -> int:
        """Commands that answered no state (late, before the start)."""
        return self.stepper.stale_count

    @property
    def duplicate_count(self) -> int:
        """lockstep: commands again for the state stepped last (harmless, counted apart)."""
        return self.stepper.duplicate_count

    @property
    def watchdog(self) -> CommandWatchdog:
        """realtime: the effort-command watchdog (states, trip counters)."""
        return self.stepper.watchdog

    @property
    def divergence(self) -> Divergence | None:
        """The simulator's account once the physics diverged (stepping stopped)."""
        return self.stepper.divergence

    @property
    def rejected_count(self) -> int:
        """Effort commands rejected so far (every cause)."""
        return self.inputs.rejections.total

    @property
    def simulator(self) -> Simulator:
        """The wrapped simulator."""
        return self._sim

    # --- input ---------------------------------------------------------------------------------

    def _on_effort_command(self, data: bytes) -> None:
        try:
            named = decode_joint_state(data)
            effort = validate_command(named, self._actuated, "effort")
        except InvalidInputError as exc:
            self.inputs.reject_error(self._effort_gate.what, exc)
            self._reported_rejection()
            return
        stamp_ns = named.stamp_ns
        if self.inputs.admit(self._effort_gate, stamp_ns, self.stepper.sim_time_ns) is None:
            self._reported_rejection()
            return
        self._carry_out(self.stepper.command(stamp_ns, effort, _wall_ns()))

    def _reported_rejection(self) -> None:
        """After a rejection: the first of a burst (its line just logged) is reported at once."""
        if self.inputs.last_logged:
            self._publish_diagnostics()

    def _check_start(self) -> None:
        """Publish the initial state once every ``wait_for_nodes`` node subscribes each of
        /joint_states, /imu/data and /odom, and every subscription there is matched."""
        for topic, pub in (
            (names.JOINT_STATES, self._pub_joints),
            (names.IMU, self._pub_imu),
            (names.ODOM, self._pub_odom),
        ):
            infos = self.get_subscriptions_info_by_topic(topic)
            if pub.get_subscription_count() < len(infos) or not set(self._wait_for_nodes) <= {
                i.node_name for i in infos
            }:
                self._start_ready_since = None
                return
        # the writers see the readers matched; give the readers' side of the match (they drop
        # samples of writers they have not matched yet) START_SETTLE_NS to complete
        now = time.monotonic_ns()
        if self._start_ready_since is None:
            self._start_ready_since = now
        if now - self._start_ready_since < START_SETTLE_NS:
            return
        self._start_timer.cancel()  # type: ignore[union-attr]
        self.get_logger().info(f"subscribers {self._wait_for_nodes} present: starting")
        self._carry_out(self.stepper.start(now))

    # --- output --------------------------------------------------------------------------------

    def _carry_out(self, actions: Actions) -> None:
        """Do what the stepper decided, in order; a state that cannot be published ends it."""
        log = self.get_logger()
        for action in actions:
            # one call site per severity: rclpy refuses a call site whose severity changes
            if isinstance(action, Log) and action.level == "error":
                log.error(action.text)
            elif isinstance(action, Log) and action.level == "warn":
                log.warn(action.text)
            elif isinstance(action, Log):
                log.info(action.text)
            elif isinstance(action, PublishState):
                if not self._publish_state():
                    return
            elif isinstance(action, PublishDiagnostics):
                self._publish_diagnostics(action.report)
            elif (
                isinstance(action, PublishDiagnosticsIfDue)
                and self.stepper.sim_time_ns >= self._next_diag_ns
            ):
                self._publish_diagnostics()

    def _publish_state(self) -> bool:
        """Publish the current state; False (stepping stopped, reported) when it is invalid."""
        if self.stepper.failure:
            return True
        t_ns = self.stepper.sim_time_ns
        r = self._sim.read_sensors()
        # The physics diverged when a reading is non-finite: never publish one.  The encoders
        # check what they serialize (finite values, a unit quaternion, which the IMU's is
        # normalised to); the odometry, published at its own period, is checked at once with
        # them and built as a typed value (which names a non-finite reading) when due or bad.
        odom_readings = (
            r.odom_position,
            r.odom_orientation_wxyz,
            r.odom_linear_velocity,
            r.odom_angular_velocity,
        )
        try:
            joints = self._joints_encoder.encode(
                t_ns, r.joint_positions, r.joint_velocities, r.joint_efforts
            )
            imu = self._imu_encoder.encode(
                t_ns, r.imu_orientation_wxyz, r.imu_angular_velocity, r.imu_linear_acceleration
            )
            odom_due = self._odom_gate.due(t_ns)
            if odom_due or not np.isfinite(np.concatenate(odom_readings)).all():
                odom = OdometryState(t_ns, names.ODOM_FRAME, names.BASE_LINK_FRAME, *odom_readings)
        except InvalidInputError as exc:
            failure = f"simulator state invalid at t={ns_to_seconds(t_ns):.3f} s: {exc}"
            self.stepper.fail(failure)
            self.get_logger().error(failure + "; stepping stopped")
            self._publish_diagnostics()
            return False
        # /joint_states last: a consumer triggered by it has usually seen the same-stamp IMU
        # already (DDS does not promise cross-topic order: join by stamp, see sync.StampJoiner).
        if self._clock_gate.due(t_ns):
            self._pub_clock.publish(cv.clock_msg(t_ns))
        self._pub_imu.publish(imu)
        if odom_due:
            self._pub_odom.publish(self._odom_encoder.encode(odom))
        self._pub_joints.publish(joints)
        return True

    def diagnostics_statuses(self, report: SteppingReport | None = None) -> list[DiagnosticStatus]:
        """The DiagnosticStatus list of ``report`` (default: the stepping now), also published
        on ``/diagnostics``; each call ends a report period of the rejection counts."""
        r = report if report is not None else self.stepper.report(_wall_ns())
        s = self.stepper.settings
        hw = names.HARDWARE_ID_SIM
        t_s = ns_to_seconds(r.sim_time_ns)
        stepping_level = (
            DiagLevel.ERROR
            if r.failure
            else (DiagLevel.WARN if r.waiting or r.slow else DiagLevel.OK)
        )
        stepping_msg = (
            r.failure
            or ("finished (end_time reached)" if r.finished else None)
            or (
                f"waiting for the effort command stamped {t_s:.6f} s"
                if r.waiting
                else (
                    f"real-time factor {r.real_time_factor:.3f} < {s.min_real_time_factor}"
                    if r.slow
                    else "stepping"
                )
            )
        )
        if not r.first_command:
            stepping_msg = "waiting for the first effort command"
        statuses = [
            make_status(
                names.DIAG_SIM_STEPPING,
                stepping_level,
                stepping_msg,
                {
                    "mode": r.mode,
                    "sim_time_s": t_s,
                    "sim_time_ns": r.sim_time_ns,
                    "steps": r.steps,
                    "substeps": r.substeps,
                    "stale_commands": r.stale_commands,
                    "duplicate_commands": r.duplicate_commands,
                    "real_time_factor": r.real_time_factor,
                    "real_time_factor_total": r.real_time_factor_total,
                    **_divergence_values(r.divergence),
                },
                hw,
            ),
            make_status(
                names.DIAG_SIM_FALL,
                DiagLevel.ERROR if r.fallen else DiagLevel.OK,
                "fallen" if r.fallen else "upright",
                {"base_pitch_rad": r.base_pitch_rad, "pitch_limit_rad": s.fall_pitch_limit_rad},
                hw,
            ),
            make_status(
                names.DIAG_SIM_EFFORT_CLAMP,
                DiagLevel.WARN if r.clamped_now else DiagLevel.OK,
                f"{r.clamped_now} joint(s) clamped" if r.clamped_now else "ok",
                {
                    "clamp_count": r.clamp_count,
                    "clamped_commands": r.clamped_commands,
                    "clamped_now": r.clamped_now,
                },
                hw,
            ),
            self._effort_input_status(),
        ]
        if r.mode == "realtime":
            fallback_text = {
                "balance": "stale command: fallback balancing (body held, balance on the wheels)",
                "zero": "stale command: zero effort",
            }[s.command_fallback]
            level, text = {
                WatchdogState.OK: (DiagLevel.OK, "ok"),
                WatchdogState.HOLD: (DiagLevel.WARN, "stale command: holding the last command"),
                WatchdogState.FALLBACK: (DiagLevel.ERROR, fallback_text),
            }[r.watchdog]
            statuses.append(
                make_status(
                    names.DIAG_SIM_WATCHDOG,
                    level,
                    text,
                    {
                        "state": str(r.watchdog),
                        "command_age_s": r.command_age_s,
                        "command_timeout_s": s.command_timeout_s,
                        "command_hold_s": s.command_hold_s,
                        "fallback": s.command_fallback,
                        "hold_trips": r.hold_trips,
                        "fallback_trips": r.fallback_trips,
                        "fallback_steps": r.fallback_steps,
                    },
                    hw,
                )
            )
        return statuses

    def _effort_input_status(self) -> DiagnosticStatus:
        """The effort command input: WARN while commands are rejected (since the last report) or
        while the topic has more than one publisher; every cause's count."""
        n = self._effort_sub.get_publisher_count()
        warnings = [f"{n} publishers on {self._effort_gate.what}"] if n > 1 else []
        report = self.inputs.report(warnings)
        return input_status(names.DIAG_SIM_EFFORT_INPUT, report, names.HARDWARE_ID_SIM)

    def _publish_diagnostics(self, report: SteppingReport | None = None) -> None:
        t_ns = self.stepper.sim_time_ns if report is None else report.sim_time_ns
        self._pub_diag.publish(make_array(t_ns, self.diagnostics_statuses(report)))
        self._next_diag_ns = (t_ns // self._diag_period_ns + 1) * self._diag_period_ns


def _divergence_values(div: Divergence | None) -> dict[str, object]:
    """The stepping status's account of a diverged physics step (empty without one)."""
    if div is None:
        return {}
    return {
        "divergence_warning": div.warning,
        "divergence_joint": div.joint,
        "divergence_time_s": div.time_s,
        "divergence_text": div.text,
    }


def _msg(topic: str) -> type:
    return topic_specs()[topic].msg_type


def _parse_cli(argv: list[str]) -> argparse.Namespace:
    epilog = parameters_epilog(PARAMETERS, "sim.yaml")
    return node_arg_parser("sim_node", __doc__, epilog).parse_args(argv[1:])


def main(args: list[str] | None = None) -> None:
    """Run the sim node until SIGINT / SIGTERM."""
    _parse_cli(user_args(args))
    run_node(SimNode, args)


if __name__ == "__main__":
    main()
