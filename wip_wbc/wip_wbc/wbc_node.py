"""ROS 2 node around the whole-body controller: sensors + balance command + hand targets in,
effort command out.

Subscribes ``/joint_states`` and ``/imu/data`` (joined by exact stamp), ``/wip/balance_command``,
``/wbc/left_hand/target`` and ``/wbc/right_hand/target`` (PoseStamped in ``odom`` or in frame 0,
``frame0_id``; the planar robot's one hand listens on the left topic).  For every joined state it
estimates the full state, publishes ``/wip/com_state`` (stamped with the state; for the first
state at or after each multiple of ``com_state_period_s``, and at high-level boundaries), picks
the balance command (the one with that stamp; at a ``balance_period_s`` boundary it waits up to
``balance_wait_s`` wall seconds for it, otherwise the newest before the stamp, propagated to it
with theta_ddot held; :mod:`wip_wbc.balance_input`), runs the controller and publishes
``/wbc/effort_command`` stamped with the state it answers (the state answered last, received
again with the same values, gets the same answer again: the lockstep sim re-sends a state whose
answer does not come -- its initial state until the first command, which an answer sent before
the sim's reader matched misses, or a state or answer lost on the way), plus
``/wip/markers`` and ``/diagnostics`` (solve time, QP status, active torque limits, CLF margin
V_dot + c V per task, slack used, rejected inputs).  The 1 kHz topics (``/joint_states``,
``/imu/data`` in, ``/wbc/effort_command`` out) are taken and published serialized, decoded and
encoded by :mod:`wip_msgs_py.cdr` with the same validation as the message conversions;
``/wip/com_state`` is published serialized too (the conversions' values).

Inputs are checked before they are used (:class:`wip_msgs_py.rejections.InputGuard`): a
malformed or non-finite message, a ``/joint_states`` whose names are not the robot's actuated
joints (position and velocity of each, any order) or an ``/imu/data`` not in ``base_link`` is
rejected before it can take part in the stamp join; so is a stamp from the wrong clock or going
backwards, and a balance command or hand target more than ``stamp_future_tolerance_s`` ahead
of now (:mod:`wip_msgs_py.stamps`).  "Now" is the node clock (sim time with ``use_sim_time``),
or the newest joined state's stamp if later (the ``/clock`` after a burst of queued states may
come after them): only a complete, admitted state moves it.  The states themselves are not
judged for the future: they are what now is made of, and the node clock may trail them by any
time (a paused process, the simulator's ``/clock`` discovered after its first states); a state
from a second publisher far ahead never joins, so it moves nothing.  A second message for a
stamp already held, with other content, is rejected (the first one stays: a hostile message
never displaces a good one).  Each cause has its own log line per burst; ``wip_wbc: input`` on
``/diagnostics`` lists every cause's count and is WARN while inputs are being rejected, or while
a state topic has more than one publisher (a second publisher with the robot's names and
plausible stamps cannot be told apart from the simulator: exclude it with namespaces or SROS2).

Hand targets pass the target limits before the controller gets them (how far and how fast a
target may pull the hand, :mod:`wip_wbc.targets`): a limited target is logged once (WARN) and
``wip_wbc: hand targets`` is WARN while a hand's current target is limited.

Faults: a state older than ``stale_timeout_s`` (node clock, sim time with ``use_sim_time``) or
no state for that long -> no output and an ERROR diagnostic; the controller itself never returns
a non-finite torque (its ERROR output is defined in :mod:`wip_wbc.controllers`).

A stale high level: when the newest balance command is older than ``balance_timeout_s`` (the
state's stamp minus the command's, sim time), propagating it further would drift theta_ref
quadratically; instead the node holds the whole-body COM above the axle (theta_ref = 0, no
theta_ddot, no spin torque: the reference it uses before any command), so the robot keeps
balancing and rolls on at about the speed it had, and reports WARN on ``/diagnostics``
(``wip_wbc: high level``, with the command's age) until a command that fresh arrives.  (Braking
to a stop needs a position loop through the non-minimum-phase WIP, the high level's job: the
simplified model's station-keeping LQR, engaged at 0.7-2.4 m/s, toppled Krang; see
``docs/faults.md``.)  While it waits at a ``balance_period_s`` boundary (lockstep: nothing
moves meanwhile) it reports WARN once the wait exceeds ``balance_timeout_s`` wall seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from typing import Any

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from wip_msgs_py.cdr import header_stamp_ns
from wip_msgs_py.diagnostics import (
    INPUT_REPORT_PERIOD_S,
    DiagLevel,
    input_status,
    make_array,
    make_status,
)
from wip_msgs_py.node_cli import node_arg_parser, parameters_epilog, user_args
from wip_msgs_py.qos import stream_overriding_options, topic_specs
from wip_msgs_py.realtime import (
    DEFAULT_REALTIME_PRIORITY,
    REALTIME_PRIORITY_DESCRIPTION,
    REALTIME_PRIORITY_PARAMETER,
)
from wip_msgs_py.rejections import InputGuard
from wip_msgs_py.stamps import (
    DEFAULT_FUTURE_TOLERANCE_NS,
    TOLERANCE_DESCRIPTION,
    TOLERANCE_PARAMETER,
    StampRules,
)
from wip_msgs_py.sync import PeriodGate, StampJoiner
from wip_msgs_py.sync_ros import apply_realtime_priority, run_node, wall_timer
from wip_msgs_py.validation import InvalidInputError, WrongFrameError

from wip_msgs_py import names
from wip_wbc.balance_input import BalanceInput
from wip_wbc.config import WbcConfig, flatten_parameters
from wip_wbc.controllers import BalanceReference, Observation, WbcStatus, make_controller
from wip_wbc.estimator import StateEstimator
from wip_wbc.targets import HandTargetFilter, TargetLimits

NODE_PARAMETERS: dict[str, tuple[Any, str]] = {
    "robot": ("krang", "config/robots/<robot>.urdf: krang | krang_planar"),
    "stale_timeout_s": (0.05, "state older than this (node clock) -> no output, ERROR [s]"),
    "balance_period_s": (0.0, "high-level period; 0 = never wait for the balance command [s]"),
    "balance_wait_s": (0.5, "wall time to wait for the balance command at a boundary [s]"),
    "balance_timeout_s": (
        0.3,
        "high level stale: a newest balance command older than this (state stamp - command "
        "stamp) -> theta_ref = 0 (COM above the axle) and WARN; waiting at a boundary for "
        "longer than this wall time -> WARN [s]",
    ),
    "diagnostics_period_s": (0.1, "/diagnostics period (state stamps) [s]"),
    "com_state_period_s": (
        0.01,
        "/wip/com_state goes out for the first state at or after each multiple of this period "
        "(and at every balance_period_s boundary); 0 = every state [s]",
    ),
    "frame0_id": ("frame0", "frame id meaning the controller's frame 0 for hand targets"),
    "payload_frame": ("", "frame a rigid payload is attached to ('' = none), e.g. left_hand"),
    "payload_mass_kg": (0.0, "payload mass [kg]"),
    "payload_com_m": ([0.0, 0.0, 0.0], "payload COM in payload_frame [m]"),
    "payload_inertia_kgm2": (
        [0.0] * 9,
        "payload inertia about its COM in payload_frame axes, 3x3 row-major [kg m^2]",
    ),
    "log_quiet_period_s": (1.0, "one log line per burst of each cause of rejected inputs [wall s]"),
    TOLERANCE_PARAMETER: (DEFAULT_FUTURE_TOLERANCE_NS * 1e-9, TOLERANCE_DESCRIPTION),
    REALTIME_PRIORITY_PARAMETER: (DEFAULT_REALTIME_PRIORITY, REALTIME_PRIORITY_DESCRIPTION),
}


def _parameter_table() -> dict[str, tuple[Any, str]]:
    table = dict(NODE_PARAMETERS)
    for key, value in flatten_parameters(WbcConfig().__dict__).items():
        table[key] = (value, "see config/wbc.yaml")
    return table


def _parse_cli(argv: list[str]) -> argparse.Namespace:
    epilog = parameters_epilog(_parameter_table(), "wbc.yaml")
    return node_arg_parser("wbc_node", __doc__, epilog).parse_args(argv[1:])


def _same_values(a: Any, b: Any) -> bool:
    """Two decoded messages (dataclass values) carry the same values; their bytes may differ
    (rclpy leaves CDR padding bytes uninitialised)."""
    return all(
        np.array_equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)
    )


def _input_name(topic: str) -> str:
    """An input's name in logs and ``/diagnostics``: its topic, relative."""
    return topic.lstrip("/")


def _yaw_transform(x0: float, y0: float, z: float, psi: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = [x0, y0, z]
    return T


class WbcNode(Node):
    """Whole-body controller node (see the module docstring)."""

    def __init__(self, node_name: str = names.WBC_NODE, **node_kwargs: Any) -> None:
        """Declare parameters, build model, controller and estimator, create endpoints."""
        super().__init__(node_name, **node_kwargs)
        from wip_msgs_py.cdr import JointStateEncoder, decode_imu, decode_joint_state
        from wip_msgs_py.conversions import (  # message side, imported with rclpy
            balance_command_from_msg,
            com_state_named,
            pose_from_msg,
        )
        from wip_msgs_py.values import ComState

        from wip_wbc.model import FullBodyModel

        # the control-rate topics travel serialized (wip_msgs_py.cdr): no message objects
        self._conv = {
            "balance": balance_command_from_msg,
            "com": com_state_named,
            "imu": decode_imu,
            "joints": decode_joint_state,
            "pose": pose_from_msg,
        }
        self._ComState = ComState
        table = _parameter_table()
        for pname, (default, text) in table.items():
            self.declare_parameter(pname, default, ParameterDescriptor(description=text))
        p = {k: self.get_parameter(k).value for k in table}
        apply_realtime_priority(self, p[REALTIME_PRIORITY_PARAMETER])
        wbc_params = {k: v for k, v in p.items() if k not in NODE_PARAMETERS}
        self.config = WbcConfig.from_parameters(wbc_params)
        self.model = FullBodyModel.load(str(p["robot"]))
        if p["payload_frame"]:
            self.model.attach_payload(
                str(p["payload_frame"]),
                float(p["payload_mass_kg"]),
                np.asarray(p["payload_com_m"], dtype=float),
                np.asarray(p["payload_inertia_kgm2"], dtype=float),
            )
        self.controller = make_controller(self.model, self.config)
        self._effort_encoder = JointStateEncoder(self.model.actuated_joint_names, "", ("effort",))
        com_joints = names.COM_STATE_JOINTS_PLANAR if self.model.planar else names.COM_STATE_JOINTS
        self._com_encoder = JointStateEncoder(com_joints, "", ("position", "velocity"))
        self.estimator = StateEstimator.for_model(self.model)
        self._stale_ns = int(float(p["stale_timeout_s"]) * 1e9)
        self.balance = BalanceInput(
            float(p["balance_period_s"]), float(p["balance_wait_s"]), float(p["balance_timeout_s"])
        )
        """The balance commands and the choice for each state (exact, wait, propagate, stale
        hold: :mod:`wip_wbc.balance_input`)."""
        self._wait_reported = False
        self._diag_period_ns = int(float(p["diagnostics_period_s"]) * 1e9)
        com_period_s = float(p["com_state_period_s"])
        if not com_period_s >= 0.0:
            raise ValueError(f"com_state_period_s must be >= 0, got {com_period_s}")
        self._com_gate = PeriodGate(round(com_period_s * 1e9))
        self._frame0 = str(p["frame0_id"])
        use_sim_time = bool(self.get_parameter("use_sim_time").value)
        rules = StampRules.for_node(use_sim_time, float(p[TOLERANCE_PARAMETER]))
        self.inputs = InputGuard(rules, self.get_logger().warning, float(p["log_quiet_period_s"]))
        """Stamp gates, per-cause rejection counts and the input status."""
        # the states make the node's now (below): judged for the clock and going backwards
        self._state_gates = {
            "joints": self.inputs.gate(_input_name(names.JOINT_STATES), judge_future=False),
            "imu": self.inputs.gate(_input_name(names.IMU), judge_future=False),
        }
        self._balance_gate = self.inputs.gate(_input_name(names.BALANCE_COMMAND))
        self._actuated = tuple(self.model.actuated_joint_names)
        self._joiner = StampJoiner(("joints", "imu"))
        self._joined: dict[str, Any] = {}  # the values of the last joined stamp
        self._newest_joined_ns = 0
        self.targets = HandTargetFilter(TargetLimits.from_config(self.config))
        """The target limits (how far and how fast a target may pull the hand)."""
        self._fk_data = self.model.create_data()
        self._last_diag_wall = time.monotonic()
        self._pending: list[tuple[int, Any, Any]] = []
        # Estimate of the head pending state (stamp, FullState): computed once per stamp, and
        # whether its /wip/com_state went out early (while waiting at a high-level boundary).
        self._estimate_for: tuple[int, Any] | None = None
        self._com_published_ns: int | None = None
        # Hand targets received since the last tick, handed over with the next observation (so
        # the controller's first-tick latch of the current pose cannot overwrite them).
        self._new_targets: dict[str, Any] = {}
        self._last_state_ns: int | None = None
        self._last_diag_ns: int | None = None
        self._last_out = None
        self._last_estimate = None
        self._stale_reported = False
        self.outputs = 0
        self._last_effort: tuple[int, bytes] = (-1, b"")
        """The last effort command sent: (the stamp it answers, its bytes), sent again when the
        sim re-sends that state (:meth:`_take_state`)."""

        specs = topic_specs()

        def pub(topic: str) -> Any:
            return self.create_publisher(specs[topic].msg_type, topic, specs[topic].qos)

        def sub(topic: str, cb: Any, raw: bool = False) -> Any:
            spec = specs[topic]
            return self.create_subscription(
                spec.msg_type,
                topic,
                cb,
                spec.qos,
                raw=raw,
                qos_overriding_options=stream_overriding_options(topic),
            )

        self._effort_pub = pub(names.EFFORT_COMMAND)
        self._com_pub = pub(names.COM_STATE)
        self._diag_pub = pub(names.DIAGNOSTICS)
        self._marker_pub = pub(names.MARKERS)
        self._state_subs = {
            "joints": sub(names.JOINT_STATES, self._on_state_msg("joints"), raw=True),
            "imu": sub(names.IMU, self._on_state_msg("imu"), raw=True),
        }
        sub(names.BALANCE_COMMAND, self._on_balance)
        hands = self.model.end_effectors
        hand_topics = zip(hands, (names.LEFT_HAND_TARGET, names.RIGHT_HAND_TARGET), strict=False)
        self._target_gates = {}
        for ee, topic in hand_topics:
            self._target_gates[ee] = self.inputs.gate(
                _input_name(topic), zero_means_now=True, monotonic=False
            )
            sub(topic, lambda m, ee=ee: self._on_target(ee, m))
        # wall clock: in lockstep sim time stands still while the node waits at a boundary
        wall_timer(self, 0.02, self._on_timer)

    # --- inputs ------------------------------------------------------------------------------

    def _on_state_msg(self, key: str) -> Any:
        """Callback of the ``key`` ("joints" / "imu") state subscription.

        It takes every state message already queued on both state subscriptions before
        processing: after a stall (the process paused or descheduled) the newest stamp is then
        known, and the queued states older than ``stale_timeout_s`` are judged against it
        (:meth:`_now_ns`) instead of being answered one by one as they are dispatched.  The
        messages taken are handled in stamp order, so that each state joins before the next one
        is judged against now (a queue of joint states taken before their IMU messages would be
        "from the future").  In lockstep nothing else is queued and the drain is two empty
        takes.
        """

        def callback(msg: Any) -> None:
            queued = [(key, msg)]
            for other, sub in self._state_subs.items():
                with sub.handle:
                    while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                        queued.append((other, taken[0]))
            if len(queued) > 1:  # (garbled bytes first: they are rejected when decoded)
                queued.sort(key=lambda item: header_stamp_ns(item[1]) or -1)
            for k, m in queued:
                self._take_state(k, m)
            self._process()

        return callback

    def _take_state(self, key: str, msg: bytes) -> None:
        """Check one serialized state message and hand it to the stamp join (module docstring)."""
        gate = self._state_gates[key]
        try:
            value = self._conv[key](msg)
            if key == "joints":  # the robot's actuated joints, looked up by name
                value = value.reordered(
                    self._actuated, allow_extra=False, require_fields=("position", "velocity")
                )
        except InvalidInputError as exc:
            self.inputs.reject_error(gate.what, exc)
            return
        stamp_ns = self.inputs.admit(gate, value.stamp_ns, self._now_ns())
        if stamp_ns is None:
            return
        held = self._joiner.buffer(key).get(stamp_ns)
        if held is None and stamp_ns == self._joiner.last_joined_ns:
            held = self._joined.get(key)
        if held is not None:  # a second message for this stamp: the first one stays
            if not _same_values(held, value):
                self.inputs.reject(
                    f"{gate.what}: conflicting",
                    f"stamped {stamp_ns * 1e-9:.9f} s like a message already taken, other "
                    "values (a second publisher?): the first one is kept",
                )
            elif key == "joints" and self._last_effort[0] == stamp_ns:
                # the state answered last, again: the lockstep sim re-sends a state whose
                # answer does not come, so the answer was lost (sent before the sim's reader
                # matched this writer, or dropped on the way): send the same answer again
                self._effort_pub.publish(self._last_effort[1])
            return
        joined = self._joiner.push(key, stamp_ns, value)
        if joined is not None:
            self._joined = joined
            self._newest_joined_ns = max(self._newest_joined_ns, stamp_ns)
            self._pending.append((stamp_ns, joined["joints"], joined["imu"]))

    def _now_ns(self) -> int:
        """Now [ns]: the node clock, or the newest joined state's stamp if later (the /clock that
        follows a burst of queued states may be dispatched after them).  Only admitted, complete
        states move it: a rejected stamp never does."""
        return max(self.get_clock().now().nanoseconds, self._newest_joined_ns)

    def _on_balance(self, msg: Any) -> None:
        try:
            cmd = self._conv["balance"](msg)
        except InvalidInputError as exc:
            self.inputs.reject_error(self._balance_gate.what, exc)
            return
        if self.inputs.admit(self._balance_gate, cmd.stamp_ns, self._now_ns()) is None:
            return
        self.balance.push(
            cmd.stamp_ns,
            BalanceReference(
                cmd.theta_rad, cmd.theta_dot_rad_s, cmd.theta_ddot_rad_s2, cmd.tau0_nm
            ),
        )
        self._process()

    def _on_target(self, ee: str, msg: Any) -> None:
        gate = self._target_gates[ee]
        try:
            pose = self._conv["pose"](msg)
            if self.inputs.admit(gate, pose.stamp_ns, self._now_ns()) is None:
                return
            T = pose.as_matrix()
            if pose.frame_id == names.ODOM_FRAME:
                est = self._last_estimate
                if est is None:
                    raise InvalidInputError("target in odom before the first state")
                T0 = _yaw_transform(est.x0, est.y0, self.model.wheel_radius, est.psi)
                T = np.linalg.solve(T0, T)
            elif pose.frame_id != self._frame0:
                raise WrongFrameError(
                    f"target frame {pose.frame_id!r} is neither {names.ODOM_FRAME!r} nor "
                    f"{self._frame0!r}"
                )
            self._new_targets[ee] = T
        except InvalidInputError as exc:
            self.inputs.reject_error(gate.what, exc)

    # --- processing --------------------------------------------------------------------------

    def _balance_for(self, stamp_ns: int) -> tuple[BalanceReference | None, bool]:
        """(command, ready) for the state stamped ``stamp_ns`` (:class:`BalanceInput`); entering
        and leaving the stale hold are logged and reported at once."""
        choice = self.balance.reference_at(stamp_ns, time.monotonic())
        age_s = (self.balance.age_ns or 0) * 1e-9
        if choice.transition == "stale":
            self.get_logger().warning(
                f"balance command {age_s:.3f} s old at t={stamp_ns * 1e-9:.3f} s "
                f"(> balance_timeout_s {self.balance.timeout_ns * 1e-9:g} s): holding theta = 0 "
                "(COM above the axle) until the high level answers"
            )
            self._publish_diagnostics(stamp_ns)
        elif choice.transition == "fresh":
            self.get_logger().info(
                f"balance command {age_s:.3f} s old at t={stamp_ns * 1e-9:.3f} s: high level back"
            )
            self._publish_diagnostics(stamp_ns)
        return choice.reference, choice.ready

    def _process(self) -> None:
        while self._pending:
            stamp_ns, joints, imu = self._pending[0]
            now_ns = self._now_ns()
            if now_ns - stamp_ns > self._stale_ns:
                self._pending.pop(0)
                self.inputs.reject(
                    "state: stale",
                    f"stamped {stamp_ns * 1e-9:.9f} s, {(now_ns - stamp_ns) * 1e-9:.3f} s old "
                    f"(stale_timeout_s {self._stale_ns * 1e-9} s)",
                )
                self._publish_diagnostics(
                    stamp_ns, force_level=DiagLevel.ERROR, message="stale state: output stopped"
                )
                continue
            est = self._estimate(stamp_ns, joints, imu)
            if est is None:
                self._pending.pop(0)
                continue
            cmd, ready = self._balance_for(stamp_ns)
            if not ready:
                # The high level answers /wip/com_state at its period boundary: publish it now
                # (once per boundary), or it would wait for us while we wait for it.
                if self._com_published_ns != stamp_ns:
                    self._com_gate.due(stamp_ns)  # counts for the throttle too
                    theta, theta_dot = self.model.com_angle(self.controller.data, est)
                    self._publish_com(stamp_ns, est, theta, theta_dot)
                    self._com_published_ns = stamp_ns
                return
            self._pending.pop(0)
            self.balance.answered()
            if self._wait_reported:
                self._wait_reported = False
                self._publish_diagnostics(stamp_ns)
            self._tick(stamp_ns, est, cmd)

    def _estimate(self, stamp_ns: int, joints: Any, imu: Any) -> Any | None:
        """The state estimate for ``stamp_ns``, computed once per stamp; None if rejected."""
        if self._estimate_for is not None and self._estimate_for[0] == stamp_ns:
            return self._estimate_for[1]
        try:
            est = self.estimator.update(
                stamp_ns * 1e-9,
                joints.names,
                joints.position,
                joints.velocity,
                imu.orientation_wxyz,
                imu.angular_velocity_rad_s,
            ).state
        except ValueError as exc:
            self.inputs.reject("state: invalid", str(exc))
            return None
        self._estimate_for = (stamp_ns, est)
        return est

    def _hand_references(self, stamp_ns: int, est: Any) -> dict[str, np.ndarray]:
        """The targets received since the last tick through the target limits, and the
        references that move this tick (:class:`wip_wbc.targets.HandTargetFilter`)."""
        if not self.targets.latched:  # the poses the controller latches on this first tick
            self.targets.latch(self.model.end_effector_poses(self._fk_data, est))
        t_s = stamp_ns * 1e-9
        for ee, T in self._new_targets.items():
            limitation = self.targets.request(ee, T, t_s)
            if limitation is not None:
                self.get_logger().warning(limitation.message)
        self._new_targets = {}
        return self.targets.references(t_s)

    def _tick(self, stamp_ns: int, est: Any, cmd: BalanceReference | None) -> None:
        self._last_estimate = est
        self._last_state_ns = stamp_ns
        self._stale_reported = False
        out = self.controller.step(
            Observation(
                est,
                cmd if cmd is not None else BalanceReference(),
                self._hand_references(stamp_ns, est),
            ),
            self.config.control_period_s,
        )
        self._last_out = (out, cmd is None)
        effort = self._effort_encoder.encode(stamp_ns, out.tau)
        self._effort_pub.publish(effort)
        self._last_effort = (stamp_ns, effort)
        self.outputs += 1
        if (
            out.theta is not None
            and self._com_published_ns != stamp_ns
            and self._com_gate.due(stamp_ns)
        ):
            self._publish_com(stamp_ns, est, out.theta, out.theta_dot)  # the tick's own terms
        if self._last_diag_ns is None or stamp_ns - self._last_diag_ns >= self._diag_period_ns:
            self._last_diag_ns = stamp_ns
            self._publish_diagnostics(stamp_ns)
            self._publish_markers(stamp_ns, est, out.com_in_frame0)

    def _publish_com(self, stamp_ns: int, est: Any, theta: float, theta_dot: float) -> None:
        """``/wip/com_state`` from the estimate and the controller's eq.-(5) theta, theta_dot."""
        if self.model.planar:
            X = [est.x, theta, est.x_dot, theta_dot]
        else:
            X = [est.x, est.psi, theta, est.x_dot, est.psi_dot, theta_dot, est.x0, est.y0]
        named = self._conv["com"](self._ComState(stamp_ns, X, self.model.planar))
        self._com_pub.publish(self._com_encoder.encode(stamp_ns, named.position, named.velocity))

    def _publish_diagnostics(
        self, stamp_ns: int, force_level: DiagLevel | None = None, message: str = ""
    ) -> None:
        values: dict[str, object] = {}
        level, text = DiagLevel.OK, "ok"
        if self._last_out is not None:
            out, no_balance = self._last_out
            values.update(
                qp_status=out.status.value,
                qp_message=out.message,
                solve_time_us=out.qp_time_s * 1e6,
                tick_time_us=out.tick_time_s * 1e6,
                qp_iterations=out.qp_iterations,
                qp_solver=out.qp_solver,
                active_torque_limits=",".join(out.active_limits),
                relaxation_events=getattr(self.controller, "relaxation_events", 0),
            )
            for name, margin in out.clf_margin.items():
                values[f"clf_margin_{name}"] = margin
            for name, slack in out.slack.items():
                values[f"slack_{name}"] = slack
            level = {
                WbcStatus.OK: DiagLevel.OK,
                WbcStatus.RELAXED: DiagLevel.WARN,
                WbcStatus.ERROR: DiagLevel.ERROR,
            }[out.status]
            text = out.message or out.status.value
            if no_balance and level == DiagLevel.OK:
                level, text = DiagLevel.WARN, "no balance command received: holding theta = 0"
        if force_level is not None:
            level, text = force_level, message
        status = make_status("wbc: controller", level, text, values, self.model.robot)
        self._diag_pub.publish(
            make_array(
                stamp_ns,
                [status, self._high_level_status(), self._input_status(), self._target_status()],
            )
        )
        self._last_diag_wall = time.monotonic()

    def _high_level_status(self) -> Any:
        """``wip_wbc: high level``: OK while balance commands are fresh, WARN while stale (theta = 0
        held) or while waiting at a boundary longer than ``balance_timeout_s``."""
        b = self.balance
        timeout_s = b.timeout_ns * 1e-9
        age_s = float("nan") if b.age_ns is None else b.age_ns * 1e-9
        values: dict[str, object] = {
            "balance_age_s": age_s,
            "balance_timeout_s": timeout_s,
            "stale_events": b.stale_events,
        }
        level, text = DiagLevel.OK, "ok"
        if b.age_ns is None:
            level, text = DiagLevel.WARN, "no balance command received"
        if b.stale:
            level = DiagLevel.WARN
            text = f"balance command {age_s:.3f} s old (> {timeout_s:g} s): holding theta = 0"
        waited_s = b.waited_s(time.monotonic())
        if self._wait_reported and waited_s is not None:
            level = DiagLevel.WARN
            text = (
                f"waiting {waited_s:.3f} s (wall) for the balance command stamped "
                f"{self._pending[0][0] * 1e-9:.6f} s"
            )
            values["waited_s"] = waited_s
        return make_status(names.DIAG_WBC_HIGH_LEVEL, level, text, values, self.model.robot)

    def _input_status(self) -> Any:
        """``wip_wbc: input``: WARN while inputs are rejected or a state topic has more than one
        publisher; every cause's count."""
        extra = [
            f"{n} publishers on {self._state_gates[key].what}"
            for key, sub in self._state_subs.items()
            if (n := sub.get_publisher_count()) > 1
        ]
        return input_status(names.DIAG_WBC_INPUT, self.inputs.report(extra), self.model.robot)

    def _target_status(self) -> Any:
        """``wip_wbc: hand targets``: WARN while a hand's current target is limited."""
        values: dict[str, object] = {"limited_targets": self.targets.limited_count}
        limited = []
        for ee, limitation in self.targets.current.items():
            values[f"{ee}_limited"] = limitation is not None
            if limitation is not None:
                values[f"{ee}_requested_offset_m"] = limitation.requested_offset_m
                values[f"{ee}_admitted_offset_m"] = limitation.admitted_offset_m
                limited.append(limitation.message)
        level = DiagLevel.WARN if limited else DiagLevel.OK
        return make_status(
            names.DIAG_WBC_TARGETS, level, "; ".join(limited) or "ok", values, self.model.robot
        )

    def _publish_markers(self, stamp_ns: int, est: Any, com_in_frame0: np.ndarray | None) -> None:
        """COM (when the controller evaluated it) and hand targets as spheres in ``odom``."""
        from visualization_msgs.msg import Marker, MarkerArray
        from wip_msgs_py.conversions import make_header

        T0 = _yaw_transform(est.x0, est.y0, self.model.wheel_radius, est.psi)
        points = [] if com_in_frame0 is None else [("com", com_in_frame0, (0.0, 0.3, 1.0))]
        for ee in self.model.end_effectors:
            points.append((f"{ee}_target", self.controller.hand_target(ee)[:3, 3], (1.0, 0.2, 0.2)))
        msg = MarkerArray()
        for i, (ns, p, rgb) in enumerate(points):
            m = Marker(header=make_header(stamp_ns, names.ODOM_FRAME), ns=ns, id=i)
            m.type, m.action = Marker.SPHERE, Marker.ADD
            pw = T0[:3, :3] @ np.asarray(p) + T0[:3, 3]
            m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in pw)
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = 0.05
            m.color.r, m.color.g, m.color.b, m.color.a = (*rgb, 1.0)
            msg.markers.append(m)
        self._marker_pub.publish(msg)

    def _on_timer(self) -> None:
        """Balance-wait timeout, the stale-state watchdog, and rejections the ticks did not
        report (no tick runs while every state is rejected)."""
        if self._pending:
            self._process()
        if self.inputs.pending and time.monotonic() - self._last_diag_wall > INPUT_REPORT_PERIOD_S:
            self._diag_pub.publish(
                make_array(self._now_ns(), [self._input_status(), self._target_status()])
            )
            self._last_diag_wall = time.monotonic()
        waited_s = self.balance.waited_s(time.monotonic())
        timeout_s = self.balance.timeout_ns * 1e-9
        if (
            waited_s is not None
            and self._pending
            and not self._wait_reported
            and waited_s > timeout_s
        ):
            self._wait_reported = True
            stamp_ns = self._pending[0][0]
            self.get_logger().warning(
                f"waiting longer than {timeout_s:g} s (wall) for the "
                f"balance command stamped {stamp_ns * 1e-9:.6f} s"
            )
            self._publish_diagnostics(stamp_ns)
        if self._last_state_ns is None or self._stale_reported:
            return
        now_ns = self._now_ns()
        if now_ns - self._last_state_ns > self._stale_ns:
            self._stale_reported = True
            self._publish_diagnostics(
                now_ns, force_level=DiagLevel.ERROR, message="no fresh state: output stopped"
            )


def main(args: list[str] | None = None) -> None:
    """Run the WBC node until SIGINT / SIGTERM."""
    _parse_cli(user_args(args))
    run_node(WbcNode, args)


if __name__ == "__main__":
    main()
