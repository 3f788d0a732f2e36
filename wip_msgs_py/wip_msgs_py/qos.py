"""QoS profiles of the contract topics and the topic -> (message type, QoS) table.

Message side: imports rclpy and message packages.  Depths are tuning
(docs/transport_and_cdr.md); the reliability and durability policies are the contract.
"""

from __future__ import annotations

from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Header, String
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from wip_msgs_py import names

STATE_DEPTH = 10
"""History depth of the reliable/volatile state and command streams."""
GOAL_DEPTH = 5
"""History depth of goal and hand-target topics (contract: depth 5)."""


def state_qos(depth: int = STATE_DEPTH) -> QoSProfile:
    """Reliable, volatile, keep-last ``depth``: sensor state, com state, commands."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def latched_qos() -> QoSProfile:
    """Reliable, transient-local, depth 1: ``/robot_description``, ``/wip/plan``, plan path, plan
    pending."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def goal_qos(depth: int = GOAL_DEPTH) -> QoSProfile:
    """Reliable, volatile, depth 5: ``/goal_pose`` and the hand targets."""
    return state_qos(depth)


def clock_qos() -> QoSProfile:
    """The ROS 2 clock QoS (rclcpp ``ClockQoS``, rclpy's time source): best effort, depth 1.

    Publishing best-effort matches both best-effort (rclpy/rclcpp time sources) and, as with
    rclcpp's clock publishers, leaves no stale clock ticks queued.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )


def default_qos() -> QoSProfile:
    """The rclpy default (reliable, volatile, depth 10): ``/diagnostics``, markers."""
    return state_qos(10)


@dataclass(frozen=True)
class TopicSpec:
    """A contract topic: its name, message class and QoS profile."""

    name: str
    msg_type: type
    qos: QoSProfile


def topic_specs() -> dict[str, TopicSpec]:
    """Fresh ``{topic: TopicSpec}`` for every topic of the contract table."""
    table: list[tuple[str, type, QoSProfile]] = [
        (names.JOINT_STATES, JointState, state_qos()),
        (names.IMU, Imu, state_qos()),
        (names.ODOM, Odometry, state_qos()),
        (names.CLOCK, Clock, clock_qos()),
        (names.ROBOT_DESCRIPTION, String, latched_qos()),
        (names.GOAL_POSE, PoseStamped, goal_qos()),
        (names.PLAN, JointTrajectory, latched_qos()),
        (names.PLAN_PATH, Path, latched_qos()),
        (names.COM_STATE, JointState, state_qos()),
        (names.BALANCE_COMMAND, JointTrajectory, state_qos()),
        (names.LEFT_HAND_TARGET, PoseStamped, goal_qos()),
        (names.RIGHT_HAND_TARGET, PoseStamped, goal_qos()),
        (names.EFFORT_COMMAND, JointState, state_qos()),
        (names.DIAGNOSTICS, DiagnosticArray, default_qos()),
        (names.MARKERS, MarkerArray, default_qos()),
        (names.REPLAN_REQUEST, Header, goal_qos()),
        (names.PLAN_PENDING, Header, latched_qos()),
    ]
    return {t: TopicSpec(t, m, q) for t, m, q in table}


STREAM_TOPICS = (
    names.JOINT_STATES,
    names.IMU,
    names.ODOM,
    names.COM_STATE,
    names.BALANCE_COMMAND,
    names.EFFORT_COMMAND,
)
"""The periodic state and command streams: their subscriptions take the standard ROS 2 QoS
overrides (:func:`stream_overriding_options`)."""


def stream_overriding_options(topic: str) -> QoSOverridingOptions | None:
    """For a subscription of ``topic``: a stream's reliability, history and depth may be
    overridden with the standard ROS 2 parameters
    ``qos_overrides.<resolved topic>.subscription.{reliability,history,depth}``; None (no
    overrides) for any other topic.

    A reliable subscription whose process is paused (SIGSTOP, a debugger) lets the reliable
    writer's history fill with unacknowledged samples, and Fast DDS then blocks that writer's
    ``publish()`` for up to about 1 s at a time (``bench/paused_consumer.py``); a best-effort
    subscription never holds the writer.  Bringup therefore makes the stream subscriptions
    best-effort in realtime mode (``docs/faults.md``); lockstep keeps them reliable (every
    state must be answered).  The writers stay reliable either way: a best-effort reader
    matches a reliable writer, and the recorder still gets every sample.
    """
    return QoSOverridingOptions.with_default_policies() if topic in STREAM_TOPICS else None


def qos_for(topic: str) -> QoSProfile:
    """The contract QoS of ``topic``; KeyError for a topic not in the contract."""
    return topic_specs()[topic].qos


def msg_type_for(topic: str) -> type:
    """The contract message class of ``topic``; KeyError for a topic not in the contract."""
    return topic_specs()[topic].msg_type
