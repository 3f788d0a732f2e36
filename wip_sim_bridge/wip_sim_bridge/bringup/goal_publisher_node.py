"""Publish goal poses on ``/goal_pose`` during a run, as RViz's "2D Goal Pose" tool does.

Each goal is a geometry_msgs/PoseStamped in ``frame_id`` (default ``odom``) with z = 0 and a
yaw-only orientation, stamped with the node's clock, as RViz stamps it: in simulation run it with
``use_sim_time:=true`` (RViz too), or the planner rejects the wall-clock stamp (wrong clock,
``wip_msgs_py.stamps``).  Goal ``k``
(``goal_x[k]``, ``goal_y[k]``, ``goal_yaw[k]``) is sent once the sim clock (``/clock``) reaches
``at_sim_times[k]`` seconds, and only once the node ``wait_for_node`` (the planner) subscribes
``/goal_pose`` and every subscription in the graph is matched, so none is lost (bringup's monitor
subscribes the topic too: any subscriber would not do).  With ``exit_when_done`` the node exits
after the last goal was acknowledged.

Short form: ``goal_publisher_node --x 1.0 --y 0.5 --yaw 0.3`` sends one goal as soon as the
planner is there, and exits (like ``ros2 topic pub --once``); it stamps the goal 0 (``stamp_zero``:
"now" on the planner's clock), so it serves a stack on sim time and one on the wall clock alike.
"""

from __future__ import annotations

import argparse
import math

from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from wip_msgs_py.node_cli import node_arg_parser, parameter_value, parameters_epilog, user_args
from wip_msgs_py.qos import qos_for
from wip_msgs_py.sync_ros import run_node, spin_until

from wip_msgs_py import conversions as cv
from wip_msgs_py import names

PARAMETERS: dict[str, tuple[object, str]] = {
    "goal_x": (Parameter.Type.DOUBLE_ARRAY, "goal x in frame_id [m], one per goal"),
    "goal_y": (Parameter.Type.DOUBLE_ARRAY, "goal y [m], one per goal"),
    "goal_yaw": (Parameter.Type.DOUBLE_ARRAY, "goal heading [rad], one per goal"),
    "at_sim_times": (
        Parameter.Type.DOUBLE_ARRAY,
        "sim time [s] (from /clock) at which each goal is sent; unset: all at once",
    ),
    "frame_id": (names.ODOM_FRAME, "frame of the goals"),
    "exit_when_done": (False, "exit after the last goal was sent and acknowledged"),
    "stamp_zero": (
        False,
        "stamp goals 0 ('now' on the planner's clock, as ros2 topic pub sends them) instead of "
        "with this node's clock",
    ),
    "wait_for_node": (
        names.PLANNER_NODE,
        "send only once this node subscribes /goal_pose (empty: any subscriber)",
    ),
}


def goal_pose_msg(x: float, y: float, yaw: float, stamp_ns: int, frame_id: str) -> PoseStamped:
    """A 2D goal pose (z = 0, rotation about z only)."""
    msg = PoseStamped()
    msg.header = cv.make_header(stamp_ns, frame_id)
    msg.pose.position.x = float(x)
    msg.pose.position.y = float(y)
    msg.pose.orientation = cv.wxyz_to_quaternion_msg(
        [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]
    )
    return msg


class GoalPublisherNode(Node):
    """See the module docstring."""

    def __init__(self, **node_kwargs: object) -> None:
        """``node_kwargs`` go to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``)."""
        super().__init__(names.GOAL_PUBLISHER_NODE, **node_kwargs)
        for k, (d, text) in PARAMETERS.items():
            self.declare_parameter(k, d, ParameterDescriptor(description=text))
        p = {k: parameter_value(self, k) for k in PARAMETERS}
        xs = list(p["goal_x"] or [])
        ys = list(p["goal_y"] or [0.0] * len(xs))
        yaws = list(p["goal_yaw"] or [0.0] * len(xs))
        times = list(p["at_sim_times"] or [0.0] * len(xs))
        if not (len(xs) == len(ys) == len(yaws) == len(times)):
            raise ValueError(
                f"goal_x, goal_y, goal_yaw, at_sim_times differ in length: "
                f"{len(xs)}, {len(ys)}, {len(yaws)}, {len(times)}"
            )
        if not all(math.isfinite(v) for v in (*xs, *ys, *yaws, *times)):
            raise ValueError("goal parameters must be finite")
        self.pending = sorted(zip(times, xs, ys, yaws, strict=True))
        self.sent = 0
        self.frame_id = str(p["frame_id"])
        self.exit_when_done = bool(p["exit_when_done"])
        self.stamp_zero = bool(p["stamp_zero"])
        self.wait_for_node = str(p["wait_for_node"])
        self.sim_time_ns = -1
        self.pub = self.create_publisher(PoseStamped, names.GOAL_POSE, qos_for(names.GOAL_POSE))
        self.create_subscription(ClockMsg, names.CLOCK, self._on_clock, qos_for(names.CLOCK))
        self.create_timer(0.05, self._tick)
        self.get_logger().info(f"{len(self.pending)} goal(s) to send on {self.pub.topic_name}")

    @property
    def done(self) -> bool:
        """Every goal was sent."""
        return not self.pending

    def _on_clock(self, msg: ClockMsg) -> None:
        self.sim_time_ns = max(self.sim_time_ns, cv.time_msg_to_ns(msg.clock))

    def subscribers_ready(self) -> bool:
        """``wait_for_node`` (if set) subscribes /goal_pose and every subscription is matched."""
        infos = self.get_subscriptions_info_by_topic(names.GOAL_POSE)
        if self.wait_for_node and not any(i.node_name == self.wait_for_node for i in infos):
            return False
        return bool(infos) and self.pub.get_subscription_count() >= len(infos)

    def _tick(self) -> None:
        if not self.pending or not self.subscribers_ready():
            return
        while self.pending:
            t_s, x, y, yaw = self.pending[0]
            if t_s > 0.0 and self.sim_time_ns < round(t_s * 1e9):
                return
            self.pending.pop(0)
            stamp = 0 if self.stamp_zero else self.get_clock().now().nanoseconds
            self.pub.publish(goal_pose_msg(x, y, yaw, stamp, self.frame_id))
            self.sent += 1
            self.get_logger().info(
                f"goal {self.sent}: ({x:.3f}, {y:.3f}) yaw {yaw:.3f} in {self.frame_id} "
                f"at sim time {max(self.sim_time_ns, 0) * 1e-9:.3f} s"
            )


def _parse_cli(argv: list[str]) -> argparse.Namespace:
    parser = node_arg_parser("goal_publisher_node", __doc__, parameters_epilog(PARAMETERS))
    parser.add_argument("--x", type=float, help="one goal: x [m] (then exit)")
    parser.add_argument("--y", type=float, default=0.0, help="one goal: y [m]")
    parser.add_argument("--yaw", type=float, default=0.0, help="one goal: heading [rad]")
    return parser.parse_args(argv[1:])


def main(args: list[str] | None = None) -> None:
    """Run until every goal is sent (``exit_when_done``) or SIGINT / SIGTERM."""
    ns = _parse_cli(user_args(args))
    overrides = []
    if ns.x is not None:
        overrides = [
            Parameter("goal_x", value=[ns.x]),
            Parameter("goal_y", value=[ns.y]),
            Parameter("goal_yaw", value=[ns.yaw]),
            Parameter("exit_when_done", value=True),
            Parameter("stamp_zero", value=True),
        ]

    def spin(executor: Executor, node: GoalPublisherNode) -> None:
        def done() -> bool:
            return node.exit_when_done and node.done

        spin_until(executor, done, None, poll_s=0.1)
        if done():
            node.pub.wait_for_all_acked(Duration(seconds=2.0))

    run_node(lambda: GoalPublisherNode(parameter_overrides=overrides), args, spin)


if __name__ == "__main__":
    main()
