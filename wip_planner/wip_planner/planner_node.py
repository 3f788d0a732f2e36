"""ROS 2 node around the DDP planner (section III-A, eq. 6).

Subscribes ``/goal_pose`` (PoseStamped in ``odom``) and ``/wip/com_state`` (the initial state:
the newest one received).  Stamps are inputs too (:mod:`wip_msgs_py.stamps`, judged on the node
clock): a goal, com state or replan request stamped with the other clock (a wall-clock stamp
while the node runs on sim time: start the sender, e.g. RViz, with ``use_sim_time:=true``) or
more than ``stamp_future_tolerance_s`` ahead is rejected, a com state going backwards too; a
goal stamped 0 means now.  On every valid goal
it plans from the newest com state and publishes latched ``/wip/plan`` (JointTrajectory over the
virtual joints ``x, psi, theta, x0, y0``, or ``x, theta`` planar; stamp = the com state's stamp,
the plan's t = 0) and latched ``/wip/plan_path`` (nav_msgs/Path of the axle midpoint), and reports
solve time, iterations and cost on ``/diagnostics``.  A non-finite goal, a goal in another frame,
a goal beyond ``ddp.max_goal_distance_m`` or a plan that fails (``PlanningError`` /
``NotConverged``) is rejected with one log line per burst of each cause and counted per cause on
the input status of ``/diagnostics`` (WARN while inputs are being rejected); the old plan
stays.

Replan requests (extension of the interface contract): ``/wip/replan_request``
(std_msgs/Header, reliable, volatile, depth 5; published by ``tvlqr_node`` when the state has left
the certified funnel).  The header's stamp names the com state to plan from: the planner keeps the
last ``replan_history`` com states and plans from the one with that stamp (lockstep: the same
state every run), else from the newest one; the goal is the last accepted ``/goal_pose``.  The new
plan is published exactly like a goal's (stamp = the com state's stamp).  A request before any
goal, or one whose plan fails, is rejected with a diagnostics entry (the old plan stays).

The model parameters come from ``model_file`` (default ``wip_model.yaml`` in the config
directory, the one file the planner, TVLQR and MPC nodes share); ``wip.*`` parameters override it.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import deque
from dataclasses import fields
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Pose, PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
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
from wip_msgs_py.node_cli import node_arg_parser
from wip_msgs_py.qos import qos_for
from wip_msgs_py.rejections import InputGuard
from wip_msgs_py.stamps import (
    DEFAULT_FUTURE_TOLERANCE_NS,
    TOLERANCE_DESCRIPTION,
    TOLERANCE_PARAMETER,
    StampGate,
    StampRules,
)
from wip_msgs_py.sync_ros import FreshClock, run_node
from wip_msgs_py.validation import InvalidInputError
from wip_msgs_py.values import ComState, WipPlan

from wip_msgs_py import conversions as cv
from wip_msgs_py import names
from wip_planner.ddp import PlanningError
from wip_planner.params import MODEL_FILE, WipParameters, load_model_file, resolve_model_file
from wip_planner.planner import DdpPlanner, Plan, PlannerSettings


def declare_dataclass(node: Node, prefix: str, default: Any) -> dict[str, Any]:
    """Declare ``<prefix>.<field>`` ROS parameters for a dataclass instance's fields (defaults =
    its values; tuples become double arrays, non-empty tuples of strings string arrays) and return
    ``{field: value}`` as set."""
    out: dict[str, Any] = {}
    for f in fields(default):
        value = getattr(default, f.name)
        is_str = isinstance(value, tuple) and bool(value) and all(isinstance(v, str) for v in value)
        if isinstance(value, tuple):
            value = [str(v) for v in value] if is_str else [float(v) for v in value]
        param = node.declare_parameter(
            f"{prefix}.{f.name}", value, ParameterDescriptor(description=f"{prefix} {f.name}")
        )
        got = param.value
        if isinstance(value, list):
            out[f.name] = tuple(str(v) for v in got) if is_str else tuple(float(v) for v in got)
        else:
            out[f.name] = got
    return out


def declare_model_parameters(node: Node) -> WipParameters:
    """Declare ``model_file`` and ``wip.*``; the file's values are the ``wip.*`` defaults.

    ``model_file`` (default :data:`~wip_planner.params.MODEL_FILE`): absolute path, or a name in
    the config directory; empty: the built-in :class:`WipParameters` defaults.  ``wip.*`` given as
    parameters (params file, overrides) win over the file.
    """
    name = str(
        node.declare_parameter(
            "model_file",
            MODEL_FILE,
            ParameterDescriptor(description="YAML with the simplified model's wip.* parameters"),
        ).value
    )
    base = WipParameters()
    if name:
        path = resolve_model_file(name)
        base = WipParameters.from_dict(load_model_file(path))
        node.get_logger().info(f"model parameters from {path}")
    return WipParameters(**declare_dataclass(node, "wip", base))


def com_state_to_model(com: ComState, planar: bool) -> np.ndarray:
    """The simplified-model state X (planar or 3-D) from a com state of either kind."""
    if planar:
        return np.array([com.x, com.theta, com.x_dot, com.theta_dot])
    return np.array(
        [com.x, com.psi, com.theta, com.x_dot, com.psi_dot, com.theta_dot, com.x0, com.y0]
    )


def plan_to_wip_plan(plan: Plan, stamp_ns: int, frame_id: str) -> WipPlan:
    """Core :class:`Plan` -> :class:`WipPlan` (controls padded with a zero last row)."""
    controls = np.vstack([plan.U, np.zeros((1, plan.U.shape[1]))])
    return WipPlan(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        times_s=plan.times_s,
        states=plan.X,
        controls=controls,
        planar=plan.planar,
    )


def plan_path_msg(plan: Plan, stamp_ns: int, frame_id: str) -> Path:
    """nav_msgs/Path of the axle midpoint (x0, y0, heading psi) at every knot."""
    msg = Path()
    msg.header = cv.make_header(stamp_ns, frame_id)
    for t_s, X in zip(plan.times_s, plan.X, strict=True):
        x0, y0, psi = (X[0], 0.0, 0.0) if plan.planar else (X[6], X[7], X[1])
        pose = PoseStamped()
        pose.header = cv.make_header(stamp_ns + round(float(t_s) * 1e9), frame_id)
        pose.pose = Pose()
        pose.pose.position.x = float(x0)
        pose.pose.position.y = float(y0)
        pose.pose.orientation = cv.wxyz_to_quaternion_msg(
            [math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)]
        )
        msg.poses.append(pose)
    return msg


class PlannerNode(Node):
    """Plans on every goal; see the module docstring."""

    def __init__(self, **node_kwargs: Any) -> None:
        """``node_kwargs`` go to ``rclpy.node.Node`` (e.g. ``context``, ``parameter_overrides``)."""
        super().__init__(names.PLANNER_NODE, **node_kwargs)
        self.planar = bool(self.declare_parameter("planar", False).value)
        self.frame_id = str(self.declare_parameter("frame_id", names.ODOM_FRAME).value)
        params = declare_model_parameters(self)
        settings = PlannerSettings(**declare_dataclass(self, "ddp", PlannerSettings()))
        history = int(self.declare_parameter("replan_history", 50).value)
        self.planner = DdpPlanner(params, settings, planar=self.planar)
        self._com: ComState | None = None
        self._recent: deque[ComState] = deque(maxlen=max(history, 1))
        self._goal: tuple[float, float, float] | None = None
        self._plan_count = 0
        self._replan_count = 0
        tolerance_s = float(
            self.declare_parameter(
                TOLERANCE_PARAMETER,
                DEFAULT_FUTURE_TOLERANCE_NS * 1e-9,
                ParameterDescriptor(description=TOLERANCE_DESCRIPTION),
            ).value
        )
        use_sim_time = bool(self.get_parameter("use_sim_time").value)
        self.inputs = InputGuard(
            StampRules.for_node(use_sim_time, tolerance_s), self.get_logger().warning
        )
        """Stamp gates, per-cause rejection counts and the input status."""
        self._goal_gate = self.inputs.gate(
            names.GOAL_POSE.lstrip("/"), zero_means_now=True, monotonic=False
        )
        self._com_gate = self.inputs.gate(names.COM_STATE.lstrip("/"))
        self._replan_gate = self.inputs.gate(names.REPLAN_REQUEST.lstrip("/"), monotonic=False)
        self._fresh_clock = FreshClock(self)
        self._pub_plan = self.create_publisher(JointTrajectory, names.PLAN, qos_for(names.PLAN))
        self._pub_path = self.create_publisher(Path, names.PLAN_PATH, qos_for(names.PLAN_PATH))
        self._pub_diag = self.create_publisher(
            DiagnosticArray, names.DIAGNOSTICS, qos_for(names.DIAGNOSTICS)
        )
        self._input_reporter = InputStatusReporter(
            self.inputs, names.DIAG_PLANNER_INPUT, self._publish_diag
        )
        self.create_timer(
            INPUT_REPORT_PERIOD_S,
            self._input_reporter.on_timer,
            clock=Clock(clock_type=ClockType.STEADY_TIME),
        )
        self.create_subscription(
            PoseStamped, names.GOAL_POSE, self._on_goal, qos_for(names.GOAL_POSE)
        )
        self.create_subscription(
            JointState, names.COM_STATE, self._on_com_state, qos_for(names.COM_STATE)
        )
        self.create_subscription(
            Header, names.REPLAN_REQUEST, self._on_replan, qos_for(names.REPLAN_REQUEST)
        )
        self.get_logger().info(
            f"planner ready ({'planar' if self.planar else '3-D'} model, "
            f"{settings.n_knots} knots of {settings.dt_s} s)"
        )

    def _on_com_state(self, msg: JointState) -> None:
        try:
            com = cv.com_state_from_msg(msg)
        except InvalidInputError as exc:
            self._rejected(f"{self._com_gate.what}: {exc.fault}", exc.detail)
            return
        if self._admit(self._com_gate, com.stamp_ns) is None:
            return
        self._com = com
        self._recent.append(com)

    def _admit(self, gate: StampGate, stamp_ns: int) -> int | None:
        """The stamp to use under the stamp rules on the node clock, or None (rejected:
        counted, logged, reported)."""
        stamp = self.inputs.admit(gate, stamp_ns, self._fresh_clock.now_ns())
        if stamp is None:
            self._input_reporter.rejected()
        return stamp

    def _rejected(self, cause: str, detail: str) -> None:
        """Count and log one rejection (the first of a burst is reported at once)."""
        self.inputs.reject(cause, detail)
        self._input_reporter.rejected()

    def _publish_diag(self, status: Any) -> None:
        stamp = self._com.stamp_ns if self._com is not None else self.get_clock().now().nanoseconds
        self._pub_diag.publish(make_array(stamp, [status]))

    def _on_goal(self, msg: PoseStamped) -> None:
        try:
            goal = cv.pose_from_msg(msg, expected_frame=self.frame_id)
        except InvalidInputError as exc:
            self._rejected(f"{self._goal_gate.what}: {exc.fault}", f"{exc} (old plan kept)")
            return
        if self._admit(self._goal_gate, goal.stamp_ns) is None:
            return
        w, _, _, z = goal.orientation_wxyz
        yaw = 2.0 * math.atan2(z, w)
        px, py = float(goal.position_m[0]), float(goal.position_m[1])
        if self._plan_to((px, py, yaw), self._com, "goal"):
            self._goal = (px, py, yaw)

    def _on_replan(self, msg: Header) -> None:
        """Replan request: plan from the com state stamped ``msg.stamp`` (else the newest)."""
        stamp = cv.time_msg_to_ns(msg.stamp)
        if self._admit(self._replan_gate, stamp) is None:
            return
        what = self._replan_gate.what
        if self._goal is None:
            self._rejected(f"{what}: no_goal", f"stamped {stamp} ns: no goal yet")
            return
        com = next((c for c in reversed(self._recent) if c.stamp_ns == stamp), self._com)
        if com is None:
            self._rejected(f"{what}: no_com_state", f"stamped {stamp} ns: no com state yet")
            return
        self._replan_count += 1
        self.get_logger().warn(
            f"replan request {self._replan_count} (stamp {stamp} ns): planning from the com "
            f"state stamped {com.stamp_ns} ns to goal ({self._goal[0]:.3f}, {self._goal[1]:.3f})"
        )
        self._plan_to(self._goal, com, "replan")

    def _plan_to(self, goal: tuple[float, float, float], com: ComState | None, reason: str) -> bool:
        """Plan from ``com`` (zeros without one) to ``goal`` = (x, y, yaw); publish; True if ok."""
        px, py, yaw = goal
        if com is not None:
            X_init = com_state_to_model(com, self.planar)
            stamp_ns = com.stamp_ns
        else:
            X_init = np.zeros(self.planner.model.nx)
            stamp_ns = self.get_clock().now().nanoseconds
        if self.planar:
            X_goal = self.planner.goal_state(px)
        else:
            # heading distance x has no weight; aim it at the straight-line distance
            x_goal = X_init[0] + math.hypot(px - X_init[6], py - X_init[7])
            X_goal = self.planner.goal_state(x_goal, py, yaw)
            X_goal[6] = px
        try:
            plan = self.planner.plan(X_init, X_goal)
        except PlanningError as exc:
            what = self._goal_gate.what if reason == "goal" else self._replan_gate.what
            text = f"goal ({px:.3f}, {py:.3f}, yaw {yaw:.3f}): old plan kept: {exc}"
            self._rejected(f"{what}: no_plan", text)
            self._publish_diag(
                make_status(
                    names.DIAG_PLANNER,
                    DiagLevel.ERROR,
                    f"{type(exc).__name__}: {exc}",
                    {"iterations": len(exc.log), "plans": self._plan_count, "reason": reason},
                )
            )
            return False
        self._plan_count += 1
        self._pub_plan.publish(cv.plan_to_msg(plan_to_wip_plan(plan, stamp_ns, self.frame_id)))
        self._pub_path.publish(plan_path_msg(plan, stamp_ns, self.frame_id))
        self._publish_diag(
            make_status(
                names.DIAG_PLANNER,
                DiagLevel.OK,
                "plan published" if reason == "goal" else "replan published",
                {
                    "solve_time_ms": plan.solve_time_s * 1e3,
                    "iterations": plan.iterations,
                    "cost": plan.cost,
                    "goal_x": px,
                    "goal_y": py,
                    "goal_yaw": yaw,
                    "plans": self._plan_count,
                    "replans": self._replan_count,
                    "reason": reason,
                },
            )
        )
        self.get_logger().info(
            f"plan {self._plan_count} ({reason}): goal ({px:.3f}, {py:.3f}, yaw {yaw:.3f}) in "
            f"{plan.solve_time_s * 1e3:.1f} ms, {plan.iterations} iterations, cost {plan.cost:.4g}"
        )
        return True


def _parse_cli(argv: list[str]) -> argparse.Namespace:
    parser = node_arg_parser(
        "planner_node",
        __doc__,
        "ROS parameters: planar, frame_id, model_file (wip.* defaults, config/"
        "wip_model.yaml), wip.* (WipParameters), ddp.* (PlannerSettings), replan_history; load "
        "them with --ros-args --params-file config/planner.yaml.  Answers /wip/replan_request "
        "(std_msgs/Header) by planning from the com state with that stamp to the current goal.",
    )
    return parser.parse_args(argv[1:])


def main(args: list[str] | None = None) -> None:
    """Run the planner node until SIGINT / SIGTERM."""
    _parse_cli(remove_ros_args(args=sys.argv if args is None else args))
    run_node(PlannerNode, args)


if __name__ == "__main__":
    main()
