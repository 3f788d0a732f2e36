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
  ``command_timeout`` wall seconds of waiting the stepping status turns WARN.
- ``realtime``: like lockstep, the initial state is re-published until the first command
  arrives; from then on a wall-clock timer steps one control period every ``control_period``
  seconds and applies the newest valid command.  Watchdog (:mod:`wip_sim_bridge.faults`): when
  the newest command is older than ``command_timeout`` (sim seconds between its stamp and the
  current state), the last command is held (WARN) for at most ``command_hold`` more sim
  seconds; after that the robot-side fallback takes over and the watchdog reports ERROR, until
  a fresh command arrives (OK again).  ``command_fallback: balance`` (default): the body joints
  are held where they are and the robot balances on its wheels at the physics rate
  (:class:`wip_sim_bridge.faults.FallbackController`), standing indefinitely;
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
"""

from __future__ import annotations

import argparse
import math
import time
from collections import deque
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
from wip_msgs_py.qos import topic_specs
from wip_msgs_py.rejections import BurstLimiter, InputGuard
from wip_msgs_py.simtime import NS_PER_S, ns_to_seconds, seconds_to_ns
from wip_msgs_py.stamps import StampRules
from wip_msgs_py.sync import PeriodGate
from wip_msgs_py.sync_ros import run_node
from wip_msgs_py.validation import FloatArray, InvalidInputError, validate_command
from wip_msgs_py.values import OdometryState

from wip_msgs_py import conversions as cv
from wip_msgs_py import names
from wip_sim_bridge.faults import (
    CommandWatchdog,
    Divergence,
    FallbackController,
    SimulationDivergedError,
    WatchdogState,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    from wip_sim_bridge.simulator import Simulator

MODES = ("lockstep", "realtime")
FALLBACKS = ("balance", "zero")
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
        "wall period re-publishing the initial state (until the first command) and the final "
        "state (after end_time) [s]",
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
}


def _substeps(control_period_s: float, physics_dt_s: float) -> int:
    """Number of physics steps per control period; ValueError unless an integer multiple."""
    if not (physics_dt_s > 0 and control_period_s > 0):
        raise ValueError("physics_dt and control_period must be > 0")
    n = round(control_period_s / physics_dt_s)
    if n < 1 or abs(n * physics_dt_s - control_period_s) > 1e-9:
        raise ValueError(
            f"control_period {control_period_s} is not a multiple of physics_dt {physics_dt_s}"
        )
    return n


def _throttle_period_ns(pname: str, period_s: float) -> int:
    """A throttle parameter in integer ns (0 = every state); rejects negative values."""
    if not period_s >= 0.0:
        raise ValueError(f"{pname} must be >= 0, got {period_s}")
    return seconds_to_ns(period_s)


def _parse_pushes(
    start_times_s: list[float], forces_n: list[float], durations_s: list[float]
) -> list[tuple[int, FloatArray, float]]:
    """Scheduled pushes as ``(start [ns], force in odom [N], duration [s])``, by start time."""
    n = len(start_times_s)
    if len(forces_n) != 3 * n or len(durations_s) != n:
        raise ValueError(
            "push_start_times, push_forces (3 per push) and push_durations disagree: "
            f"{n}, {len(forces_n)}, {len(durations_s)}"
        )
    forces = np.asarray(forces_n, dtype=float).reshape(n, 3)
    pushes = []
    for t_s, f, d_s in zip(start_times_s, forces, durations_s, strict=True):
        if not (np.all(np.isfinite(f)) and math.isfinite(t_s) and d_s >= 0 and t_s >= 0):
            raise ValueError(f"bad push: start {t_s} s, force {f.tolist()} N, duration {d_s} s")
        pushes.append((seconds_to_ns(t_s), f, float(d_s)))
    return sorted(pushes, key=lambda push: push[0])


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
        if p["mode"] not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {p['mode']!r}")
        self._mode: str = p["mode"]
        self._substeps = _substeps(p["control_period"], p["physics_dt"])
        self._period_ns = seconds_to_ns(p["control_period"])
        self._pitch_limit_rad = float(p["fall_pitch_limit"])
        self._command_timeout_s = float(p["command_timeout"])
        self._command_hold_s = float(p["command_hold"])
        if not (self._command_timeout_s > 0 and self._command_hold_s >= 0):
            raise ValueError("command_timeout must be > 0 and command_hold >= 0")
        if p["command_fallback"] not in FALLBACKS:
            raise ValueError(
                f"command_fallback must be one of {FALLBACKS}, got {p['command_fallback']!r}"
            )
        self._fallback_mode: str = p["command_fallback"]
        self.watchdog = CommandWatchdog(
            seconds_to_ns(self._command_timeout_s), seconds_to_ns(self._command_hold_s)
        )
        """realtime: the effort-command watchdog (states, trip counters)."""
        self._rtf_window_ns = max(1, seconds_to_ns(float(p["rtf_window"])))
        self._min_rtf = float(p["min_real_time_factor"])
        self._diag_period_ns = max(1, seconds_to_ns(p["diagnostics_period"]))
        self._clock_gate = PeriodGate(_throttle_period_ns("clock_period", p["clock_period"]))
        self._odom_gate = PeriodGate(_throttle_period_ns("odom_period", p["odom_period"]))
        self._end_ns = seconds_to_ns(float(p["end_time"]))
        self._finished = False

        if simulator is None:
            from wip_sim_bridge.simulator import SimOptions, Simulator  # MuJoCo: import late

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
        self._push_body = str(p["push_body"])
        self._pushes = _parse_pushes(
            p["push_start_times"] or [], p["push_forces"] or [], p["push_durations"] or []
        )
        self._actuated: tuple[str, ...] = tuple(simulator.actuated_joint_names)
        self._fallback = FallbackController(
            self._actuated, simulator.n_wheels, simulator.effort_limits, float(p["physics_dt"])
        )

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
        )

        # stepping state
        self._step_count = 0
        self._t_ns = 0
        self._first_command_received = False
        self._latest_cmd: tuple[int, FloatArray] | None = None  # realtime: (stamp, effort)
        self._rtf_samples: deque[tuple[int, int]] = deque()  # (wall ns, sim ns) in the window
        self._rtf_first: tuple[int, int] | None = None  # (wall ns, sim ns) at the first command
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._last_advance_wall_ns = time.monotonic_ns()
        self._next_diag_ns = 0
        # counters and fault state
        self.stale_count = 0
        self.clamped_commands = 0
        self._last_clamped_now = 0
        self._fallen = False
        self._failed = ""
        self.divergence: Divergence | None = None
        """The simulator's account once the physics diverged (stepping stopped)."""
        # the sim is the clock: a command answers a state already published (future tolerance 0)
        self.inputs = InputGuard(
            StampRules(sim_time=True, future_tolerance_ns=0),
            self.get_logger().warn,
            p["log_quiet_period"],
            self._wall_s,
        )
        """Stamp rules, per-cause rejection counts and the input status of the effort command."""
        self._effort_gate = self.inputs.gate(names.EFFORT_COMMAND.lstrip("/"))
        self._clamp_log = BurstLimiter(p["log_quiet_period"], self._wall_s)

        self._pub_description.publish(String(data=simulator.urdf_text))
        self._wait_for_nodes = [n for n in (p["wait_for_nodes"] or []) if n]
        self._started = not self._wait_for_nodes
        self._start_timer = None
        self._start_ready_since: int | None = None
        if self._started:
            self._publish_state()
            self._publish_diagnostics()
        else:
            self._start_timer = self.create_timer(0.02, self._check_start, clock=self._steady)
        self._timer = self.create_timer(
            p["republish_period"], self._on_lockstep_timer, clock=self._steady
        )
        if self._mode == "realtime":
            self._step_timer = self.create_timer(
                p["control_period"], self._on_realtime_timer, clock=self._steady
            )
        self.get_logger().info(
            f"{p['robot']} in {self._mode} mode: control period {p['control_period']} s = "
            f"{self._substeps} x {p['physics_dt']} s; {len(self._actuated)} actuated joints"
        )

    # --- properties for tests and tools ------------------------------------------------------

    @property
    def sim_time_ns(self) -> int:
        """Sim time of the last published state [ns]."""
        return self._t_ns

    @property
    def step_count(self) -> int:
        """Control periods stepped so far."""
        return self._step_count

    @property
    def rejected_count(self) -> int:
        """Effort commands rejected so far (every cause)."""
        return self.inputs.rejections.total

    @property
    def simulator(self) -> Simulator:
        """The wrapped simulator."""
        return self._sim

    def _wall_s(self) -> float:
        return time.monotonic_ns() / NS_PER_S

    # --- input ---------------------------------------------------------------------------------

    def _on_effort_command(self, data: bytes) -> None:
        try:
            named = decode_joint_state(data)
            effort = validate_command(named, self._actuated, "effort")
        except InvalidInputError as exc:
            self._reject(exc)
            return
        stamp_ns = named.stamp_ns
        if self.inputs.admit(self._effort_gate, stamp_ns, self._t_ns) is None:
            self._reported_rejection()
            return
        if not self._started:
            self.stale_count += 1  # no state was published yet: it cannot answer one
            return
        if not self._first_command_received:
            self._first_command_received = True
            self._rtf_first = (time.monotonic_ns(), self._t_ns)
            self._rtf_samples.append(self._rtf_first)
        if self._mode == "realtime":
            if self._latest_cmd is None or stamp_ns >= self._latest_cmd[0]:
                self._latest_cmd = (stamp_ns, effort)
            else:
                self.stale_count += 1
            return
        if stamp_ns == self._t_ns:
            self._advance(effort)
        else:  # admitted, so not after the state: a duplicate or late answer to a state passed
            self.stale_count += 1

    def _reject(self, exc: InvalidInputError) -> None:
        self.inputs.reject_error(self._effort_gate.what, exc)
        self._reported_rejection()

    def _reported_rejection(self) -> None:
        """After a rejection: the first of a burst (its line just logged) is reported at once."""
        if self.inputs.last_logged:
            self._publish_diagnostics()

    # --- stepping ------------------------------------------------------------------------------

    def _advance(
        self, effort: FloatArray | None, servo: Callable[[], FloatArray] | None = None
    ) -> None:
        """Step one control period with ``effort`` held, or with ``servo()`` applied at every
        physics step; then publish the state (the diagnostics when due)."""
        if self._failed:
            return
        if self._end_ns and self._t_ns >= self._end_ns:
            if not self._finished:
                self._finished = True
                self.get_logger().info(
                    f"end_time {ns_to_seconds(self._end_ns)} s reached: stepping stopped, the "
                    "final state is re-published every republish_period"
                )
                self._publish_diagnostics()
            return
        while self._pushes and self._pushes[0][0] <= self._t_ns:
            _, force, duration_s = self._pushes.pop(0)
            self._sim.apply_external_force(self._push_body, force, duration_s)
            self.get_logger().info(
                f"push on {self._push_body}: {force.tolist()} N for {duration_s} s "
                f"at t={ns_to_seconds(self._t_ns):.3f} s"
            )
        try:
            if servo is None:
                clamped = int(self._sim.apply_effort(np.asarray(effort, dtype=float)))
                self._sim.step(self._substeps)
            else:
                clamped = 0
                for _ in range(self._substeps):
                    clamped = max(clamped, int(self._sim.apply_effort(servo())))
                    self._sim.step(1)
        except SimulationDivergedError as exc:
            self.divergence = exc.divergence
            self._failed = str(exc)
            self.get_logger().error(
                f"{exc}: stepping stopped; the state of t={ns_to_seconds(self._t_ns):.3f} s "
                "stays the last one published"
            )
            self._publish_diagnostics()
            return
        self._last_clamped_now = clamped
        if clamped:
            self.clamped_commands += 1
            suppressed = self._clamp_log.event()
            if suppressed is not None:
                self.get_logger().warn(
                    f"effort clamped on {clamped} joint(s) at t={ns_to_seconds(self._t_ns):.3f} s "
                    f"({self._sim.clamp_count} clamps in all)"
                )
        self._step_count += 1
        self._t_ns = self._step_count * self._period_ns
        self._last_advance_wall_ns = time.monotonic_ns()
        self._rtf_samples.append((self._last_advance_wall_ns, self._t_ns))
        while (
            len(self._rtf_samples) > 2
            and self._last_advance_wall_ns - self._rtf_samples[1][0] >= self._rtf_window_ns
        ):
            self._rtf_samples.popleft()
        fallen = bool(self._sim.fallen(self._pitch_limit_rad))
        if fallen and not self._fallen:
            self._fallen = True
            self.get_logger().error(
                f"robot fell: |base pitch| {abs(self._sim.base_pitch()):.3f} rad > "
                f"{self._pitch_limit_rad} rad at t={ns_to_seconds(self._t_ns):.3f} s"
            )
            self._publish_state()
            self._publish_diagnostics()
            return
        self._publish_state()
        if self._t_ns >= self._next_diag_ns:
            self._publish_diagnostics()

    def real_time_factor(self) -> tuple[float, float]:
        """Achieved sim seconds per wall second: over the last ``rtf_window`` wall seconds and
        since the first command, both up to the last step (NaN until a step was made)."""
        s = self._rtf_samples
        if self._rtf_first is None or len(s) < 2:
            return math.nan, math.nan
        wall0, sim0 = self._rtf_first
        window = (s[-1][1] - s[0][1]) / max(1, s[-1][0] - s[0][0])
        total = (s[-1][1] - sim0) / max(1, s[-1][0] - wall0)
        return window, total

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
        self._started = True
        self._start_timer.cancel()  # type: ignore[union-attr]
        self.get_logger().info(f"subscribers {self._wait_for_nodes} present: starting")
        self._publish_state()
        self._publish_diagnostics()

    def _on_lockstep_timer(self) -> None:
        if not self._started:
            return
        if self._failed:
            self._publish_diagnostics()  # the ERROR stays visible to late subscribers
            return
        if not self._first_command_received or self._finished:
            # same stamp: late starters get the initial state, late readers the final one
            self._publish_state()
            self._publish_diagnostics()
        elif self._waiting_too_long():
            self._publish_diagnostics()

    def _waiting_too_long(self) -> bool:
        waited_s = (time.monotonic_ns() - self._last_advance_wall_ns) / NS_PER_S
        return self._mode == "lockstep" and waited_s > self._command_timeout_s

    def _on_realtime_timer(self) -> None:
        if not self._first_command_received or self._finished or self._failed:
            return  # wait at t = 0 (the re-publish timer keeps the initial state visible)
        assert self._latest_cmd is not None
        stamp_ns, last_effort = self._latest_cmd
        previous = self.watchdog.state
        state = self.watchdog.update(self._t_ns, stamp_ns)
        if state != previous:
            self._watchdog_transition(state, self._t_ns - stamp_ns)
        if state != WatchdogState.FALLBACK:
            self._advance(last_effort)
        elif self._fallback_mode == "zero":
            self._advance(np.zeros(len(self._actuated)))
        else:
            self._advance(None, servo=self._fallback_effort)

    def _fallback_effort(self) -> FloatArray:
        """The fallback controller's efforts at the current physics state."""
        return self._fallback.effort(self._sim.read_sensors(), self._sim.bias_torques())

    def _watchdog_transition(self, state: WatchdogState, age_ns: int) -> None:
        """Log (one line per transition) and report a change of the realtime watchdog state;
        engage the fallback controller at the state where it takes over."""
        t_s = ns_to_seconds(self._t_ns)
        age_s = ns_to_seconds(age_ns)
        log = self.get_logger()
        if state == WatchdogState.HOLD:
            log.warn(
                f"effort command {age_s:.3f} s old at t={t_s:.3f} s (> command_timeout "
                f"{self._command_timeout_s} s): holding it for at most {self._command_hold_s} s"
            )
        elif state == WatchdogState.FALLBACK:
            if self._fallback_mode == "balance":
                self._fallback.engage(self._sim.read_sensors(), self._sim.balance_model())
                action = "fallback: body joints held, balancing on the wheels"
            else:
                action = "applying zero effort"
            log.error(
                f"effort command {age_s:.3f} s old at t={t_s:.3f} s (> command_timeout + "
                f"command_hold = {self._command_timeout_s + self._command_hold_s:g} s): {action}"
            )
        else:
            log.info(f"fresh effort command at t={t_s:.3f} s: watchdog cleared")
        self._publish_diagnostics()

    # --- output --------------------------------------------------------------------------------

    def _publish_state(self) -> None:
        if self._failed:
            return
        t_ns = self._t_ns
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
            self._failed = f"simulator state invalid at t={ns_to_seconds(t_ns):.3f} s: {exc}"
            self.get_logger().error(self._failed + "; stepping stopped")
            self._publish_diagnostics()
            return
        # /joint_states last: a consumer triggered by it has usually seen the same-stamp IMU
        # already (DDS does not promise cross-topic order: join by stamp, see sync.StampJoiner).
        if self._clock_gate.due(t_ns):
            self._pub_clock.publish(cv.clock_msg(t_ns))
        self._pub_imu.publish(imu)
        if odom_due:
            self._pub_odom.publish(self._odom_encoder.encode(odom))
        self._pub_joints.publish(joints)

    def diagnostics_statuses(self) -> list[DiagnosticStatus]:
        """The current DiagnosticStatus list (also published on ``/diagnostics``); each call
        ends a report period of the rejection counts."""
        hw = names.HARDWARE_ID_SIM
        t_s = ns_to_seconds(self._t_ns)
        waiting = self._mode == "lockstep" and self._waiting_too_long() and not self._finished
        rtf_window, rtf_total = self.real_time_factor()
        slow = self._mode == "realtime" and rtf_window < self._min_rtf  # False while NaN
        stepping_level = (
            DiagLevel.ERROR
            if self._failed
            else (DiagLevel.WARN if waiting or slow else DiagLevel.OK)
        )
        stepping_msg = (
            self._failed
            or ("finished (end_time reached)" if self._finished else None)
            or (
                f"waiting for the effort command stamped {t_s:.6f} s"
                if waiting
                else (
                    f"real-time factor {rtf_window:.3f} < {self._min_rtf}" if slow else "stepping"
                )
            )
        )
        if not self._first_command_received:
            stepping_msg = "waiting for the first effort command"
        pitch = float(self._sim.base_pitch())
        statuses = [
            make_status(
                names.DIAG_SIM_STEPPING,
                stepping_level,
                stepping_msg,
                {
                    "mode": self._mode,
                    "sim_time_s": t_s,
                    "sim_time_ns": self._t_ns,
                    "steps": self._step_count,
                    "substeps": self._substeps,
                    "stale_commands": self.stale_count,
                    "real_time_factor": rtf_window,
                    "real_time_factor_total": rtf_total,
                    **self._divergence_values(),
                },
                hw,
            ),
            make_status(
                names.DIAG_SIM_FALL,
                DiagLevel.ERROR if self._fallen else DiagLevel.OK,
                "fallen" if self._fallen else "upright",
                {"base_pitch_rad": pitch, "pitch_limit_rad": self._pitch_limit_rad},
                hw,
            ),
            make_status(
                names.DIAG_SIM_EFFORT_CLAMP,
                DiagLevel.WARN if self._last_clamped_now else DiagLevel.OK,
                f"{self._last_clamped_now} joint(s) clamped" if self._last_clamped_now else "ok",
                {
                    "clamp_count": self._sim.clamp_count,
                    "clamped_commands": self.clamped_commands,
                    "clamped_now": self._last_clamped_now,
                },
                hw,
            ),
            self._effort_input_status(),
        ]
        if self._mode == "realtime":
            wd = self.watchdog
            fallback_text = {
                "balance": "stale command: fallback balancing (body held, balance on the wheels)",
                "zero": "stale command: zero effort",
            }[self._fallback_mode]
            level, text = {
                WatchdogState.OK: (DiagLevel.OK, "ok"),
                WatchdogState.HOLD: (DiagLevel.WARN, "stale command: holding the last command"),
                WatchdogState.FALLBACK: (DiagLevel.ERROR, fallback_text),
            }[wd.state]
            age_s = (
                ns_to_seconds(self._t_ns - self._latest_cmd[0])
                if self._latest_cmd is not None
                else math.nan
            )
            statuses.append(
                make_status(
                    names.DIAG_SIM_WATCHDOG,
                    level,
                    text,
                    {
                        "state": str(wd.state),
                        "command_age_s": age_s,
                        "command_timeout_s": self._command_timeout_s,
                        "command_hold_s": self._command_hold_s,
                        "fallback": self._fallback_mode,
                        "hold_trips": wd.hold_trips,
                        "fallback_trips": wd.fallback_trips,
                        "fallback_steps": wd.fallback_steps,
                    },
                    hw,
                )
            )
        return statuses

    def _divergence_values(self) -> dict[str, object]:
        """The stepping status's account of a diverged physics step (empty without one)."""
        div = self.divergence
        if div is None:
            return {}
        return {
            "divergence_warning": div.warning,
            "divergence_joint": div.joint,
            "divergence_time_s": div.time_s,
            "divergence_text": div.text,
        }

    def _effort_input_status(self) -> DiagnosticStatus:
        """The effort command input: WARN while commands are rejected (since the last report) or
        while the topic has more than one publisher; every cause's count."""
        n = self._effort_sub.get_publisher_count()
        warnings = [f"{n} publishers on {self._effort_gate.what}"] if n > 1 else []
        report = self.inputs.report(warnings)
        return input_status(names.DIAG_SIM_EFFORT_INPUT, report, names.HARDWARE_ID_SIM)

    def _publish_diagnostics(self) -> None:
        self._pub_diag.publish(make_array(self._t_ns, self.diagnostics_statuses()))
        self._next_diag_ns = (self._t_ns // self._diag_period_ns + 1) * self._diag_period_ns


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
