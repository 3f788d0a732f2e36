"""planner_node, tvlqr_node, mpc_node over DDS (loopback, in-process, one executor)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from wip_msgs_py.diagnostics import DiagLevel, status_level, status_values
from wip_msgs_py.qos import qos_for
from wip_msgs_py.sync_ros import spin_until
from wip_msgs_py.values import ComState
from wip_planner.params import WipParameters
from wip_planner.plan_values import plan_to_wip_plan
from wip_planner.planner import DdpPlanner, PlannerSettings
from wip_planner.planner_node import PlannerNode
from wip_tvlqr.mpc import MpcController, MpcSettings
from wip_tvlqr.mpc_node import MpcNode
from wip_tvlqr.tvlqr import TvlqrSettings, tvlqr_along_plan
from wip_tvlqr.tvlqr_node import TvlqrNode

from wip_msgs_py import conversions as cv
from wip_msgs_py import names

pytestmark = pytest.mark.dds

NO_MONITOR = Parameter("monitor.enabled", value=False)
"""The funnel monitor (tests/test_funnel_replan.py) would certify these 3-D plans in the
background for minutes; these tests are about the commands."""


SIM_NOW_NS = 10_000_000_000
"""The sim time the probe's /clock gives the nodes (use_sim_time): after every stamp sent."""


class Harness:
    """A probe node publishing inputs and recording outputs, plus the node under test (on sim
    time, the probe's /clock at ``SIM_NOW_NS``)."""

    def __init__(self, node_factory) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, args=["--ros-args", "-p", "use_sim_time:=true"])
        self.node = node_factory(context=self.ctx)
        self.probe = rclpy.create_node("probe", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.ex.add_node(self.probe)
        self.plans: list[JointTrajectory] = []
        self.paths: list[Path] = []
        self.commands: list[JointTrajectory] = []
        self.diags: list[DiagnosticArray] = []
        p = self.probe
        p.create_subscription(JointTrajectory, names.PLAN, self.plans.append, qos_for(names.PLAN))
        p.create_subscription(Path, names.PLAN_PATH, self.paths.append, qos_for(names.PLAN_PATH))
        p.create_subscription(
            JointTrajectory,
            names.BALANCE_COMMAND,
            self.commands.append,
            qos_for(names.BALANCE_COMMAND),
        )
        p.create_subscription(
            DiagnosticArray, names.DIAGNOSTICS, self.diags.append, qos_for(names.DIAGNOSTICS)
        )
        self.pub_goal = p.create_publisher(PoseStamped, names.GOAL_POSE, qos_for(names.GOAL_POSE))
        self.pub_com = p.create_publisher(JointState, names.COM_STATE, qos_for(names.COM_STATE))
        self.pub_plan = p.create_publisher(JointTrajectory, names.PLAN, qos_for(names.PLAN))
        pub_clock = p.create_publisher(Clock, names.CLOCK, qos_for(names.CLOCK))
        spin_until(self.ex, lambda: False, 0.3)  # discovery
        pub_clock.publish(Clock(clock=cv.ns_to_time_msg(SIM_NOW_NS)))
        assert spin_until(
            self.ex, lambda: self.node.get_clock().now().nanoseconds == SIM_NOW_NS, 5.0
        )

    def spin(self, done, timeout_s: float = 10.0) -> bool:
        return spin_until(self.ex, done, timeout_s)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()
        rclpy.try_shutdown(context=self.ctx)

    def statuses(self, name: str):
        return [s for d in self.diags for s in d.status if s.name == name]


def _goal(x: float, y: float, yaw: float = 0.0, frame: str = "odom") -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame  # stamp 0: now (as ``ros2 topic pub`` sends)
    msg.pose.position.x = x
    msg.pose.position.y = y
    msg.pose.orientation.w = math.cos(yaw / 2)
    msg.pose.orientation.z = math.sin(yaw / 2)
    return msg


def _com(stamp_ns: int, X: np.ndarray, planar: bool = False) -> JointState:
    return cv.com_state_to_msg(ComState(stamp_ns=stamp_ns, state=X, planar=planar))


@pytest.fixture
def planner_harness():
    h = Harness(PlannerNode)
    yield h
    h.close()


def test_planner_node_plans_on_goal_and_rejects_bad_goals(planner_harness) -> None:
    h = planner_harness
    X = np.zeros(8)
    h.pub_com.publish(_com(2_000_000_000, X))
    h.spin(lambda: h.node.scheduler.com is not None, 5.0)
    h.pub_goal.publish(_goal(2.0, 0.0))
    assert h.spin(lambda: len(h.plans) == 1 and len(h.paths) == 1, 20.0)
    plan = cv.plan_from_msg(h.plans[0])
    # a wall-stamped goal: planned from the newest com state for a start plan_lead_s (1.5 s) later
    assert plan.stamp_ns == 3_500_000_000 and len(plan) == 201
    assert list(h.plans[0].joint_names) == list(names.PLAN_JOINTS)
    assert abs(plan.states[-1, 6] - 2.0) < 0.01 and abs(plan.states[-1, 7]) < 0.01
    assert len(h.paths[0].poses) == 201 and h.paths[0].header.frame_id == "odom"
    assert h.spin(lambda: len(h.statuses(names.DIAG_PLANNER)) >= 1, 5.0)
    ok = h.statuses(names.DIAG_PLANNER)[-1]
    assert status_level(ok) == DiagLevel.OK
    values = status_values(ok)
    assert float(values["solve_time_ms"]) > 0.0 and int(values["iterations"]) >= 1

    for bad in (_goal(float("nan"), 0.0), _goal(1.0, 0.0, frame="map"), _goal(30.0, 0.0)):
        before = len(h.statuses(names.DIAG_PLANNER_INPUT))
        h.pub_goal.publish(bad)
        # a WARN among the statuses after it (the reporter's periodic OK may come between)
        assert h.spin(
            lambda b=before: any(
                status_level(s) == DiagLevel.WARN for s in h.statuses(names.DIAG_PLANNER_INPUT)[b:]
            ),
            10.0,
        )
    h.spin(lambda: False, 0.3)
    assert len(h.plans) == 1  # the old plan stays


def _core_plan():
    planner = DdpPlanner(WipParameters(), PlannerSettings(final_time_s=4.0), planar=False)
    return planner.model, planner.plan(np.zeros(8), planner.goal_state(1.0))


def test_tvlqr_node_answers_period_boundaries_deterministically() -> None:
    model, plan = _core_plan()
    gains = tvlqr_along_plan(model, plan, TvlqrSettings())
    plan_stamp = 5_000_000_000
    h = Harness(lambda **kw: TvlqrNode(parameter_overrides=[NO_MONITOR], **kw))
    try:
        # before any plan: station keeping ("hold") at the first state
        h.pub_com.publish(_com(plan_stamp - 200_000_000, np.zeros(8)))
        assert h.spin(lambda: len(h.commands) == 1, 5.0)
        h.pub_plan.publish(cv.plan_to_msg(plan_to_wip_plan(plan, plan_stamp, "odom")))
        assert h.spin(lambda: h.node.has_plan, 5.0)
        rng = np.random.default_rng(0)
        sent = {}
        for k in range(31):  # 0 .. 0.3 s every 0.01 s
            stamp = plan_stamp + k * 10_000_000
            X, _ = gains.nominal(k * 0.01)
            X = X + rng.normal(scale=0.01, size=8)
            sent[stamp] = X
            h.pub_com.publish(_com(stamp, X))
            h.spin(lambda: False, 0.005)
        assert h.spin(lambda: len(h.commands) == 5, 10.0)
        h.spin(lambda: False, 0.3)
        assert len(h.commands) == 5
        for msg in h.commands[1:]:
            cmd = cv.balance_command_from_msg(msg)
            assert cmd.stamp_ns in (plan_stamp + k * 100_000_000 for k in range(4))
            t = (cmd.stamp_ns - plan_stamp) * 1e-9
            X = cv.com_state_from_msg(_com(cmd.stamp_ns, sent[cmd.stamp_ns])).state
            u = gains.control(t, X)
            assert cmd.theta_ddot_rad_s2 == pytest.approx(u[0], rel=1e-12, abs=1e-12)
            assert cmd.tau0_nm == pytest.approx(u[1], rel=1e-12, abs=1e-12)
            assert cmd.theta_rad == pytest.approx(X[2], abs=1e-15)
        # a non-finite com state is rejected, no command
        bad = _com(plan_stamp + 400_000_000, np.zeros(8))
        bad.position[2] = float("nan")
        h.pub_com.publish(bad)
        assert h.spin(lambda: len(h.statuses(names.DIAG_TVLQR_INPUT)) >= 1, 5.0)
        assert len(h.commands) == 5
    finally:
        h.close()


def test_mpc_node_answers_every_10ms_with_the_mpc_core() -> None:
    model, plan = _core_plan()
    plan_stamp = 1_000_000_000
    h = Harness(lambda **kw: MpcNode(**kw))
    try:
        h.pub_plan.publish(cv.plan_to_msg(plan_to_wip_plan(plan, plan_stamp, "odom")))
        assert h.spin(lambda: h.node.has_plan, 5.0)
        mpc = MpcController(model, plan, MpcSettings())
        expected = []
        for k in range(5):
            X, _ = plan.sample(k * 0.01)
            expected.append(mpc.control(k * 0.01, X))
            h.pub_com.publish(_com(plan_stamp + k * 10_000_000, X))
            h.spin(lambda: False, 0.01)
        assert h.spin(lambda: len(h.commands) == 5, 10.0)
        for msg, u in zip(h.commands, expected, strict=True):
            cmd = cv.balance_command_from_msg(msg)
            assert cmd.theta_ddot_rad_s2 == pytest.approx(u[0], rel=1e-9, abs=1e-9)
    finally:
        h.close()


def test_nodes_accept_parameter_overrides() -> None:
    h = Harness(
        lambda **kw: TvlqrNode(
            parameter_overrides=[Parameter("control_period_s", value=0.05), NO_MONITOR], **kw
        )
    )
    try:
        assert h.node.period_ns == 50_000_000
    finally:
        h.close()


@pytest.mark.parametrize(
    "module", ["wip_planner.planner_node", "wip_tvlqr.tvlqr_node", "wip_tvlqr.mpc_node"]
)
def test_help_exits_zero_without_starting_dds(module: str) -> None:
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout and "--params-file" in out.stdout


def test_goal_publisher_waits_for_the_planner_not_any_subscriber():
    """bringup's monitor subscribes /goal_pose too: a goal sent when only it listens would be
    lost for the planner (seen once in CI), so the publisher waits for the planner's node."""
    from wip_sim_bridge.bringup.goal_publisher_node import GoalPublisherNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        goal = {"goal_x": [1.0], "goal_y": [0.0], "goal_yaw": [0.0], "at_sim_times": [0.0]}
        pub = GoalPublisherNode(
            context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in goal.items()]
        )
        other = rclpy.create_node("wip_bringup", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        for n in (pub, other):
            ex.add_node(n)
        qos = qos_for(names.GOAL_POSE)
        other.create_subscription(PoseStamped, names.GOAL_POSE, lambda m: None, qos)
        spin_until(ex, lambda: pub.pub.get_subscription_count() == 1, 10.0)
        spin_until(ex, lambda: False, 0.3)
        assert not pub.subscribers_ready() and not pub.done  # only the monitor listens
        planner = rclpy.create_node(names.PLANNER_NODE, context=ctx)
        got: list[PoseStamped] = []
        planner.create_subscription(PoseStamped, names.GOAL_POSE, got.append, qos)
        ex.add_node(planner)
        assert spin_until(ex, lambda: bool(got), 10.0) and pub.done
        assert got[0].pose.position.x == 1.0 and got[0].header.frame_id == names.ODOM_FRAME
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.dds
@pytest.mark.parametrize(
    ("module", "parameter", "message"),
    [
        ("wip_wbc.wbc_node", "controller:=foo", "controller must be one of"),
        ("wip_wbc.wbc_node", "control_period_s:=abc", "expecting type 'DOUBLE'"),
        ("wip_tvlqr.tvlqr_node", "model_file:=missing.yaml", "config file not found"),
    ],
)
def test_a_bad_parameter_is_one_fatal_line_and_exit_code_1(
    module: str, parameter: str, message: str
) -> None:
    """What ``ros2 run`` users see for a wrong parameter: a FATAL log line naming it, exit code
    1, no Python traceback (``run_node``)."""
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", module, "--ros-args", "-p", parameter],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 1, out.stderr
    assert "[FATAL]" in out.stderr and "cannot start" in out.stderr and message in out.stderr
    assert "Traceback" not in out.stderr, out.stderr


# --- stamps are inputs too (issue 14, item 2) --------------------------------------------------

WALL_NS = 1_797_530_497_000_000_000
"""A wall-clock stamp (late 2026): what a node without use_sim_time stamps with."""


def _counts(h: Harness) -> dict[str, int]:
    return dict(h.node.inputs.rejections.counts)


def test_planner_rejects_future_and_wrong_clock_goals_and_com_states(planner_harness) -> None:
    """A com state 1000 s ahead or from the wall clock never becomes the state plans start
    from; a goal 1000 s ahead or wall-clock stamped is not planned; a goal stamped now is."""
    h = planner_harness
    t = SIM_NOW_NS - 100_000_000
    h.pub_com.publish(_com(t, np.zeros(8)))
    h.pub_com.publish(_com(SIM_NOW_NS + 1000 * 10**9, np.full(8, 0.5)))
    h.pub_com.publish(_com(WALL_NS, np.full(8, 0.5)))
    for stamp in (SIM_NOW_NS + 1000 * 10**9, WALL_NS):
        goal = _goal(1.0, 0.0)
        goal.header.stamp = cv.ns_to_time_msg(stamp)
        h.pub_goal.publish(goal)
    h.spin(lambda: False, 1.0)  # delivered (and planned, if it were accepted)
    assert h.plans == [] and h.node.scheduler.com.stamp_ns == t
    goal = _goal(1.0, 0.0)
    goal.header.stamp = cv.ns_to_time_msg(SIM_NOW_NS)
    h.pub_goal.publish(goal)
    assert h.spin(lambda: len(h.plans) == 1, 20.0)
    plan = cv.plan_from_msg(h.plans[0])
    # planned from the real com state: its start plan_lead_s (1.5 s) after it, from its state
    assert plan.stamp_ns == t + 1_500_000_000
    np.testing.assert_array_equal(plan.states[0], np.zeros(8))
    counts = _counts(h)
    print(f"\nrejected: {counts}")
    assert counts == {
        "wip/com_state: future": 1,
        "wip/com_state: wrong_clock": 1,
        "goal_pose: future": 1,
        "goal_pose: wrong_clock": 1,
    }
    assert h.spin(lambda: bool(h.statuses(names.DIAG_PLANNER_INPUT)), 5.0)
    warn = h.statuses(names.DIAG_PLANNER_INPUT)[0]
    assert status_level(warn) == DiagLevel.WARN and "rejected goal_pose" in warn.message
    # the reports return to OK once nothing more is rejected
    assert h.spin(lambda: status_level(h.statuses(names.DIAG_PLANNER_INPUT)[-1]) == 0, 5.0)


def test_tvlqr_node_rejects_a_future_com_state_and_keeps_answering() -> None:
    """A com state 1000 s ahead is rejected: admitted, it would take the period counter with
    it, every later boundary state would be 'already answered' and no balance command come."""
    h = Harness(lambda **kw: TvlqrNode(parameter_overrides=[NO_MONITOR], **kw))
    try:
        t0 = SIM_NOW_NS - 500_000_000
        h.pub_com.publish(_com(t0, np.zeros(8)))
        assert h.spin(lambda: len(h.commands) == 1, 5.0)
        h.pub_com.publish(_com(SIM_NOW_NS + 1000 * 10**9, np.zeros(8)))
        h.spin(lambda: False, 0.3)
        h.pub_com.publish(_com(t0 + 100_000_000, np.zeros(8)))
        h.pub_com.publish(_com(t0 + 50_000_000, np.zeros(8)))  # backwards
        assert h.spin(lambda: len(h.commands) == 2, 5.0)
        h.spin(lambda: False, 0.3)
        stamps = [cv.balance_command_from_msg(m).stamp_ns for m in h.commands]
        assert stamps == [t0, t0 + 100_000_000]
        counts = _counts(h)
        print(f"\nrejected: {counts}")
        assert counts == {"wip/com_state: future": 1, "wip/com_state: backwards": 1}
        assert h.spin(lambda: bool(h.statuses(names.DIAG_TVLQR_INPUT)), 5.0)
        assert status_level(h.statuses(names.DIAG_TVLQR_INPUT)[0]) == DiagLevel.WARN
    finally:
        h.close()


def test_tvlqr_node_takes_a_plan_starting_ahead_and_rejects_one_beyond_plan_max_lead() -> None:
    """A plan's stamp is its start, ahead of the clock by design (the planner's plans start
    ``plan_lead_s`` = 1.5 s after their state): it is taken; one starting beyond
    ``plan_max_lead_s`` (10 s) is rejected as future."""
    _, plan = _core_plan()
    h = Harness(lambda **kw: TvlqrNode(parameter_overrides=[NO_MONITOR], **kw))
    try:
        far = SIM_NOW_NS + 100 * 10**9
        h.pub_plan.publish(cv.plan_to_msg(plan_to_wip_plan(plan, far, "odom")))
        assert h.spin(lambda: _counts(h) == {"wip/plan: future": 1}, 5.0), _counts(h)
        assert not h.node.has_plan
        ahead = SIM_NOW_NS + 1_500_000_000
        h.pub_plan.publish(cv.plan_to_msg(plan_to_wip_plan(plan, ahead, "odom")))
        assert h.spin(lambda: h.node.has_plan, 5.0), _counts(h)
        assert h.node.schedule.next_stamp_ns == ahead
        assert _counts(h) == {"wip/plan: future": 1}
    finally:
        h.close()
