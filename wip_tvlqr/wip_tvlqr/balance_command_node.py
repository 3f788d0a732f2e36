"""The common node body of the high level (``tvlqr_node`` and ``mpc_node``): plan in, com state
in, balance command out (see :mod:`wip_tvlqr.tvlqr_node` for the topics, the plan hand-over, the
stamp rules and the diagnostics), and the nodes' command line.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory
from wip_msgs_py.diagnostics import (
    INPUT_REPORT_PERIOD_S,
    DiagLevel,
    InputStatusReporter,
    make_array,
    make_status,
)
from wip_msgs_py.node_cli import declare_dataclass, declare_dataclass_from_file, node_arg_parser
from wip_msgs_py.qos import qos_for, stream_overriding_options
from wip_msgs_py.rejections import InputGuard
from wip_msgs_py.simtime import seconds_to_ns
from wip_msgs_py.stamps import (
    StampGate,
)
from wip_msgs_py.sync_ros import (
    FreshClock,
    declare_realtime_priority,
    declare_stamp_rules,
    wall_timer,
)
from wip_msgs_py.validation import InvalidInputError
from wip_msgs_py.values import BalanceCommand, ComState
from wip_planner.model import WipModel
from wip_planner.params import MODEL_FILE_PARAMETER, wip_parameters_from_file
from wip_planner.plan_values import com_state_to_model
from wip_planner.planner import Plan

from wip_msgs_py import conversions as cv
from wip_msgs_py import names
from wip_tvlqr.tvlqr import (
    BalanceTracker,
    Handover,
    PlanSchedule,
    Policy,
    TvlqrSettings,
)

DEFAULT_PLAN_MAX_LEAD_S = 10.0
"""How far ahead a plan may start [s]: beyond the planner's ``plan_lead_s`` (1.5 s) with room."""


class BalanceCommandNode(Node):
    """Common node body of the TVLQR and MPC nodes: plan in, com state in, balance command out.

    Subclasses implement ``make_policy(plan) -> policy(t, X) -> u``.
    """

    diag_name = names.DIAG_TVLQR
    diag_input_name = names.DIAG_TVLQR_INPUT

    def __init__(self, node_name: str, default_period_s: float, **node_kwargs: Any) -> None:
        super().__init__(node_name, **node_kwargs)
        declare_realtime_priority(self)
        self.planar = bool(self.declare_parameter("planar", False).value)
        period = float(self.declare_parameter("control_period_s", default_period_s).value)
        self.diag_period_s = float(self.declare_parameter("diagnostics_period_s", 1.0).value)
        if not period > 0.0:
            raise ValueError(f"control_period_s must be > 0, got {period}")
        self.period_ns = round(period * 1e9)
        params = declare_dataclass_from_file(
            self, "wip", MODEL_FILE_PARAMETER, wip_parameters_from_file
        )
        self.model = WipModel(params, planar=self.planar)
        self.tvlqr_settings = TvlqrSettings(**declare_dataclass(self, "tvlqr", TvlqrSettings()))
        Q, _, R = self.tvlqr_settings.weights_for(self.model)
        self.tracker = BalanceTracker(self.model, Q, R, self.tvlqr_settings.u_max_for(self.model))
        self.schedule = PlanSchedule(self.tracker)
        self.plan_wait_s = float(
            self.declare_parameter(
                "plan_wait_s",
                0.0,
                ParameterDescriptor(
                    description="lockstep: wall seconds to hold the answer to the state at an "
                    "announced plan's start until the plan arrives (0: never hold, realtime)"
                ),
            ).value
        )
        if not self.plan_wait_s >= 0.0:
            raise ValueError(f"plan_wait_s must be >= 0, got {self.plan_wait_s}")
        self._pending_ns: int | None = None  # announced start of a plan being computed
        self._held: ComState | None = None  # the state held back for it
        self._hold_timer: Timer | None = None
        if self.plan_wait_s > 0.0:
            self._hold_timer = wall_timer(self, self.plan_wait_s, self._on_hold_timeout)
            self._hold_timer.cancel()
        self._handover: Handover | None = None
        self._handovers = 0
        self._last_answered_ns: int | None = None
        self._last_period: int | None = None
        self._last_diag_ns: int | None = None
        self._answered = 0
        self.inputs = InputGuard(declare_stamp_rules(self), self.get_logger().warning)
        """Stamp gates, per-cause rejection counts and the input status."""
        self._com_gate = self.inputs.gate(names.COM_STATE.lstrip("/"))
        plan_max_lead_s = float(
            self.declare_parameter(
                "plan_max_lead_s",
                DEFAULT_PLAN_MAX_LEAD_S,
                ParameterDescriptor(
                    description=(
                        "how far ahead of this node's clock a plan may start [s] (a plan's "
                        "stamp is its start, in the future by design)"
                    )
                ),
            ).value
        )
        if not plan_max_lead_s >= 0.0:
            raise ValueError(f"plan_max_lead_s must be >= 0, got {plan_max_lead_s}")
        self._plan_gate = self.inputs.gate(
            names.PLAN.lstrip("/"),
            monotonic=False,
            future_tolerance_ns=max(
                seconds_to_ns(plan_max_lead_s), self.inputs.rules.future_tolerance_ns
            ),
        )
        self._fresh_clock = FreshClock(self)
        self._pub_cmd = self.create_publisher(
            JointTrajectory, names.BALANCE_COMMAND, qos_for(names.BALANCE_COMMAND)
        )
        self._pub_diag = self.create_publisher(
            DiagnosticArray, names.DIAGNOSTICS, qos_for(names.DIAGNOSTICS)
        )
        self._input_reporter = InputStatusReporter(
            self.inputs, self.diag_input_name, self._publish_status
        )
        wall_timer(self, INPUT_REPORT_PERIOD_S, self._input_reporter.on_timer)
        self.create_subscription(JointTrajectory, names.PLAN, self._on_plan, qos_for(names.PLAN))
        self.create_subscription(
            Header, names.PLAN_PENDING, self._on_plan_pending, qos_for(names.PLAN_PENDING)
        )
        self.create_subscription(
            JointState,
            names.COM_STATE,
            self._on_com_state,
            qos_for(names.COM_STATE),
            qos_overriding_options=stream_overriding_options(names.COM_STATE),
        )

    @property
    def has_plan(self) -> bool:
        """A plan is followed, or received and waiting for its start."""
        return self.tracker.has_plan or self.schedule.next_stamp_ns is not None

    # ------------------------------------------------------------------ to override
    def make_policy(self, plan: Plan) -> Policy:
        """The plan-tracking policy (t since plan start [s], X) -> u."""
        raise NotImplementedError

    def extra_diag_values(self) -> dict[str, Any]:
        """Controller-specific diagnostics values."""
        return {}

    # ------------------------------------------------------------------ inputs
    def _now_ns(self) -> int:
        return self._fresh_clock.now_ns()

    def _rejected(self, cause: str, detail: str) -> None:
        """Count and log one rejection (the first of a burst is reported at once)."""
        self.inputs.reject(cause, detail)
        self._input_reporter.rejected()

    def _admit(self, gate: StampGate, stamp_ns: int) -> bool:
        """The stamp rules on the node clock (a rejection is counted, logged and reported)."""
        if self.inputs.admit(gate, stamp_ns, self._now_ns()) is not None:
            return True
        self._input_reporter.rejected()
        return False

    def _publish_status(self, status: DiagnosticStatus) -> None:
        self._pub_diag.publish(make_array(self._now_ns(), [status]))

    def _on_plan(self, msg: JointTrajectory) -> None:
        stamp = cv.time_msg_to_ns(msg.header.stamp)
        if not self._admit(self._plan_gate, stamp):
            return
        try:
            wplan = cv.plan_from_msg(msg)
            if wplan.planar != self.planar:
                raise InvalidInputError(
                    f"plan is {'planar' if wplan.planar else '3-D'}, node is "
                    f"{'planar' if self.planar else '3-D'}"
                )
            dt = np.diff(wplan.times_s)
            if dt.size == 0 or not np.allclose(dt, dt[0], rtol=1e-6, atol=1e-9):
                raise InvalidInputError("plan samples must be uniformly spaced (>= 2 samples)")
            if abs(wplan.times_s[0]) > 1e-9:
                raise InvalidInputError("plan must start at time_from_start 0")
        except InvalidInputError as exc:
            self._rejected(f"{self._plan_gate.what}: {exc.fault}", f"{exc} (previous plan kept)")
            return
        nu = self.model.nu
        plan = Plan(
            times_s=np.asarray(wplan.times_s, dtype=float),
            X=np.asarray(wplan.states, dtype=float),
            U=np.asarray(wplan.controls, dtype=float)[:-1],
            K_ddp=np.zeros((len(wplan) - 1, nu, self.model.nx + nu)),
            cost=float("nan"),
            iterations=0,
            planar=self.planar,
        )
        self.schedule.offer(plan, wplan.stamp_ns, self.make_policy(plan))
        last = self._last_answered_ns
        when = (
            f"starts {(wplan.stamp_ns - last) * 1e-9:.3f} s after the last state answered"
            if last is not None and wplan.stamp_ns > last
            else "taken over at the next state"
        )
        self.get_logger().info(
            f"plan received: {len(wplan)} samples, t_f {plan.times_s[-1]:.2f} s, "
            f"stamp {wplan.stamp_ns} ns ({when})"
        )
        if self._pending_ns is not None and wplan.stamp_ns >= self._pending_ns:
            self._pending_ns = None
        self._answer_held()

    def _on_plan_pending(self, msg: Header) -> None:
        """A plan starting at ``msg.stamp`` is being computed (stamp 0: none is)."""
        stamp = cv.time_msg_to_ns(msg.stamp)
        next_ns = self.schedule.next_stamp_ns
        received = next_ns is not None and next_ns >= stamp
        self._pending_ns = None if stamp == 0 or received else stamp
        held = self._held
        if held is not None and (self._pending_ns is None or held.stamp_ns < self._pending_ns):
            self._answer_held()  # no longer waited for

    def _answer_held(self) -> None:
        """Answer the held state (if any) now that its plan came or is no longer awaited."""
        held, self._held = self._held, None
        if self._hold_timer is not None:
            self._hold_timer.cancel()
        if held is not None:
            self._answer(held)

    def _on_hold_timeout(self) -> None:
        if self._held is not None:
            self.get_logger().warn(
                f"the plan announced for t = {(self._pending_ns or 0) * 1e-9:.3f} s did not come "
                f"within plan_wait_s {self.plan_wait_s} s: answering with the current plan"
            )
            self._pending_ns = None
        self._answer_held()

    def plan_installed(self, plan: Plan, stamp_ns: int) -> None:
        """Hook: called once a new plan's policy is followed (at its start stamp)."""

    def command_sent(self, stamp_ns: int, t_plan_s: float, X: np.ndarray, mode: str) -> None:
        """Hook: called after each balance command (for the com state stamped ``stamp_ns``)."""

    def _on_com_state(self, msg: JointState) -> None:
        try:
            com = cv.com_state_from_msg(msg)
        except InvalidInputError as exc:
            self._rejected(f"{self._com_gate.what}: {exc.fault}", exc.detail)
            return
        if not self._admit(self._com_gate, com.stamp_ns):
            return
        period = com.stamp_ns // self.period_ns
        if self._last_period is not None and period <= self._last_period:
            return
        self._last_period = period
        if self._held is not None:
            # a newer period while holding: the loop does not wait for us (not lockstep)
            self._answer_held()
        elif (
            self._hold_timer is not None
            and self._pending_ns is not None
            and com.stamp_ns >= self._pending_ns
        ):
            self._held = com  # lockstep: the loop waits here until the plan is in
            self._hold_timer.reset()
            return
        self._answer(com)

    def _answer(self, com: ComState) -> None:
        """Publish the balance command for ``com`` (along the schedule's plan)."""
        X = com_state_to_model(com, self.planar)
        u, mode, t_plan, handover = self.schedule.control(com.stamp_ns, X)
        self._last_answered_ns = com.stamp_ns
        if handover is not None:
            self._report_handover(handover)
        if not np.all(np.isfinite(u)):
            self._rejected(
                f"{self._com_gate.what}: no_finite_command",
                f"the controller returned {u} for the state stamped {com.stamp_ns} ns; not "
                "published",
            )
            return
        theta_i = self.model.index("theta")
        theta_dot_i = self.model.index("theta_dot")
        cmd = BalanceCommand(
            stamp_ns=com.stamp_ns,
            theta_rad=float(X[theta_i]),
            theta_dot_rad_s=float(X[theta_dot_i]),
            theta_ddot_rad_s2=float(u[0]),
            tau0_nm=0.0 if self.planar else float(u[1]),
        )
        self._pub_cmd.publish(cv.balance_command_to_msg(cmd))
        self._answered += 1
        self.command_sent(com.stamp_ns, t_plan, X, mode)
        due = self._last_diag_ns is None or (
            com.stamp_ns - self._last_diag_ns >= round(self.diag_period_s * 1e9)
        )
        if due:
            self._last_diag_ns = com.stamp_ns
            values: dict[str, Any] = {
                "mode": mode,
                "t_plan_s": t_plan,
                "answered": self._answered,
                "theta_ddot": float(u[0]),
                "handovers": self._handovers,
            }
            values.update(self._handover_values())
            values.update(self.extra_diag_values())
            self._pub_diag.publish(
                make_array(com.stamp_ns, [make_status(self.diag_name, DiagLevel.OK, mode, values)])
            )

    def _handover_values(self) -> dict[str, Any]:
        """The last plan switch's figures (``handover_*`` diagnostics values)."""
        h = self._handover
        if h is None:
            return {}
        th = self.model.index("theta")
        values: dict[str, Any] = {
            "handover_stamp_s": h.stamp_ns * 1e-9,
            "handover_late_s": h.late_s,
            "handover_theta_ddot_jump": float(h.command_jump[0]),
            "handover_theta_ref_jump": float(h.reference_jump[th]),
        }
        if not self.planar:
            values["handover_tau0_jump"] = float(h.command_jump[1])
            values["handover_position_ref_jump_m"] = float(np.hypot(*h.reference_jump[6:8]))
        return values

    def _report_handover(self, h: Handover) -> None:
        """One log line and (with the next diagnostics) the ``handover_*`` values per switch."""
        self._handover = h
        self._handovers += 1
        v = self._handover_values()
        where = "at its start" if h.late_s == 0.0 else f"{h.late_s:.3f} s after its start (late)"
        tau0 = "" if self.planar else f", tau0 {v['handover_tau0_jump']:+.4g} N m"
        position = "" if self.planar else f", position {v['handover_position_ref_jump_m']:.4g} m"
        self.get_logger().info(
            f"plan stamped {h.plan_stamp_ns} ns taken over at t = {h.stamp_ns * 1e-9:.3f} s, "
            f"{where}: command step theta_ddot {v['handover_theta_ddot_jump']:+.4g} rad/s^2{tau0}; "
            f"reference step theta {v['handover_theta_ref_jump']:+.4g} rad{position}"
        )
        self._last_diag_ns = None  # the next command's diagnostics carry it
        self.plan_installed(self.schedule.plan, h.plan_stamp_ns)  # type: ignore[arg-type]


def parse_cli(prog: str, doc: str, yaml_name: str, argv: list[str]) -> argparse.Namespace:
    """``--help`` for the balance-command nodes (ROS arguments already removed)."""
    parser = node_arg_parser(
        prog,
        doc,
        "ROS parameters: planar, control_period_s, diagnostics_period_s, model_file "
        "(wip.* defaults, config/wip_model.yaml), wip.*, tvlqr.* (and monitor.* for tvlqr_node, "
        f"mpc.* for mpc_node); load them with --ros-args --params-file config/{yaml_name}",
    )
    return parser.parse_args(argv[1:])
