"""wbc_node: --help without DDS, and over DDS (loopback): one effort command per joined state,
stamped with it; com_state; rejected targets; stale states stop the output."""

import math
import subprocess
import sys
import time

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
from wip_sim_bridge.sim.simulator import SimOptions, Simulator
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
        self.pubs[names.JOINT_STATES].publish(js)
        self.pubs[names.IMU].publish(_imu(self, t_ns))

    def close(self):
        self.ex.shutdown()
        self.wbc.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def _imu(h: Harness, t_ns: int):
    """The /imu/data of the harness simulator's state, stamped ``t_ns``."""
    r = h.sim.read_sensors()
    return cv.imu_to_msg(
        ImuReading(
            t_ns,
            names.BASE_LINK_FRAME,
            r.imu_orientation_wxyz,
            r.imu_angular_velocity,
            r.imu_linear_acceleration,
        )
    )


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
    counts = h.wbc.inputs.rejections.counts
    before = h.wbc.controller.hand_target("hand").copy()
    bad = PoseStamped(header=cv.make_header(0, "frame0"))
    bad.pose.position.x = float("nan")
    bad.pose.orientation.w = 1.0
    h.pubs[names.LEFT_HAND_TARGET].publish(bad)
    assert h.spin(lambda: counts.get("wbc/left_hand/target: non_finite", 0) == 1)
    wrong_frame = PoseStamped(header=cv.make_header(0, "map"))
    wrong_frame.pose.orientation.w = 1.0
    h.pubs[names.LEFT_HAND_TARGET].publish(wrong_frame)
    assert h.spin(lambda: counts.get("wbc/left_hand/target: wrong_frame", 0) == 1)
    np.testing.assert_array_equal(h.wbc.controller.hand_target("hand"), before)
    # a valid target in frame 0 (within the target limits) is applied with the next state's tick
    x, _, z = h.wbc.targets.nominal("hand")[:3, 3] + [0.05, 0.0, 0.0]
    good = PoseStamped(header=cv.make_header(0, "frame0"))
    good.pose.position.x, good.pose.position.z = x, z
    good.pose.orientation.w = 1.0
    h.pubs[names.LEFT_HAND_TARGET].publish(good)
    assert h.spin(lambda: bool(h.wbc._new_targets))
    np.testing.assert_array_equal(h.wbc.controller.hand_target("hand"), before)
    t_ns = 1_000_000_000 + 3 * 2_000_000
    h.clock(t_ns)
    h.publish_state(t_ns)
    assert h.spin(lambda: len(h.efforts) > 3)
    assert h.wbc.controller.hand_target("hand")[0, 3] == x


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
    assert h.spin(lambda: h.wbc.inputs.rejections.counts.get("state: stale", 0) == 1)
    assert h.spin(
        lambda: any(
            status_level(s) == 2 and "stale" in s.message for d in h.diags for s in d.status
        )
    )
    assert h.efforts == []
    assert isinstance(h.diags[-1], DiagnosticArray)
    inputs = [s for s in h.diags[-1].status if s.name == names.DIAG_WBC_INPUT]
    assert status_values(inputs[0])["rejected: state: stale"] == "1"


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
    assert h.spin(lambda: len(h.wbc.balance) == 1)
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
    assert h.spin(lambda: len(h.wbc.balance) == 1)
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
    assert h.wbc.balance.stale_events == 1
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
    assert h.spin(lambda: len(h.wbc.balance) == 2)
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


# --- stamps and second publishers (issue 14, item 2) -------------------------------------------

WALL_NS = 1_797_530_497_000_000_000
"""A wall-clock stamp (late 2026): what a node without use_sim_time stamps with."""


def _joint_state(h: Harness, t_ns: int, joint_names=None, shift: float = 0.0) -> JointState:
    """A JointState of the harness simulator's state, stamped ``t_ns`` (names, positions
    shifted by ``shift`` rad, for a second publisher)."""
    r = h.sim.read_sensors()
    return JointState(
        header=cv.make_header(t_ns),
        name=list(joint_names or r.joint_names),
        position=(r.joint_positions + shift).tolist(),
        velocity=r.joint_velocities.tolist(),
        effort=[0.0] * len(r.joint_names),
    )


class Hostile(dict):
    """A second node's publishers on /joint_states and /wip/balance_command, by topic."""

    def __init__(self, h: Harness) -> None:
        super().__init__()
        self.h = h
        self.node = rclpy.create_node("hostile", context=h.ctx)
        h.ex.add_node(self.node)
        specs = topic_specs()
        for t in (names.JOINT_STATES, names.BALANCE_COMMAND):
            self[t] = self.node.create_publisher(specs[t].msg_type, t, specs[t].qos)
        assert h.spin(lambda: all(p.get_subscription_count() > 0 for p in self.values()))

    def leave(self) -> None:
        """The node goes away (its publishers with it)."""
        if self.node is not None:
            self.h.ex.remove_node(self.node)
            self.node.destroy_node()
            self.node = None


@pytest.fixture
def hostile(harness):
    """A second node publishing on /joint_states (and /wip/balance_command)."""
    node = Hostile(harness)
    yield node
    node.leave()


def _input_statuses(h: Harness):
    return [s for d in h.diags for s in d.status if s.name == names.DIAG_WBC_INPUT]


def _answer(h: Harness, t_ns: int, n: int) -> None:
    """Clock and state at ``t_ns``; assert the n-th effort command answers it."""
    h.clock(t_ns)
    h.publish_state(t_ns)
    assert h.spin(lambda: len(h.efforts) >= n, 5.0), f"no effort for the state at {t_ns} ns"
    assert _stamp(h.efforts[-1]) == t_ns


@pytest.mark.dds
def test_one_wall_clock_joint_state_is_rejected_and_moves_nothing(harness, hostile):
    """One /joint_states stamped with the wall clock (a node without use_sim_time): rejected
    as wrong_clock, one log line; the node's now does not move, the next real state is
    answered (judged against it, each would be '1797530497 s old': no more commands)."""
    h = harness
    t0 = 1_000_000_000
    _answer(h, t0, 1)
    hostile[names.JOINT_STATES].publish(_joint_state(h, WALL_NS))
    h.spin(lambda: False, 0.3)  # delivered
    for k in range(1, 4):
        _answer(h, t0 + k * 10_000_000, k + 1)
    counts = h.wbc.inputs.rejections.counts
    print(f"\nrejected: {dict(counts)}")
    assert counts == {"joint_states: wrong_clock": 1}
    assert h.wbc._now_ns() == t0 + 30_000_000


@pytest.mark.dds
def test_wrong_joint_names_never_join_a_state(harness, hostile):
    """A second publisher's /joint_states with other joint names, stamped like the real state
    and there before its IMU: rejected before the stamp join (it would displace the real one
    and the state be lost), the real state is answered."""
    h = harness
    t0 = 1_000_000_000
    _answer(h, t0, 1)
    period = 10_000_000
    wrong = [f"{n}_other" for n in h.wbc.model.actuated_joint_names]
    for k in range(1, 6):
        t_ns = t0 + k * period
        h.clock(t_ns)
        h.pubs[names.JOINT_STATES].publish(_joint_state(h, t_ns))
        h.spin(lambda: False, 0.05)
        hostile[names.JOINT_STATES].publish(_joint_state(h, t_ns, wrong))
        h.spin(lambda: False, 0.05)
        h.pubs[names.IMU].publish(_imu(h, t_ns))
        assert h.spin(lambda n=k: len(h.efforts) > n, 5.0), f"no effort at {t_ns} ns"
        assert _stamp(h.efforts[-1]) == t_ns
    counts = h.wbc.inputs.rejections.counts
    print(f"\nrejected: {dict(counts)}")
    assert counts == {"joint_states: unknown_joint": 5}


@pytest.mark.dds
def test_a_second_publisher_ahead_within_the_tolerance_locks_nothing_out(harness, hostile):
    """Right names, stamped 35 ms ahead of the real state (within the 50 ms tolerance): the
    real states that follow are not 'backwards' (no lockout: in lockstep that would stall the
    sim), and the input status reports the second publisher (WARN)."""
    h = harness
    t0 = 1_000_000_000
    period = 10_000_000
    _answer(h, t0, 1)
    for k in range(1, 6):
        t_ns = t0 + k * period
        hostile[names.JOINT_STATES].publish(_joint_state(h, t_ns + 35_000_000))
        _answer(h, t_ns, k + 1)
    _answer(h, t0 + 10 * period, 7)  # a diagnostics report (every 0.1 s of stamps)
    assert h.spin(lambda: len(_input_statuses(h)) == 2, 5.0)
    status = _input_statuses(h)[-1]
    assert status_level(status) == 1 and "2 publishers on joint_states" in status.message
    counts = h.wbc.inputs.rejections.counts
    print(f"\nrejected: {dict(counts)}")
    assert counts == {}


@pytest.mark.dds
def test_a_second_message_for_a_held_stamp_never_displaces_the_first(harness, hostile):
    """A second /joint_states for a stamp whose first one waits for its IMU: rejected as
    conflicting, the first one is the state the controller gets."""
    h = harness
    t0 = 1_000_000_000
    _answer(h, t0, 1)
    t1 = t0 + 10_000_000
    h.clock(t1)
    real = _joint_state(h, t1)
    h.pubs[names.JOINT_STATES].publish(real)
    assert h.spin(lambda: len(h.wbc._joiner.buffer("joints")) == 1, 5.0)
    hostile[names.JOINT_STATES].publish(_joint_state(h, t1, shift=0.3))
    h.spin(lambda: False, 0.3)  # delivered
    h.pubs[names.IMU].publish(_imu(h, t1))
    assert h.spin(lambda: len(h.efforts) == 2, 5.0)
    np.testing.assert_array_equal(h.wbc._last_estimate.q[1:], np.array(real.position)[1:])
    counts = h.wbc.inputs.rejections.counts
    print(f"\nrejected: {dict(counts)}")
    assert counts == {"joint_states: conflicting": 1}


@pytest.mark.dds
def test_balance_commands_from_the_future_or_going_backwards_are_rejected(harness, hostile):
    """A balance command 1000 s ahead is rejected (future), one older than the last accepted
    is rejected (backwards); the real ones are used; one line per cause."""
    h = harness
    t0 = 1_000_000_000
    pub = hostile[names.BALANCE_COMMAND]
    h.clock(t0)
    pub.publish(cv.balance_command_to_msg(BalanceCommand(t0 + 1000 * 10**9, 0.5, 0.0, 9.0)))
    pub.publish(cv.balance_command_to_msg(BalanceCommand(t0, 0.0, 0.0, 1.0)))
    pub.publish(cv.balance_command_to_msg(BalanceCommand(t0 - 10_000_000, 0.0, 0.0, 2.0)))
    h.spin(lambda: False, 0.3)  # delivered
    h.publish_state(t0)
    assert h.spin(lambda: len(h.efforts) == 1, 5.0)
    assert h.wbc.controller.stack["balance"].theta_ddot_ref == 1.0
    counts = h.wbc.inputs.rejections.counts
    print(f"\nrejected: {dict(counts)}")
    assert counts == {
        "wip/balance_command: future": 1,
        "wip/balance_command: backwards": 1,
    }


@pytest.mark.dds
def test_each_cause_has_its_own_log_line_and_the_input_status_warns(harness, hostile, capfd):
    """Three causes in one burst: three WARN lines (one limiter shared by all causes would
    hide all but the first); the input status is WARN with every cause's count, OK again once
    nothing is rejected."""
    h = harness
    t0 = 1_000_000_000
    _answer(h, t0, 1)
    wrong = [f"{n}_other" for n in h.wbc.model.actuated_joint_names]
    for _ in range(2):
        hostile[names.JOINT_STATES].publish(_joint_state(h, WALL_NS))
        hostile[names.JOINT_STATES].publish(_joint_state(h, t0 + 10_000_000, wrong))
    bad = PoseStamped(header=cv.make_header(0, "frame0"))
    bad.pose.position.x = float("nan")
    bad.pose.orientation.w = 1.0
    h.pubs[names.LEFT_HAND_TARGET].publish(bad)
    h.spin(lambda: False, 0.3)  # delivered
    for k in range(1, 11):  # 0.1 s of states: one diagnostics report
        _answer(h, t0 + k * 10_000_000, k + 1)
    counts = h.wbc.inputs.rejections.counts
    assert sum(counts.values()) == 5
    err = capfd.readouterr().err
    lines = [line for line in err.splitlines() if "rejected " in line]
    print("\n" + "\n".join(lines))
    assert len(lines) == 3
    for cause in (
        "joint_states: wrong_clock",
        "joint_states: unknown_joint",
        "wbc/left_hand/target: non_finite",
    ):
        assert sum(f"rejected {cause}: " in line for line in lines) == 1, cause
    assert h.spin(lambda: len(_input_statuses(h)) == 2, 5.0)  # at t0 and t0 + 0.1 s
    status = _input_statuses(h)[-1]
    values = status_values(status)
    assert status_level(status) == 1 and values["rejected_since_last_report"] == "5"
    assert values["rejected: joint_states: wrong_clock"] == "2"
    assert values["rejected: joint_states: unknown_joint"] == "2"
    assert values["rejected: wbc/left_hand/target: non_finite"] == "1"
    hostile.leave()  # one publisher again
    assert h.spin(lambda: h.wbc._state_subs["joints"].get_publisher_count() == 1, 5.0)
    for k in range(11, 21):
        _answer(h, t0 + k * 10_000_000, k + 1)
    assert h.spin(lambda: len(_input_statuses(h)) == 3, 5.0)
    assert status_level(_input_statuses(h)[-1]) == 0


@pytest.mark.dds
def test_states_queued_while_the_node_was_busy_are_judged_in_stamp_order(harness):
    """Ten states queued at once, every joint state before every IMU message (a process paused,
    then resumed): taken in stamp order, each joins before the next is judged, none is 'from
    the future' (0.1 s ahead of the clock); the ones older than stale_timeout_s against the
    newest are stale, the newest answered.  (A guard of the future rule against the drain
    order: taken in arrival order, nine of them were rejected as future.)"""
    h = harness
    t0 = 1_000_000_000
    _answer(h, t0, 1)
    stamps = [t0 + k * 10_000_000 for k in range(1, 11)]
    for t_ns in stamps:
        h.pubs[names.JOINT_STATES].publish(_joint_state(h, t_ns))
    for t_ns in stamps:
        h.pubs[names.IMU].publish(_imu(h, t_ns))
    time.sleep(0.3)  # all in the wbc's subscription queues before it spins
    assert h.spin(lambda: _stamp(h.efforts[-1]) == stamps[-1], 5.0)
    counts = h.wbc.inputs.rejections.counts
    print(f"\nrejected: {dict(counts)}, answered {[_stamp(m) - t0 for m in h.efforts[1:]]}")
    assert "joint_states: future" not in counts and "imu/data: future" not in counts
    answered = [_stamp(m) for m in h.efforts[1:]]
    assert answered == [t for t in stamps if stamps[-1] - t <= 50_000_000]
    assert counts == {"state: stale": 10 - len(answered)}


@pytest.mark.dds
def test_the_state_answered_last_sent_again_gets_the_same_answer_again(harness):
    """The lockstep sim re-sends a state whose answer does not come (its initial state until the
    first command; later, one that waits longer than command_timeout): if the answer was lost
    (the sim's reader not yet matched to this publisher, or a queue overrun on the way) it must
    come again, or the loop waits for ever; the same bytes, the same stamp, no tick more.  An
    older state sent again is not answered (it goes backwards)."""
    h = harness
    t0 = 1_000_000_000
    h.clock(t0)
    h.pubs[names.BALANCE_COMMAND].publish(
        cv.balance_command_to_msg(BalanceCommand(t0, 0.0, 0.0, 0.0))
    )
    h.publish_state(t0)
    assert h.spin(lambda: len(h.efforts) == 1)
    ticks = h.wbc.outputs
    h.publish_state(t0)  # the same state again
    assert h.spin(lambda: len(h.efforts) == 2, 5.0), "the answer was not sent again"
    assert h.efforts[1] == h.efforts[0] and h.wbc.outputs == ticks
    t1 = t0 + 10_000_000
    h.clock(t1)
    h.publish_state(t1)
    assert h.spin(lambda: len(h.efforts) == 3)
    h.publish_state(t1)
    assert h.spin(lambda: len(h.efforts) == 4, 5.0), "the answer was not sent again"
    assert h.efforts[3] == h.efforts[2] and _stamp(h.efforts[3]) == t1
    assert h.wbc.outputs == ticks + 1
    h.publish_state(t0)
    h.spin(lambda: False, 0.3)
    assert len(h.efforts) == 4
    assert set(h.wbc.inputs.rejections.counts) == {"joint_states: backwards", "imu/data: backwards"}
