"""ROS 2 node around the DDP planner (section III-A, eq. 6).

Subscribes ``/goal_pose`` (PoseStamped in ``odom``, yaw only) and ``/wip/com_state``.  Goals may
come at any time, while the robot stands or drives to an earlier goal: each valid goal is
accepted at once and planned in a worker thread, so the node keeps taking messages while DDP runs
and a burst keeps only its latest goal (a solve for a goal superseded meanwhile stops at its next
DDP iteration).  The new plan starts at a **start stamp** T_s in the
future: the first multiple of ``ddp.dt_s`` at or after the goal's reference time (its sim-time
stamp, else the newest com state's stamp) plus ``plan_lead_s`` (counted from the newest com
state when that start has passed: the announcement must reach the tracker before the loop gets
there); ``/wip/plan_pending``
(std_msgs/Header, latched) announces T_s the moment the goal is accepted.  The start state is

* measured, with ``start_wait_s`` > 0 (lockstep): the worker waits for the com state stamped T_s
  (``tvlqr_node`` / ``mpc_node`` hold their answer to it until the plan is in, so the loop waits)
  and plans from it;
* predicted, with ``start_wait_s`` = 0 (realtime): the deviation from the current plan's nominal
  (``wip_planner.replanning.predict_start``) carried from the reference state to T_s.

A plan is published only while its start is ahead of the newest com state (measured: not
passed; a plan from rest, made before any com state, by the same rules once one came); otherwise
it is planned again for a later start, at most ``MAX_LATE_ATTEMPTS`` times
(:mod:`wip_planner.scheduler`, the worker).
Predicted starts use a lead of at least 1.5 times the last plan's latency (sim time from its
reference state to its publication), so on a slow machine plans start later but on time.  The
tracker takes the plan over at T_s, so the hand-over is continuous
(``wip_tvlqr.tvlqr.PlanSchedule``).  A goal superseded by a newer one before its plan is published
is dropped and counted: one log line per burst, the counts on ``/diagnostics`` (and in the next
plan's line).

Published: latched ``/wip/plan`` (JointTrajectory over the virtual joints ``x, psi, theta, x0,
y0``, or ``x, theta`` planar; stamp = T_s, the plan's t = 0) and latched ``/wip/plan_path``
(nav_msgs/Path of the axle midpoint); ``/diagnostics``: solve time, iterations, cost, the goal,
start, lead, latency and the goal counts.  A non-finite goal, a goal in another frame, a goal
whose orientation is not a rotation about z (tilt above ``goal_max_tilt_rad``), a goal beyond
``ddp.max_goal_distance_m`` or a plan that fails (``PlanningError`` / ``NotConverged``) is
rejected with one log line per burst of each cause and counted per cause on the input status of
``/diagnostics`` (WARN while inputs are being rejected); the old plan stays.

Stamps are inputs too (:mod:`wip_msgs_py.stamps`, judged on the node clock): a goal, com state or
replan request stamped with the other clock (a wall-clock stamp while the node runs on sim time:
start the sender, e.g. RViz, with ``use_sim_time:=true``) or more than
``stamp_future_tolerance_s`` ahead is rejected, a com state going backwards too; a goal stamped 0
means now.

Replan requests (extension of the interface contract): ``/wip/replan_request``
(std_msgs/Header, reliable, volatile, depth 5; published by ``tvlqr_node`` when the state has left
the certified funnel).  The header's stamp names the com state to plan from (the last
``replan_history`` com states are kept; else the newest); the goal is the goal of the last plan,
and the plan is made like a goal's (start T_s after that state).  A request before any goal, or
one whose plan fails, is rejected with a diagnostics entry (the old plan stays); one that comes
while a goal is being planned is dropped (that plan replaces the old one anyway).

The model parameters come from ``model_file`` (default ``wip_model.yaml`` in the config
directory, the one file the planner, TVLQR and MPC nodes share); ``wip.*`` parameters override it.
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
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
from wip_msgs_py.geometry import tilt_of_wxyz, yaw_of_wxyz
from wip_msgs_py.node_cli import (
    declare_dataclass,
    declare_dataclass_from_file,
    node_arg_parser,
    user_args,
)
from wip_msgs_py.qos import qos_for, stream_overriding_options
from wip_msgs_py.rejections import InputGuard
from wip_msgs_py.stamps import (
    StampGate,
    is_wall_clock,
)
from wip_msgs_py.sync_ros import FreshClock, declare_stamp_rules, run_node, wall_timer
from wip_msgs_py.validation import InvalidInputError

from wip_msgs_py import conversions as cv
from wip_msgs_py import names
from wip_planner.ddp import PlanningError
from wip_planner.params import MODEL_FILE_PARAMETER, wip_parameters_from_file
from wip_planner.plan_values import com_state_to_model, plan_to_wip_plan
from wip_planner.planner import DdpPlanner, Plan, PlannerSettings
from wip_planner.replanning import goal_state
from wip_planner.scheduler import PlanScheduler, Request


class PlannerNode(Node):
    """Plans every accepted goal in a worker thread; see the module docstring."""

    def __init__(self, **node_kwargs: Any) -> None:
        """``node_kwargs`` go to ``rclpy.node.Node`` (e.g. ``context``, ``parameter_overrides``)."""
        super().__init__(names.PLANNER_NODE, **node_kwargs)
        self.planar = bool(self.declare_parameter("planar", False).value)
        self.frame_id = str(self.declare_parameter("frame_id", names.ODOM_FRAME).value)
        params = declare_dataclass_from_file(
            self, "wip", MODEL_FILE_PARAMETER, wip_parameters_from_file
        )
        settings = PlannerSettings(**declare_dataclass(self, "ddp", PlannerSettings()))
        history = int(self.declare_parameter("replan_history", 50).value)
        self.lead_s = self._float_parameter(
            "plan_lead_s", 1.5, "sim time from a goal to the start of its plan [s]"
        )
        self.start_wait_s = self._float_parameter(
            "start_wait_s",
            0.0,
            "lockstep: wall seconds to wait for the com state at the plan's start and plan from "
            "it (0: plan at once from the state predicted there, realtime)",
        )
        self.max_tilt_rad = self._float_parameter(
            "goal_max_tilt_rad",
            0.01,
            "largest tilt of a goal's orientation from a rotation about z [rad]",
        )
        self.nice = int(
            self.declare_parameter(
                "planning_nice",
                5,
                ParameterDescriptor(
                    description="niceness added to the planning thread (Linux), so that DDP "
                    "yields the CPU to the control loop; 0: unchanged"
                ),
            ).value
        )
        if self.nice < 0:
            raise ValueError(f"planning_nice must be >= 0, got {self.nice}")
        self.planner = DdpPlanner(params, settings, planar=self.planar)
        self._plan_count = 0
        self._replan_count = 0
        self.inputs = InputGuard(declare_stamp_rules(self), self.get_logger().warning)
        """Stamp gates, per-cause rejection counts and the input status."""
        self._inputs_lock = threading.Lock()  # the executor and the worker both reject
        self._goal_gate = self.inputs.gate(
            names.GOAL_POSE.lstrip("/"), zero_means_now=True, monotonic=False
        )
        self._com_gate = self.inputs.gate(names.COM_STATE.lstrip("/"))
        self._replan_gate = self.inputs.gate(names.REPLAN_REQUEST.lstrip("/"), monotonic=False)
        self._fresh_clock = FreshClock(self)
        self.counts = {"goals_received": 0, "goals_accepted": 0, "goals_superseded": 0}
        """Goal counts since the start (on ``/diagnostics`` with the scheduler's)."""
        self._superseded_since_plan = 0
        self.max_latency_s = 0.0
        """Longest wall time from accepting a goal to publishing its plan [s]."""
        self._pub_plan = self.create_publisher(JointTrajectory, names.PLAN, qos_for(names.PLAN))
        self._pub_path = self.create_publisher(Path, names.PLAN_PATH, qos_for(names.PLAN_PATH))
        self._pub_pending = self.create_publisher(
            Header, names.PLAN_PENDING, qos_for(names.PLAN_PENDING)
        )
        self._pub_diag = self.create_publisher(
            DiagnosticArray, names.DIAGNOSTICS, qos_for(names.DIAGNOSTICS)
        )
        self._input_reporter = InputStatusReporter(
            self.inputs, names.DIAG_PLANNER_INPUT, self._publish_diag
        )
        wall_timer(self, INPUT_REPORT_PERIOD_S, self._report_inputs)
        self.create_subscription(
            PoseStamped, names.GOAL_POSE, self._on_goal, qos_for(names.GOAL_POSE)
        )
        self.create_subscription(
            JointState,
            names.COM_STATE,
            self._on_com_state,
            qos_for(names.COM_STATE),
            qos_overriding_options=stream_overriding_options(names.COM_STATE),
        )
        self.create_subscription(
            Header, names.REPLAN_REQUEST, self._on_replan, qos_for(names.REPLAN_REQUEST)
        )
        self.scheduler = PlanScheduler(
            self.planner, self, self.lead_s, self.start_wait_s, history, self.nice
        )
        """The worker: plans each accepted request (:mod:`wip_planner.scheduler`)."""
        self.get_logger().info(
            f"planner ready ({'planar' if self.planar else '3-D'} model, "
            f"{settings.n_knots} knots of {settings.dt_s} s; plans start {self.lead_s} s after "
            f"their goal, from the {'measured' if self.start_wait_s > 0 else 'predicted'} state)"
        )

    def _float_parameter(self, name: str, default: float, description: str) -> float:
        value = float(
            self.declare_parameter(
                name, default, ParameterDescriptor(description=description)
            ).value
        )
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{name} must be finite and >= 0, got {value}")
        return value

    # ------------------------------------------------------------------ inputs (executor)
    def _on_com_state(self, msg: JointState) -> None:
        try:
            com = cv.com_state_from_msg(msg)
        except InvalidInputError as exc:
            self._rejected(f"{self._com_gate.what}: {exc.fault}", exc.detail)
            return
        if self._admit(self._com_gate, com.stamp_ns) is None:
            return
        self.scheduler.on_com_state(com)

    def _admit(self, gate: StampGate, stamp_ns: int) -> int | None:
        """The stamp to use under the stamp rules on the node clock, or None (rejected:
        counted, logged, reported)."""
        with self._inputs_lock:
            stamp = self.inputs.admit(gate, stamp_ns, self._fresh_clock.now_ns())
            if stamp is None:
                self._input_reporter.rejected()
        return stamp

    def _rejected(self, cause: str, detail: str) -> None:
        """Count and log one rejection (the first of a burst is reported at once); the executor
        (inputs) and the worker (superseded goals, failed plans) both call it."""
        with self._inputs_lock:
            self.inputs.reject(cause, detail)
            self._input_reporter.rejected()

    def _report_inputs(self) -> None:
        with self._inputs_lock:
            self._input_reporter.on_timer()

    def _publish_diag(self, status: Any) -> None:
        com = self.scheduler.com
        stamp = com.stamp_ns if com is not None else self.get_clock().now().nanoseconds
        self._pub_diag.publish(make_array(stamp, [status]))

    def _on_goal(self, msg: PoseStamped) -> None:
        self.counts["goals_received"] += 1
        try:
            goal = cv.pose_from_msg(msg, expected_frame=self.frame_id)
        except InvalidInputError as exc:
            self._rejected(f"{self._goal_gate.what}: {exc.fault}", f"{exc} (old plan kept)")
            return
        if self._admit(self._goal_gate, goal.stamp_ns) is None:
            return
        what = self._goal_gate.what
        px, py = float(goal.position_m[0]), float(goal.position_m[1])
        tilt = tilt_of_wxyz(goal.orientation_wxyz)
        if tilt > self.max_tilt_rad:
            self._rejected(
                f"{what}: not_yaw_only",
                f"goal ({px:.3f}, {py:.3f}) has an orientation tilted {tilt:.4f} rad from a "
                f"rotation about z (goal_max_tilt_rad {self.max_tilt_rad}); old plan kept",
            )
            return
        yaw = yaw_of_wxyz(goal.orientation_wxyz)
        com = self.scheduler.com
        if com is not None:
            X = com_state_to_model(com, self.planar)
            try:
                self.planner.check_goal(X, goal_state(self.planner, X, (px, py, yaw)))
            except PlanningError as exc:
                text = f"goal ({px:.3f}, {py:.3f}): {exc} (old plan kept)"
                self._rejected(f"{what}: no_plan", text)
                return
        stamp = goal.stamp_ns
        sim_stamp = stamp if stamp > 0 and not is_wall_clock(stamp) else None
        self.counts["goals_accepted"] += 1
        self.scheduler.submit((px, py, yaw), "goal", sim_stamp, self._now_ns())

    def _on_replan(self, msg: Header) -> None:
        """Replan request: plan from the com state stamped ``msg.stamp`` (else the newest)."""
        stamp = cv.time_msg_to_ns(msg.stamp)
        if self._admit(self._replan_gate, stamp) is None:
            return
        what = self._replan_gate.what
        goal = self.scheduler.goal
        if goal is None:
            self._rejected(f"{what}: no_goal", f"stamped {stamp} ns: no goal yet")
            return
        if self.scheduler.com is None:
            self._rejected(f"{what}: no_com_state", f"stamped {stamp} ns: no com state yet")
            return
        if self.scheduler.goal_in_progress():
            self.get_logger().info(
                f"replan request (stamp {stamp} ns) dropped: a new goal is being planned"
            )
            return
        self._replan_count += 1
        self.get_logger().warn(
            f"replan request {self._replan_count} (stamp {stamp} ns): planning from the com "
            f"state stamped {stamp} ns to goal ({goal[0]:.3f}, {goal[1]:.3f})"
        )
        self.scheduler.submit(goal, "replan", stamp, self._now_ns())

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # ------------------------------------------------------------------ scheduler hooks
    def publish_pending(self, start_ns: int) -> None:
        """:class:`PlannerHooks`: ``/wip/plan_pending`` (0: none coming)."""
        self._pub_pending.publish(cv.make_header(start_ns, self.frame_id))

    def warn(self, text: str) -> None:
        """:class:`PlannerHooks`: a warning line."""
        self.get_logger().warn(text)

    def error(self, text: str) -> None:
        """:class:`PlannerHooks`: an error line."""
        self.get_logger().error(text)

    def superseded(self, req: Request) -> None:
        """:class:`PlannerHooks`: counted and reported as a rejected goal."""
        self.counts["goals_superseded"] += 1
        self._superseded_since_plan += 1
        px, py, yaw = req.goal
        self._rejected(
            f"{self._goal_gate.what}: superseded",
            f"goal ({px:.3f}, {py:.3f}, yaw {yaw:.3f}) replaced by a newer goal before its plan "
            "was published (the latest goal wins)",
        )

    def failed(self, req: Request, exc: PlanningError) -> None:
        """:class:`PlannerHooks`: rejected (the old plan stays), ERROR on ``/diagnostics``."""
        px, py, yaw = req.goal
        what = self._goal_gate.what if req.reason == "goal" else self._replan_gate.what
        self._rejected(
            f"{what}: no_plan", f"goal ({px:.3f}, {py:.3f}, yaw {yaw:.3f}): old plan kept: {exc}"
        )
        self._publish_diag(
            make_status(
                names.DIAG_PLANNER,
                DiagLevel.ERROR,
                f"{type(exc).__name__}: {exc}",
                {"iterations": len(exc.log), "plans": self._plan_count, "reason": req.reason},
            )
        )

    def publish_plan(self, req: Request, plan: Plan, how: str, late_ns: int) -> None:
        """:class:`PlannerHooks`: ``/wip/plan``, ``/wip/plan_path``, the diagnostics and a
        line (the scheduler's lock held)."""
        px, py, yaw = req.goal
        stamp_ns = req.start_ns
        late_s = late_ns * 1e-9
        self._plan_count += 1
        wip_plan = plan_to_wip_plan(plan, stamp_ns, self.frame_id)
        self._pub_plan.publish(cv.plan_to_msg(wip_plan))
        self._pub_path.publish(cv.plan_path_msg(wip_plan))
        latency_s = time.monotonic() - req.received_s
        self.max_latency_s = max(self.max_latency_s, latency_s)
        superseded, self._superseded_since_plan = self._superseded_since_plan, 0
        lead_s = (stamp_ns - req.reference_ns) * 1e-9 if req.reference_ns is not None else 0.0
        self._publish_diag(
            make_status(
                names.DIAG_PLANNER,
                DiagLevel.OK if late_s <= 0.0 else DiagLevel.WARN,
                "plan published" if req.reason == "goal" else "replan published",
                {
                    "solve_time_ms": plan.solve_time_s * 1e3,
                    "iterations": plan.iterations,
                    "cost": plan.cost,
                    "goal_x": px,
                    "goal_y": py,
                    "goal_yaw": yaw,
                    "plans": self._plan_count,
                    "replans": self._replan_count,
                    "reason": req.reason,
                    "start_s": stamp_ns * 1e-9,
                    "start_state": how,
                    "lead_s": lead_s,
                    "late_s": max(late_s, 0.0),
                    "latency_s": latency_s,
                    "max_latency_s": self.max_latency_s,
                    "superseded_since_last_plan": superseded,
                    **self.counts,
                    **self.scheduler.counts,
                },
            )
        )
        more = f"; {superseded} goal(s) superseded since the last plan" if superseded else ""
        self.get_logger().info(
            f"plan {self._plan_count} ({req.reason}): goal ({px:.3f}, {py:.3f}, yaw {yaw:.3f}) "
            f"from the {how} state at t = {stamp_ns * 1e-9:.3f} s, {lead_s:.3f} s after its "
            f"reference; {plan.solve_time_s * 1e3:.1f} ms, {plan.iterations} iterations, cost "
            f"{plan.cost:.4g}, {latency_s:.3f} s after the goal{more}"
        )

    def destroy_node(self) -> None:
        """Stop the worker (a DDP solve in progress finishes first, up to 10 s)."""
        self.scheduler.close()
        super().destroy_node()


def _parse_cli(argv: list[str]) -> argparse.Namespace:
    parser = node_arg_parser(
        "planner_node",
        __doc__,
        "ROS parameters: planar, frame_id, model_file (wip.* defaults, config/"
        "wip_model.yaml), wip.* (WipParameters), ddp.* (PlannerSettings), replan_history, "
        "plan_lead_s, start_wait_s, goal_max_tilt_rad, planning_nice; load them with --ros-args "
        "--params-file config/planner.yaml.  Answers /wip/replan_request (std_msgs/Header) by "
        "planning from the com state with that stamp to the current goal.",
    )
    return parser.parse_args(argv[1:])


def main(args: list[str] | None = None) -> None:
    """Run the planner node until SIGINT / SIGTERM."""
    _parse_cli(user_args(args))
    run_node(PlannerNode, args)


if __name__ == "__main__":
    main()
