"""Test helper process: send goals on ``/goal_pose`` from another process, as a user does.

Each goal is a PoseStamped in ``odom`` with a zero stamp (what ``ros2 topic pub /goal_pose``
sends).  Once the planner subscribes and sim time (``/clock``) reaches ``--at``, the goals are
sent one after another at ``--rate`` per wall second; then the process waits until they are
acknowledged and prints one JSON line ``{"sent": n, "wall_s": seconds the sending took,
"sim_time_s": sim time when the first was sent}``.

    python tests/send_goals.py --at 4.0 --goal 1.0 0.3 0.3
    python tests/send_goals.py --at 2.0 --goal 0.5 0.2 0.1 --repeat 200 --step 0.005 0 0.001 \
        --rate 200
    python tests/send_goals.py --at 6.0 --goal 1.0 0.3 0.0 --pitch 1.5708

``--goal X Y YAW`` may be given several times; ``--repeat N --step DX DY DYAW`` sends the last
goal N times, moved by the step each time; ``--pitch`` rotates each goal about its y axis too.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from wip_msgs_py.qos import qos_for
from wip_msgs_py.sync_ros import spin_until

from wip_msgs_py import conversions as cv
from wip_msgs_py import names


def goal_message(x: float, y: float, yaw: float, pitch: float = 0.0) -> PoseStamped:
    """A goal in odom, stamp 0: rotation yaw about z, then pitch about the rotated y axis."""
    msg = PoseStamped()
    msg.header.frame_id = names.ODOM_FRAME
    msg.pose.position.x = x
    msg.pose.position.y = y
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    msg.pose.orientation.w = cy * cp
    msg.pose.orientation.x = -sy * sp
    msg.pose.orientation.y = cy * sp
    msg.pose.orientation.z = sy * cp
    return msg


def main() -> None:
    """Send the goals of the command line (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--at", type=float, default=0.0, help="sim time to start at [s]")
    parser.add_argument("--goal", type=float, nargs=3, action="append", required=True)
    parser.add_argument("--pitch", type=float, default=0.0, help="pitch of every goal [rad]")
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--step", type=float, nargs=3, default=(0.0, 0.0, 0.0))
    parser.add_argument("--rate", type=float, default=100.0, help="goals per wall second")
    ns = parser.parse_args()
    goals = [tuple(g) for g in ns.goal[:-1]]
    x, y, yaw = ns.goal[-1]
    dx, dy, dyaw = ns.step
    goals += [(x + k * dx, y + k * dy, yaw + k * dyaw) for k in range(ns.repeat)]

    rclpy.init()
    node = rclpy.create_node("wip_test_goal_sender")
    ex = rclpy.executors.SingleThreadedExecutor()
    ex.add_node(node)
    pub = node.create_publisher(PoseStamped, names.GOAL_POSE, qos_for(names.GOAL_POSE))
    sim = {"t": -1}

    def on_clock(msg: Clock) -> None:
        sim["t"] = max(sim["t"], cv.time_msg_to_ns(msg.clock))

    node.create_subscription(Clock, names.CLOCK, on_clock, qos_for(names.CLOCK))

    def planner_matched() -> bool:
        infos = node.get_subscriptions_info_by_topic(names.GOAL_POSE)
        planner = any(i.node_name == names.PLANNER_NODE for i in infos)
        return planner and pub.get_subscription_count() >= len(infos)

    spin_until(ex, planner_matched, None)
    spin_until(ex, lambda: sim["t"] >= round(ns.at * 1e9), None, poll_s=0.01)
    first_sim = sim["t"]
    t0 = time.monotonic()
    for k, (gx, gy, gyaw) in enumerate(goals):
        pause = t0 + k / ns.rate - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        pub.publish(goal_message(gx, gy, gyaw, ns.pitch))
    wall = time.monotonic() - t0
    pub.wait_for_all_acked(Duration(seconds=5.0))
    print(json.dumps({"sent": len(goals), "wall_s": wall, "sim_time_s": first_sim * 1e-9}))
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
