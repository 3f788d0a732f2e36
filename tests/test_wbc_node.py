"""wbc_node: --help without DDS, and over DDS (loopback): one effort command per joined state,
stamped with it; com_state; rejected targets; stale states stop the output."""

import math
import subprocess
import sys

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from wip_msgs_py.diagnostics import DiagLevel, status_level, status_values
from wip_msgs_py.qos import topic_specs
from wip_msgs_py.sync_ros import spin_until
from wip_msgs_py.values import BalanceCommand, ImuReading
from wip_sim_bridge.simulator import SimOptions, Simulator
from wip_wbc.model import FullBodyModel
from wip_wbc.wbc_node import WbcNode

from wip_msgs_py import conversions as cv
from wip_msgs_py import names


def test_help_exits_zero_without_dds():
    r = subprocess.run(
        [sys.executable, "-m", "wip_wbc.wbc_node", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0 and "stale_timeout_s" in r.stdout


class Harness:
    def __init__(self, **params):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        overrides = [
            Parameter(k, value=v)
            for k, v in {
                "robot": "krang_planar",
                "use_sim_time": True,
                "com_state_period_s": 0.0,  # a com state for every state
                **params,
            }.items()
        ]
        self.wbc = WbcNode(context=self.ctx, parameter_overrides=overrides)
        self.node = rclpy.create_node("wbc_test_peer", context=self.ctx)
        specs = topic_specs()

        def pub(topic):
            return self.node.create_publisher(specs[topic].msg_type, topic, specs[topic].qos)

        self.pubs = {
            t: pub(t)
            for t in (names.JOINT_STATES, names.IMU, names.BALANCE_COMMAND, names.LEFT_HAND_TARGET)
        }
        self.clock_pub = self.node.create_publisher(Clock, names.CLOCK, specs[names.CLOCK].qos)
        self.efforts, self.coms, self.diags = [], [], []
        for topic, store in (
            (names.EFFORT_COMMAND, self.efforts),
            (names.COM_STATE, self.coms),
            (names.DIAGNOSTICS, self.diags),
        ):
            self.node.create_subscription(
                specs[topic].msg_type, topic, store.append, specs[topic].qos
            )
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.wbc)
        self.ex.add_node(self.node)
        self.sim = Simulator(SimOptions(robot="krang_planar"))
        assert self.spin(lambda: all(p.get_subscription_count() > 0 for p in self.pubs.values()))

    def spin(self, done, timeout_s=10.0):
        return spin_until(self.ex, done, timeout_s, poll_s=0.01)

    def clock(self, t_ns):
        self.clock_pub.publish(Clock(clock=cv.ns_to_time_msg(t_ns)))
        self.spin(lambda: self.wbc.get_clock().now().nanoseconds == t_ns, 5.0)

    def publish_state(self, t_ns):
        r = self.sim.read_sensors()
        js = JointState(
            header=cv.make_header(t_ns),
            name=list(r.joint_names),
            position=r.joint_positions.tolist(),
            velocity=r.joint_velocities.tolist(),
            effort=[0.0] * len(r.joint_names),
        )
        imu = cv.imu_to_msg(
            ImuReading(
                t_ns,
                names.BASE_LINK_FRAME,
                r.imu_orientation_wxyz,
                r.imu_angular_velocity,
                r.imu_linear_acceleration,
            )
        )
        self.pubs[names.JOINT_STATES].publish(js)
        self.pubs[names.IMU].publish(imu)

    def close(self):
        self.ex.shutdown()
        self.wbc.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def harness():
    h = Harness()
    yield h
    h.close()


@pytest.mark.dds
def test_effort_answers_each_state_and_rejects_bad_targets(harness):
    h = harness
    for k in range(3):
        t_ns = 1_000_000_000 + k * 2_000_000
        h.clock(t_ns)
        h.pubs[names.BALANCE_COMMAND].publish(
            cv.balance_command_to_msg(BalanceCommand(t_ns, 0.0, 0.0, 0.0))
        )
        h.publish_state(t_ns)
        assert h.spin(lambda n=k: len(h.efforts) > n and len(h.coms) > n)
        eff = h.efforts[-1]
        assert cv.time_msg_to_ns(eff.header.stamp) == t_ns
        assert cv.time_msg_to_ns(h.coms[-1].header.stamp) == t_ns
        assert list(eff.name) == list(h.wbc.model.actuated_joint_names)
        assert all(math.isfinite(e) for e in eff.effort)
        tau = np.array(eff.effort)
        h.sim.apply_effort(tau)
        h.sim.step(2)
    # a non-finite target is rejected, counted, and the target is unchanged
    before = h.wbc.controller.hand_target("hand").copy()
    bad = PoseStamped(header=cv.make_header(0, "frame0"))
    bad.pose.position.x = float("nan")
    bad.pose.orientation.w = 1.0
    h.pubs[names.LEFT_HAND_TARGET].publish(bad)
    assert h.spin(lambda: h.wbc.rejected.get("hand target", 0) == 1)
    wrong_frame = PoseStamped(header=cv.make_header(0, "map"))
    wrong_frame.pose.orientation.w = 1.0
    h.pubs[names.LEFT_HAND_TARGET].publish(wrong_frame)
    assert h.spin(lambda: h.wbc.rejected.get("hand target", 0) == 2)
    np.testing.assert_array_equal(h.wbc.controller.hand_target("hand"), before)
    # a valid target in frame 0 is applied with the next state's tick
    good = PoseStamped(header=cv.make_header(0, "frame0"))
    good.pose.position.x, good.pose.position.z = 0.5, 0.9
    good.pose.orientation.w = 1.0
    h.pubs[names.LEFT_HAND_TARGET].publish(good)
    assert h.spin(lambda: bool(h.wbc._new_targets))
    np.testing.assert_array_equal(h.wbc.controller.hand_target("hand"), before)
    t_ns = 1_000_000_000 + 3 * 2_000_000
    h.clock(t_ns)
    h.publish_state(t_ns)
    assert h.spin(lambda: len(h.efforts) > 3)
    assert h.wbc.controller.hand_target("hand")[0, 3] == 0.5


@pytest.mark.dds
def test_com_state_throttled_to_its_period():
    """With com_state_period_s = 10 ms and states every 2 ms, only the states at multiples of
    10 ms get a com state; every state still gets its effort command."""
    h = Harness(com_state_period_s=0.01)
    try:
        stamps = [1_000_000_000 + k * 2_000_000 for k in range(11)]
        for k, t_ns in enumerate(stamps):
            h.clock(t_ns)
            h.publish_state(t_ns)
            assert h.spin(lambda n=k: len(h.efforts) > n)
        assert h.spin(lambda: len(h.coms) >= 3, 2.0)
        h.spin(lambda: False, 0.2)  # nothing more arrives
        assert [cv.time_msg_to_ns(m.header.stamp) for m in h.coms] == stamps[::5]
        assert [cv.time_msg_to_ns(m.header.stamp) for m in h.efforts] == stamps
    finally:
        h.close()


@pytest.mark.dds
def test_com_state_at_boundaries_counts_for_the_throttle():
    """With a 10 ms high level, the com state a boundary state gets while the wbc waits for
    the balance command is that period's one: no second com state in the period."""
    h = Harness(com_state_period_s=0.01, balance_period_s=0.01, balance_wait_s=5.0)
    try:
        stamps = [1_000_000_000 + k * 2_000_000 for k in range(11)]
        for k, t_ns in enumerate(stamps):
            h.clock(t_ns)
            h.publish_state(t_ns)
            if t_ns % 10_000_000 == 0:  # the wbc asks the high level, which answers
                assert h.spin(lambda t=t_ns: any(_stamp(m) == t for m in h.coms))
                h.pubs[names.BALANCE_COMMAND].publish(
                    cv.balance_command_to_msg(BalanceCommand(t_ns, 0.0, 0.0, 0.0))
                )
            assert h.spin(lambda n=k: len(h.efforts) > n)
        h.spin(lambda: False, 0.2)
        assert [_stamp(m) for m in h.coms] == stamps[::5]
        assert [_stamp(m) for m in h.efforts] == stamps
    finally:
        h.close()


def _stamp(msg) -> int:
    return cv.time_msg_to_ns(msg.header.stamp)


@pytest.mark.dds
def test_stale_state_stops_output_with_error(harness):
    h = harness
    h.clock(2_000_000_000)
    h.publish_state(1_000_000_000)  # 1 s old, timeout 0.05 s
    assert h.spin(lambda: h.wbc.rejected.get("stale state", 0) == 1)
    assert h.spin(
        lambda: any(
            status_level(s) == 2 and "stale" in s.message for d in h.diags for s in d.status
        )
    )
    assert h.efforts == []
    assert isinstance(h.diags[-1], DiagnosticArray)
    assert "rejected_stale state" in status_values(h.diags[-1].status[0])


@pytest.mark.dds
def test_balance_command_propagated_inside_the_period_and_com_state_from_the_tick(harness):
    """A command stamped t_k answers the states after it with theta_ref = theta_k + theta_dot_k h
    + theta_ddot h^2 / 2 and theta_dot_ref = theta_dot_k + theta_ddot h (h = t - t_k); the
    com_state carries the controller's own eq.-(5) theta and theta_dot of that tick."""
    h = harness
    t_k = 3_000_000_000
    theta_k, theta_dot_k, theta_ddot = 0.01, 0.2, 3.0
    h.clock(t_k)
    h.pubs[names.BALANCE_COMMAND].publish(
        cv.balance_command_to_msg(BalanceCommand(t_k, theta_k, theta_dot_k, theta_ddot))
    )
    assert h.spin(lambda: len(h.wbc._balance) == 1)
    bal = h.wbc.controller.stack["balance"]
    for k in range(3):
        t_ns = t_k + k * 4_000_000
        h.clock(t_ns)
        h.publish_state(t_ns)
        assert h.spin(lambda n=k: len(h.efforts) > n and len(h.coms) > n)
        dt = k * 4e-3
        assert bal.theta_ref == pytest.approx(theta_k + theta_dot_k * dt + 0.5 * theta_ddot * dt**2)
        assert bal.theta_dot_ref == pytest.approx(theta_dot_k + theta_ddot * dt)
        assert bal.theta_ddot_ref == theta_ddot
        out = h.wbc._last_out[0]
        com = cv.com_state_from_msg(h.coms[-1])
        assert com.theta == out.theta and com.theta_dot == out.theta_dot
        assert math.isfinite(out.theta) and out.com_in_frame0.shape == (3,)


@pytest.mark.dds
def test_payload_parameters_put_the_payload_in_the_controllers_model():
    """``payload_*``: a 2 kg tool 0.1 m along the hand's z is part of eqs. 1-5 (the lumped body
    gains its mass); a bad value is refused when the node starts."""
    com, inertia = [0.0, 0.0, 0.1], [float(v) for v in (1e-3 * np.eye(3)).reshape(-1)]
    h = Harness(
        payload_frame="hand", payload_mass_kg=2.0, payload_com_m=com, payload_inertia_kgm2=inertia
    )
    try:
        state = h.sim.full_state()
        bare = FullBodyModel.load("krang_planar").lumped_body(state)
        assert h.wbc.model.lumped_body(state).body_mass == pytest.approx(bare.body_mass + 2.0)
        assert h.wbc.controller.model is h.wbc.model
    finally:
        h.close()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        bad = {"robot": "krang_planar", "payload_frame": "hand", "payload_mass_kg": -1.0}
        overrides = [Parameter(k, value=v) for k, v in bad.items()]
        with pytest.raises(ValueError, match="positive mass"):
            WbcNode(context=ctx, parameter_overrides=overrides)
    finally:
        rclpy.try_shutdown(context=ctx)


def _high_level(h) -> list[tuple[int, int, str, dict]]:
    """(stamp, level, message, values) of every ``wip_wbc: high level`` status received."""
    return [
        (_stamp(d), status_level(s), s.message, status_values(s))
        for d in h.diags
        for s in d.status
        if s.name == names.DIAG_WBC_HIGH_LEVEL
    ]


@pytest.mark.dds
def test_stale_high_level_holds_theta_zero_with_warn_then_recovers(harness):
    """The balance commands stop (a paused high level): while the newest is at most
    balance_timeout_s (0.3 s) old it is propagated; older, the wbc holds theta_ref = 0 (no
    quadratic drift of the propagation) and reports WARN with the age; a fresh command ends it
    (OK) and is tracked again."""
    h = harness
    t0, period = 2_000_000_000, 20_000_000
    theta_ddot = 0.5
    h.clock(t0)
    h.pubs[names.BALANCE_COMMAND].publish(
        cv.balance_command_to_msg(BalanceCommand(t0, 0.0, 0.0, theta_ddot))
    )
    assert h.spin(lambda: len(h.wbc._balance) == 1)
    bal = h.wbc.controller.stack["balance"]
    refs = []
    for k in range(26):  # 0 .. 0.5 s, no new command
        t_ns = t0 + k * period
        h.clock(t_ns)
        h.publish_state(t_ns)
        assert h.spin(lambda n=k: len(h.efforts) > n)
        refs.append((k * period, bal.theta_ref, bal.theta_ddot_ref))
    fresh = [(th, r) for age, th, r in refs if age <= 300_000_000]
    stale = [(th, r) for age, th, r in refs if age > 300_000_000]
    h_s = np.array([age for age, _, _ in refs if age <= 300_000_000]) * 1e-9
    np.testing.assert_allclose([th for th, _ in fresh], 0.5 * theta_ddot * h_s**2)  # propagated
    assert all(r == theta_ddot for _, r in fresh)
    assert stale and all(th == 0.0 and r == 0.0 for th, r in stale)  # COM above the axle
    assert h.wbc.high_level_stale_events == 1
    assert h.spin(lambda: any(lvl == DiagLevel.WARN for _, lvl, _, _ in _high_level(h)))
    stamp, _, message, values = next(r for r in _high_level(h) if r[1] == DiagLevel.WARN)
    assert stamp == t0 + 16 * period  # the first state more than 0.3 s after the command
    assert "holding theta = 0" in message and float(values["balance_age_s"]) == pytest.approx(0.32)
    # the high level answers again: OK, its command tracked
    t_ns = t0 + 26 * period
    h.clock(t_ns)
    h.pubs[names.BALANCE_COMMAND].publish(
        cv.balance_command_to_msg(BalanceCommand(t_ns, 0.0, 0.0, -0.25))
    )
    assert h.spin(lambda: len(h.wbc._balance) == 2)
    h.publish_state(t_ns)
    assert h.spin(lambda: len(h.efforts) > 26)
    assert bal.theta_ddot_ref == -0.25
    assert h.spin(lambda: _high_level(h)[-1][1] == DiagLevel.OK)
    assert all(math.isfinite(e) for m in h.efforts for e in m.effort)


@pytest.mark.dds
def test_waiting_at_a_boundary_for_a_paused_high_level_is_reported():
    """Lockstep: at a balance_period_s boundary the wbc waits for that stamp's command (nothing
    moves meanwhile); once the wait exceeds balance_timeout_s wall seconds it reports WARN, and
    OK again when the command comes and the state is answered."""
    h = Harness(balance_period_s=0.01, balance_wait_s=30.0, balance_timeout_s=0.2)
    try:
        t_ns = 1_000_000_000
        h.clock(t_ns)
        h.publish_state(t_ns)
        assert h.spin(lambda: any(_stamp(m) == t_ns for m in h.coms))  # asks the high level
        assert h.spin(
            lambda: any(
                lvl == DiagLevel.WARN and "waiting" in msg for _, lvl, msg, _ in _high_level(h)
            ),
            5.0,
        )
        warn = next(r for r in _high_level(h) if "waiting" in r[2])
        assert warn[0] == t_ns and float(warn[3]["waited_s"]) > 0.2
        assert h.efforts == []  # still waiting: the state is not answered
        h.pubs[names.BALANCE_COMMAND].publish(
            cv.balance_command_to_msg(BalanceCommand(t_ns, 0.0, 0.0, 0.0))
        )
        assert h.spin(lambda: len(h.efforts) == 1)
        assert h.spin(lambda: _high_level(h)[-1][1] == DiagLevel.OK)
    finally:
        h.close()
