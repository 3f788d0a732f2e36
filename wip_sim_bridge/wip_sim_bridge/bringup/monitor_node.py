"""bringup's own node: waits for the stack, delivers the scenario's events, collects the metrics.

Subscribes ``/clock``, ``/wip/com_state``, ``/diagnostics`` and latched ``/wip/plan``; publishes
the scenario's goals on ``/goal_pose`` (``odom``, yaw only) and hand targets on
``/wbc/<hand>/target``.  Used by :mod:`wip_sim_bridge.bringup`; not a standalone executable.

The sim's state topics (``/joint_states``, ``/imu/data``, ``/odom``: up to the control rate) are
sampled, not dispatched: their subscriptions belong to a second node,
``names.MONITOR_STATE_NODE``, that no executor spins, and a wall timer takes what they queued
every ``STATE_SAMPLE_PERIOD_S``, raw, deserialising only the samples a metric uses.  A
per-message callback would wake this process a few thousand times per second at 1 kHz control,
on a machine whose cores the lockstep loop needs (measured: the sim's state publication took
twice as long with it).  ``/clock`` and ``/wip/com_state`` (every control period at 100 Hz) are
taken serialized too: the clock's stamp is read from the bytes, the com state decoded by
:func:`wip_msgs_py.cdr.decode_joint_state` (a message it rejects, non-finite or inconsistent,
is read as a message object, as every message was), so no rclpy message object is built for
them.

Every message is an input like any other: the monitor never fails on a well-typed message.
A stamp from the wall clock (the stack runs on sim time), a ``/joint_states`` whose names are
not the robot's actuated joints, a non-finite or malformed state, a diagnostic status with a
level or value it cannot read are left out of the metrics, counted per cause
(``Metrics.rejected_inputs``, in the summary) and logged once per burst of each cause.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory
from wip_msgs_py.cdr import decode_joint_state, header_stamp_ns
from wip_msgs_py.diagnostics import status_values
from wip_msgs_py.qos import qos_for, state_qos
from wip_msgs_py.rejections import RejectionLog
from wip_msgs_py.stamps import is_wall_clock
from wip_msgs_py.sync import StampJoiner
from wip_msgs_py.sync_ros import make_executor, spin_until, tear_down, wall_timer
from wip_msgs_py.validation import InvalidInputError

from wip_msgs_py import conversions as cv
from wip_msgs_py import names
from wip_sim_bridge.bringup.hand_targets import HandErrorMeter
from wip_sim_bridge.bringup.options import Options
from wip_sim_bridge.bringup.scenario import Goal, HandTarget, Scenario
from wip_sim_bridge.bringup.summary import MetricsCollector
from wip_sim_bridge.bringup.supervisor import ChildFailedError, Supervisor, process_cpu_s

READY_TIMEOUT_S = 90.0
"""Wall seconds the controllers may take to appear (each imports numpy/Pinocchio/MuJoCo)."""
PLAN_TIMEOUT_S = 120.0
"""Wall seconds the planner may take for a t = 0 goal."""
MATCH_SETTLE_S = 0.3
"""Wall seconds every needed endpoint must stay matched before the t = 0 events are sent."""
GOAL_ATTEMPTS = 4
"""The t = 0 goal is re-sent (at most this many times in all) when no plan follows it."""
PLAN_SETTLE_S = 0.5
"""Wall seconds given to the high level after the plan appeared (its gains), before the sim,
when its log cannot be watched."""
PLAN_INSTALLED_TEXT = "plan received:"
"""What ``tvlqr_node`` / ``mpc_node`` log once a new plan's policy is in place."""

# role -> (topic, "sub" | "pub") that shows the role's node is up
READY_TOPICS = {
    "planner": (names.GOAL_POSE, "sub"),
    "tvlqr": (names.PLAN, "sub"),
    "mpc": (names.PLAN, "sub"),
    "wbc": (names.BALANCE_COMMAND, "sub"),
    "responder": (names.JOINT_STATES, "sub"),
}
METER_PERIOD_NS = 100_000_000
"""Sim-time period of the end-effector error measurement (every 0.1 s state)."""
MONITOR_DEPTH = 2000
"""Keep-last depth of the monitor's state subscriptions: DDS acknowledges into this cache, so a
busy monitor never loses a sample of a run (20 s at 100 Hz, 2 s at 1 kHz: far more than
``STATE_SAMPLE_PERIOD_S``)."""
STATE_SAMPLE_PERIOD_S = 0.01
"""Wall period of taking the queued state samples [s]."""
DIAGNOSTICS_ROLES = ("planner", "tvlqr", "mpc", "wbc")
"""Roles whose nodes publish /diagnostics (the metrics read their reports)."""
HAND_TOPICS = {"left": names.LEFT_HAND_TARGET, "right": names.RIGHT_HAND_TARGET}
ROLE_OUTPUTS = {
    "planner": (names.PLAN,),
    "tvlqr": (names.BALANCE_COMMAND,),
    "mpc": (names.BALANCE_COMMAND,),
    "wbc": (names.EFFORT_COMMAND, names.COM_STATE),
    "responder": (names.EFFORT_COMMAND,),
}
"""Topics each controller role publishes: the recorder must be subscribed to every one of them
before the sim starts, or a bag misses the first commands of a run (seen under load)."""


def goal_msg(goal: Goal, stamp_ns: int, frame_id: str = names.ODOM_FRAME) -> PoseStamped:
    """A 2D-goal-pose message (RViz style: position in the plane, yaw only)."""
    msg = PoseStamped()
    msg.header = cv.make_header(stamp_ns, frame_id)
    msg.pose.position.x = float(goal.x)
    msg.pose.position.y = float(goal.y)
    msg.pose.orientation = cv.wxyz_to_quaternion_msg(
        [math.cos(goal.yaw / 2), 0.0, 0.0, math.sin(goal.yaw / 2)]
    )
    return msg


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except FileNotFoundError:
        return ""


def _unused(_msg: object) -> None:
    """Callback of the sampler node's subscriptions, which no executor dispatches."""


def _cpu_now(sups: Sequence[Supervisor]) -> dict[str, float]:
    """CPU time [s] used so far by every child of ``sups`` (by role) and by this process
    (``monitor``)."""
    out = {"monitor": process_cpu_s(os.getpid())}
    for sup in sups:
        out.update(sup.cpu_s())
    return out


def _yaw_pitch(q_wxyz: Sequence[float]) -> tuple[float, float]:
    w, x, y, z = q_wxyz
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    return yaw, pitch


class StackMonitor(Node):
    """See the module docstring."""

    def __init__(
        self,
        scenario: Scenario,
        collector: MetricsCollector,
        hand_target_msg: Callable[[HandTarget, int], PoseStamped] | None = None,
        hand_meter: HandErrorMeter | None = None,
        **node_kwargs: Any,
    ) -> None:
        """``hand_target_msg(target, stamp_ns)`` builds a hand target message (None: targets
        are not delivered); ``hand_meter`` measures the end-effector errors from /joint_states
        and /imu/data every ``METER_PERIOD_NS``; ``node_kwargs`` go to
        :class:`rclpy.node.Node`."""
        super().__init__(names.MONITOR_NODE, **node_kwargs)
        self.sc = scenario
        self.collector = collector
        self._hand_target_msg = hand_target_msg
        self.sim_time_ns = -1  # newest /clock or /odom stamp
        self.odom_time_ns = -1  # newest /odom stamp
        self.callbacks = 0
        self.plan_count = 0
        self.last_wait_text = ""
        self._last_com_ns = -1
        self.rejections = RejectionLog()
        """Messages left out of the metrics, per cause (shared with the metrics)."""
        collector.m.rejected_inputs = self.rejections.counts
        self._pending_goals = [g for g in scenario.goals if g.time_s > 0]
        self._pending_targets = [t for t in scenario.hand_targets if t.time_s > 0]
        # the stack's executor: a SingleThreadedExecutor rebuilds its wait set on every
        # spin_once, which at 1 kHz control took CPU the lockstep loop needed
        self._ex = make_executor(context=self.context)
        self._ex.add_node(self)
        self.create_subscription(Clock, names.CLOCK, self._on_clock, qos_for(names.CLOCK), raw=True)
        deep = state_qos(MONITOR_DEPTH)
        self._last_odom: tuple[int, bytes] | None = None
        self._com_sub = self.create_subscription(
            JointState, names.COM_STATE, self._on_com_state, deep, raw=True
        )
        self._diag_sub = self.create_subscription(
            DiagnosticArray, names.DIAGNOSTICS, self._on_diag, deep
        )
        self.create_subscription(JointTrajectory, names.PLAN, self._on_plan, qos_for(names.PLAN))
        self.create_subscription(
            PoseStamped, names.GOAL_POSE, self._on_goal, qos_for(names.GOAL_POSE)
        )
        self._meter = hand_meter
        self._joiner = StampJoiner(("joints", "imu"), capacity=256)
        # the state topics, raw (module docstring): the stamp is read from the CDR bytes and
        # only every METER_PERIOD_NS sample (and the last odometry) is deserialised; always
        # subscribed, as the sim waits for the sampler node on each of them
        self._state_node = Node(names.MONITOR_STATE_NODE, **node_kwargs)
        self._state_subs = [
            (self._state_node.create_subscription(t, topic, _unused, deep, raw=True), on_raw)
            for t, topic, on_raw in (
                (Odometry, names.ODOM, self._on_odom_raw),
                (
                    JointState,
                    names.JOINT_STATES,
                    self._raw(JointState, names.JOINT_STATES, self._on_joints),
                ),
                (Imu, names.IMU, self._raw(Imu, names.IMU, self._on_imu)),
            )
        ]
        wall_timer(self, STATE_SAMPLE_PERIOD_S, self.sample_state)
        self.goal_pub = self.create_publisher(
            PoseStamped, names.GOAL_POSE, qos_for(names.GOAL_POSE)
        )
        self.hand_pubs = {
            hand: self.create_publisher(PoseStamped, topic, qos_for(topic))
            for hand, topic in HAND_TOPICS.items()
        }

    def set_hand_tools(
        self,
        hand_target_msg: Callable[[HandTarget, int], PoseStamped] | None,
        hand_meter: HandErrorMeter | None,
    ) -> None:
        """Set (before the sim starts) the hand target builder and the error meter."""
        self._hand_target_msg = hand_target_msg
        self._meter = hand_meter

    # --- callbacks ---------------------------------------------------------------------------
    def _reject(self, cause: str, detail: str) -> None:
        """Leave a message out of the metrics: counted per cause, one log line per burst."""
        line = self.rejections.record(cause, detail)
        if line is not None:
            self.get_logger().warning(line)

    def _sim_stamp(self, topic: str, stamp_ns: int) -> bool:
        """True for a sim-time stamp; a wall-clock one is rejected (the stack runs on sim time:
        such a stamp would end the run or land outside it)."""
        if not is_wall_clock(stamp_ns):
            return True
        self._reject(
            f"{topic.lstrip('/')}: wrong_clock",
            f"stamped {stamp_ns * 1e-9:.9f} s: a wall-clock stamp, the stack runs on sim time",
        )
        return False

    def _on_clock(self, data: bytes) -> None:
        self.callbacks += 1
        t = header_stamp_ns(data)  # a Clock's time sits where a header's stamp does
        if t is None:
            t = cv.time_msg_to_ns(deserialize_message(data, Clock).clock)
        if self._sim_stamp(names.CLOCK, t):
            self.sim_time_ns = max(self.sim_time_ns, t)

    def _raw(
        self, msg_type: type, topic: str, callback: Callable[[Any], None]
    ) -> Callable[[bytes], None]:
        def on_raw(data: bytes) -> None:
            self.callbacks += 1
            t = header_stamp_ns(data)
            if t is not None and not self._sim_stamp(topic, t):
                return
            if t is None or (self._meter is not None and t % METER_PERIOD_NS == 0):
                callback(deserialize_message(data, msg_type))

        return on_raw

    def _on_odom_raw(self, data: bytes) -> None:
        self.callbacks += 1
        t = header_stamp_ns(data)
        if t is not None and not self._sim_stamp(names.ODOM, t):
            return
        if t is None or t % METER_PERIOD_NS == 0:
            self._on_odom(deserialize_message(data, Odometry))
            return
        self.sim_time_ns = max(self.sim_time_ns, t)
        self.odom_time_ns = max(self.odom_time_ns, t)
        if self.collector.within(t):
            self._last_odom = (t, data)

    def sample_state(self) -> None:
        """Take every state sample queued on the sampler node's subscriptions (raw)."""
        for sub, on_raw in self._state_subs:
            with sub.handle:
                while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
                    on_raw(taken[0])

    def destroy_node(self) -> None:
        """Destroy the sampler node too."""
        self._state_node.destroy_node()
        super().destroy_node()

    def finish_odom(self) -> None:
        """Deserialise the last in-run odometry sample (final position and heading)."""
        self.sample_state()
        if self._last_odom is not None:
            self._on_odom(deserialize_message(self._last_odom[1], Odometry))
            self._last_odom = None

    def _on_odom(self, msg: Odometry) -> None:
        t = cv.time_msg_to_ns(msg.header.stamp)
        if not self._sim_stamp(names.ODOM, t):
            return
        self.sim_time_ns = max(self.sim_time_ns, t)
        self.odom_time_ns = max(self.odom_time_ns, t)
        if self._last_odom is not None and self._last_odom[0] < t:
            self._last_odom = None
        q = msg.pose.pose.orientation
        yaw, pitch = _yaw_pitch([q.w, q.x, q.y, q.z])
        p = msg.pose.pose.position
        self.collector.odom(t, p.x, p.y, yaw, pitch)

    def _on_com_state(self, data: bytes) -> None:
        self.callbacks += 1
        try:  # decoded from the bytes (module docstring)
            com = decode_joint_state(data)
            t, joints, position = com.stamp_ns, list(com.names), com.position
        except InvalidInputError:  # (non-finite, inconsistent): read as a message object
            msg = deserialize_message(data, JointState)
            t, joints, position = cv.time_msg_to_ns(msg.header.stamp), list(msg.name), msg.position
        if not self._sim_stamp(names.COM_STATE, t):
            return
        self._last_com_ns = max(self._last_com_ns, t)
        try:
            x = position[joints.index(names.X)]
            theta = position[joints.index(names.THETA)]
        except (ValueError, IndexError):
            return
        self.collector.com_state(t, float(x), float(theta))

    def _on_joints(self, msg: JointState) -> None:
        t = cv.time_msg_to_ns(msg.header.stamp)
        if self._meter is None or t % METER_PERIOD_NS != 0:
            return
        try:  # the robot's actuated joints, by name: a second publisher's never joins
            joints = cv.joint_state_to_named(msg).reordered(
                self._meter.model.actuated_joint_names,
                allow_extra=False,
                require_fields=("position", "velocity"),
            )
        except InvalidInputError as exc:
            self._reject(f"{names.JOINT_STATES.lstrip('/')}: {exc.fault}", exc.detail)
            return
        self._measure(self._joiner.push("joints", t, joints))

    def _on_imu(self, msg: Imu) -> None:
        t = cv.time_msg_to_ns(msg.header.stamp)
        if self._meter is None or t % METER_PERIOD_NS != 0:
            return
        try:
            imu = cv.imu_from_msg(msg)
        except InvalidInputError as exc:
            self._reject(f"{names.IMU.lstrip('/')}: {exc.fault}", exc.detail)
            return
        self._measure(self._joiner.push("imu", t, imu))

    def _measure(self, joined: dict | None) -> None:
        if joined is None or self._meter is None:
            return
        js, imu = joined["joints"], joined["imu"]
        try:
            errors = self._meter.measure(
                js.stamp_ns,
                js.names,
                js.position,
                js.velocity,
                imu.orientation_wxyz,
                imu.angular_velocity_rad_s,
            )
        except ValueError as exc:  # the estimator's checks (e.g. a quaternion far from unit)
            self._reject(f"{names.JOINT_STATES.lstrip('/')}: invalid", str(exc))
            return
        self.collector.hand_errors(js.stamp_ns, errors)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self.callbacks += 1
        t = cv.time_msg_to_ns(msg.header.stamp)
        if not self._sim_stamp(names.DIAGNOSTICS, t):
            return
        for st in msg.status:
            # the level byte as is: a level outside OK..STALE counts as what it is (>= ERROR)
            level = st.level[0] if isinstance(st.level, bytes | bytearray) else int(st.level)
            self.collector.status(t, st.name, level, st.message, status_values(st))

    def _on_goal(self, msg: PoseStamped) -> None:
        self.callbacks += 1
        self.collector.goal()

    def _on_plan(self, msg: JointTrajectory) -> None:
        self.plan_count += 1

    # --- stages ------------------------------------------------------------------------------
    def _spin_until(
        self,
        done: Callable[[], bool],
        timeout_s: float,
        interrupted: Callable[[], bool],
        sups: Sequence[Supervisor],
    ) -> bool:
        deadline = time.monotonic() + timeout_s
        next_check = 0.0
        while not done():
            if interrupted() or time.monotonic() > deadline:
                return False
            now = time.monotonic()
            if now >= next_check:
                for sup in sups:
                    sup.check_alive()
                next_check = now + 0.25
            spin_until(self._ex, done, 0.05, poll_s=0.05)
        return True

    def _role_up(self, role: str, roles: Sequence[str] = ()) -> bool:
        if role == "recorder":
            recorder = names.RECORDER_NODE
            return recorder in self.get_node_names() and all(
                any(i.node_name == recorder for i in self.get_subscriptions_info_by_topic(t))
                for r in roles
                for t in ROLE_OUTPUTS.get(r, ())
            )
        topic, kind = READY_TOPICS[role]
        infos = (
            self.get_subscriptions_info_by_topic(topic)
            if kind == "sub"
            else self.get_publishers_info_by_topic(topic)
        )
        return any(i.node_name != self.get_name() for i in infos)

    def wait_ready(
        self,
        roles: Sequence[str],
        opts: Options,
        interrupted: Callable[[], bool],
        sup: Supervisor,
    ) -> bool:
        """Spin until every role's node is discovered (and our event publishers are matched)."""

        # the consumer, and the recorder too when recording (so the events are in the bag)
        need = 1 + int("recorder" in roles)

        def ready() -> bool:
            missing = [r for r in roles if not self._role_up(r, roles)]
            if (
                self.sc.goals
                and "planner" in roles
                and self.goal_pub.get_subscription_count() < need
            ):
                missing.append("goal subscribers")
            if self.sc.hand_targets and self._hand_target_msg is not None:
                missing += [
                    f"{t.hand} hand target subscribers"
                    for t in self.sc.hand_targets
                    if self.hand_pubs[t.hand].get_subscription_count() < need
                ]
            # the metrics' own inputs: a short run can be over before a late match
            if "wbc" in roles and self._com_sub.get_publisher_count() < 1:
                missing.append("com state publisher")
            diag_roles = [r for r in roles if r in DIAGNOSTICS_ROLES]
            if self._diag_sub.get_publisher_count() < len(diag_roles):
                missing.append("diagnostics publishers")
            self.last_wait_text = f"waiting for {missing}"
            return not missing

        # matched for MATCH_SETTLE_S in a row: a writer sees a reader matched before the reader
        # has matched the writer, and a volatile reader drops what comes before its side
        since: list[float] = []

        def settled() -> bool:
            if not ready():
                since.clear()
                return False
            since[:1] = since[:1] or [time.monotonic()]
            return time.monotonic() - since[0] >= MATCH_SETTLE_S

        return self._spin_until(settled, READY_TIMEOUT_S, interrupted, [sup])

    def deliver_initial_events(
        self,
        interrupted: Callable[[], bool],
        sup: Supervisor,
        high_level_log: Path | None = None,
    ) -> None:
        """Publish the t = 0 goal and hand targets, before the sim starts.

        After the goal: wait for its ``/wip/plan``, then until the high level has installed it
        -- its log (``high_level_log``, the child's output) says "plan received" once the policy
        is in place (computing TVLQR gains takes a while on a busy machine) -- so that the com
        state stamped 0 is answered along the plan in every run.  Without a log: a fixed settle
        time of ``PLAN_SETTLE_S``.
        """
        goals = [g for g in self.sc.goals if g.time_s == 0.0]
        if goals and self.get_subscriptions_info_by_topic(names.GOAL_POSE):
            before = self.plan_count
            ok = False
            for _attempt in range(GOAL_ATTEMPTS):  # a goal lost to a late match is sent again
                self.goal_pub.publish(goal_msg(goals[-1], 0))
                ok = self._spin_until(
                    lambda: self.plan_count > before,
                    PLAN_TIMEOUT_S / GOAL_ATTEMPTS,
                    interrupted,
                    [sup],
                )
                if ok or interrupted():
                    break
            if not ok and not interrupted():
                raise ChildFailedError(f"no /wip/plan within {PLAN_TIMEOUT_S} s of the t=0 goal")
            if high_level_log is not None:
                ok = self._spin_until(
                    lambda: PLAN_INSTALLED_TEXT in _read(high_level_log),
                    PLAN_TIMEOUT_S,
                    interrupted,
                    [sup],
                )
                if not ok and not interrupted():
                    raise ChildFailedError(
                        f"the high level did not install the t=0 plan within {PLAN_TIMEOUT_S} s"
                    )
            else:
                end = time.monotonic() + PLAN_SETTLE_S
                self._spin_until(
                    lambda: time.monotonic() > end, 2 * PLAN_SETTLE_S, interrupted, [sup]
                )
        if self._hand_target_msg is not None:
            for target in (t for t in self.sc.hand_targets if t.time_s == 0.0):
                pub = self.hand_pubs[target.hand]
                pub.publish(self._hand_target_msg(target, 0))
                pub.wait_for_all_acked(Duration(seconds=2.0))

    def _publish_due_events(self) -> None:
        t = self.sim_time_ns
        while self._pending_goals and round(self._pending_goals[0].time_s * 1e9) <= t:
            g = self._pending_goals.pop(0)
            # stamped with its scheduled time, not when it is sent: the planner refers to the
            # state at the stamp, the same in every lockstep run
            self.goal_pub.publish(goal_msg(g, round(g.time_s * 1e9)))
            self.get_logger().info(f"goal ({g.x}, {g.y}, yaw {g.yaw}) at t = {t * 1e-9:.3f} s")
        while self._pending_targets and round(self._pending_targets[0].time_s * 1e9) <= t:
            target = self._pending_targets.pop(0)
            if self._hand_target_msg is not None:
                self.hand_pubs[target.hand].publish(self._hand_target_msg(target, t))

    def _drain(self, max_callbacks: int = 500) -> None:
        """Wait up to 50 ms for a callback, then run every callback already ready."""
        self._ex.spin_once(timeout_sec=0.05)
        for _ in range(max_callbacks):
            before = self.callbacks
            self._ex.spin_once(timeout_sec=0.0)
            if self.callbacks == before:
                break

    def run_until_done(
        self,
        opts: Options,
        progress: Any,
        interrupted: Callable[[], int],
        sups: Sequence[Supervisor],
    ) -> tuple[int, str]:
        """Spin until the sim clock reaches the duration; return (code, error text)."""
        m = self.collector.m
        end_ns = round(self.sc.duration_s * 1e9)
        wall0 = time.monotonic()
        first: tuple[float, int] | None = None  # (wall, sim ns) at the first step seen
        cpu_first: dict[str, float] = {}  # every process's CPU time [s] then
        last_t, last_change = self.sim_time_ns, wall0
        next_check = 0.0
        code, error = 0, ""
        while True:
            self._drain()
            now = time.monotonic()
            t = self.odom_time_ns
            if t > 0 and first is None:
                first = (now, t)
                cpu_first = _cpu_now(sups)
            if t != last_t:
                last_t, last_change = t, now
                self._publish_due_events()
                rtf = (
                    (t - first[1]) * 1e-9 / (now - first[0])
                    if first is not None and now > first[0]
                    else math.nan
                )
                progress.update(t * 1e-9, f"rtf {rtf:.2f}, |theta| max {m.max_abs_theta_rad:.3f}")
            if t >= end_ns:
                break
            if interrupted():
                code, error = 130, "interrupted"
                break
            if now >= next_check:
                next_check = now + 0.25
                try:
                    for sup in sups:
                        sup.check_alive()
                except ChildFailedError as exc:
                    code, error = 1, str(exc)
                    break
            # before the first step the children are still starting (seconds each on a loaded
            # machine): the startup limit applies, then the stall limit
            limit_s = opts.stall_timeout_s if first is not None else opts.startup_timeout_s
            if now - last_change > limit_s:
                code = 1
                error = (
                    f"sim time stalled at {t * 1e-9:.3f} s for {limit_s} s"
                    if first is not None
                    else f"sim time stalled: the sim did not step within {limit_s} s of the start"
                )
                break
            if opts.timeout_s is not None and now - wall0 > opts.timeout_s:
                code, error = 1, f"wall-clock timeout {opts.timeout_s} s at t = {t * 1e-9:.3f} s"
                break
        wall_end = time.monotonic()
        if first is not None and wall_end > first[0]:
            m.wall_time_s = wall_end - first[0]
            sim_s = (min(self.odom_time_ns, end_ns) - first[1]) * 1e-9
            m.real_time_factor = sim_s / m.wall_time_s
            self.collector.cpu(
                cpu_first, _cpu_now(sups), m.wall_time_s, sim_s, self.sc.control_period_s
            )
        # the last com state / diagnostics of the run are a step behind /odom: collect them
        if self._last_com_ns >= 0:
            spin_until(self._ex, lambda: self._last_com_ns >= end_ns, 1.0, poll_s=0.02)
        spin_until(self._ex, lambda: False, 0.2, poll_s=0.02)
        self.finish_odom()
        return code, error


def open_monitor(sc: Scenario, collector: MetricsCollector, ros_args: list[str]) -> StackMonitor:
    """The monitor node in a context of its own, ``ros_args`` (e.g. the namespace remaps) given
    to rclpy; no rclpy signal handlers: bringup handles SIGINT / SIGTERM itself."""
    ctx = rclpy.Context()
    rclpy.init(
        args=["bringup", "--ros-args", *ros_args] if ros_args else None,
        context=ctx,
        signal_handler_options=SignalHandlerOptions.NO,
    )
    return StackMonitor(sc, collector, context=ctx)


def close_monitor(monitor: StackMonitor) -> None:
    """Stop the monitor's executor, destroy the node of :func:`open_monitor` and shut its
    context down (:func:`~wip_msgs_py.sync_ros.tear_down`)."""
    tear_down(monitor.executor, monitor, monitor.context)
