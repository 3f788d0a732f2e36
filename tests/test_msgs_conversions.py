"""wip_msgs_py message side: conversion round trips, bad input, QoS table, diagnostics."""

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, Quaternion
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from wip_msgs_py.diagnostics import (
    DiagLevel,
    make_array,
    make_status,
    status_level,
    status_values,
)
from wip_msgs_py.validation import (
    InvalidQuaternionError,
    LengthMismatchError,
    MissingJointError,
    NamedArrays,
    NonFiniteValueError,
    UnknownJointError,
    WrongFrameError,
)
from wip_msgs_py.values import (
    BalanceCommand,
    ComState,
    ImuReading,
    OdometryState,
    PoseValue,
    WipPlan,
)

from wip_msgs_py import conversions as cv
from wip_msgs_py import names, qos


def test_time_exact_integer_ns():
    for t_ns in (0, 1, 999_999_999, 1_000_000_000, 12_345_678_901_234):
        msg = cv.ns_to_time_msg(t_ns)
        assert 0 <= msg.nanosec < 10**9
        assert cv.time_msg_to_ns(msg) == t_ns
    assert cv.seconds_to_time_msg(0.03) == Time(sec=0, nanosec=30_000_000)
    assert cv.time_msg_to_seconds(Time(sec=2, nanosec=500_000_000)) == 2.5
    assert cv.duration_msg_to_ns(cv.ns_to_duration_msg(2_000_000_001)) == 2_000_000_001
    assert cv.time_msg_to_ns(cv.clock_msg(42).clock) == 42


def test_quaternion_order_conversion():
    wxyz = np.array([0.5, 0.5, -0.5, 0.5])
    msg = cv.wxyz_to_quaternion_msg(wxyz)
    assert (msg.x, msg.y, msg.z, msg.w) == (0.5, -0.5, 0.5, 0.5)
    np.testing.assert_array_equal(cv.quaternion_msg_to_wxyz(msg), wxyz)
    with pytest.raises(InvalidQuaternionError):
        cv.quaternion_msg_to_wxyz(Quaternion(x=0.0, y=0.0, z=0.0, w=0.0))
    with pytest.raises(NonFiniteValueError):
        cv.quaternion_msg_to_wxyz(Quaternion(x=math.nan, y=0.0, z=0.0, w=1.0))


def test_quaternion_order_helpers_are_the_conversions_order():
    from wip_msgs_py.values import wxyz_to_xyzw, xyzw_to_wxyz

    wxyz = np.array([0.5, 0.5, -0.5, 0.5])
    msg = cv.wxyz_to_quaternion_msg(wxyz)
    assert wxyz_to_xyzw(wxyz) == (msg.x, msg.y, msg.z, msg.w) == (0.5, -0.5, 0.5, 0.5)
    np.testing.assert_array_equal(xyzw_to_wxyz(msg.x, msg.y, msg.z, msg.w), wxyz)
    np.testing.assert_array_equal(cv.quaternion_msg_to_wxyz(msg), xyzw_to_wxyz(0.5, -0.5, 0.5, 0.5))
    with pytest.raises(InvalidQuaternionError):
        xyzw_to_wxyz(0.0, 0.0, 0.0, 0.0)


def test_joint_state_round_trip():
    na = NamedArrays(("b", "a"), [1.0, 2.0], [3.0, 4.0], [5.0, 6.0], stamp_ns=1_234_567_890)
    msg = cv.named_to_joint_state(na)
    assert msg.header.stamp == Time(sec=1, nanosec=234_567_890)
    back = cv.joint_state_to_named(msg)
    assert back.names == ("b", "a") and back.stamp_ns == na.stamp_ns
    assert back.effort_of("a") == 6.0
    np.testing.assert_array_equal(back.position, na.position)
    cmd = cv.effort_command_msg(10, ["j1", "j2"], [0.5, -0.5])
    assert list(cmd.effort) == [0.5, -0.5] and len(cmd.position) == 0


def _js(names_, position=(), velocity=(), effort=()):
    return JointState(
        name=list(names_), position=list(position), velocity=list(velocity), effort=list(effort)
    )


@pytest.mark.parametrize(
    "msg, err",
    [
        (_js(["a", "b"], effort=[1.0, math.nan]), NonFiniteValueError),
        (_js(["a", "b"], position=[1.0, math.inf]), NonFiniteValueError),
        (_js(["a", "b"], effort=[1.0]), LengthMismatchError),
        (_js(["a"], velocity=[1.0, 2.0]), LengthMismatchError),
    ],
)
def test_joint_state_bad_input(msg, err):
    with pytest.raises(err):
        cv.joint_state_to_named(msg)


def test_imu_round_trip_and_frame():
    r = ImuReading(5, "base_link", [0.0, 1.0, 0.0, 0.0], [0.1, 0.2, 0.3], [0.0, 0.0, 9.81])
    msg = cv.imu_to_msg(r)
    assert msg.orientation.x == 1.0 and msg.orientation.w == 0.0
    back = cv.imu_from_msg(msg)
    np.testing.assert_array_equal(back.orientation_wxyz, r.orientation_wxyz)
    np.testing.assert_array_equal(back.angular_velocity_rad_s, r.angular_velocity_rad_s)
    np.testing.assert_array_equal(back.linear_acceleration_m_s2, r.linear_acceleration_m_s2)
    assert back.stamp_ns == 5
    msg.header.frame_id = "odom"
    with pytest.raises(WrongFrameError):
        cv.imu_from_msg(msg)
    bad = Imu()
    bad.header.frame_id = "base_link"
    bad.angular_velocity.x = math.nan
    with pytest.raises(NonFiniteValueError):
        cv.imu_from_msg(bad)


def test_filling_a_reused_message_equals_building_one():
    """``out=``: a message filled over a previous one is the message built from scratch."""
    r1 = ImuReading(5, "base_link", [0.0, 1.0, 0.0, 0.0], [0.1, 0.2, 0.3], [0.0, 0.0, 9.81])
    r2 = ImuReading(3_000_000_007, "base_link", [0.6, 0.0, 0.8, 0.0], [1.0, 2.0, 3.0], [4, 5, 6])
    reused = cv.imu_to_msg(r1)
    assert cv.imu_to_msg(r2, out=reused) is reused and reused == cv.imu_to_msg(r2)
    a = NamedArrays(("a", "b"), [1.0, 2.0], [3.0, 4.0], [5.0, 6.0], stamp_ns=9, frame_id="f")
    b = NamedArrays(("c",), [7.0], stamp_ns=2_000_000_001)
    js = cv.named_to_joint_state(a)
    assert cv.named_to_joint_state(b, out=js) is js and js == cv.named_to_joint_state(b)
    eff = cv.effort_command_msg(1, ("a", "b"), [1.0, 2.0])
    assert cv.effort_command_msg(4, ("c",), [3.0], out=eff) == cv.effort_command_msg(
        4, ("c",), [3.0]
    )


def test_odometry_round_trip_and_frames():
    o = OdometryState(
        7, "odom", "base_link", [1.0, 2.0, 0.3], [1.0, 0, 0, 0], [0.5, 0, 0], [0, 0, 0.1]
    )
    msg = cv.odometry_to_msg(o)
    back = cv.odometry_from_msg(msg)
    np.testing.assert_array_equal(back.position_m, o.position_m)
    np.testing.assert_array_equal(back.orientation_wxyz, o.orientation_wxyz)
    np.testing.assert_array_equal(back.linear_velocity_m_s, o.linear_velocity_m_s)
    np.testing.assert_array_equal(back.angular_velocity_rad_s, o.angular_velocity_rad_s)
    assert back.child_frame_id == "base_link"
    np.testing.assert_allclose(back.as_matrix()[:3, 3], [1.0, 2.0, 0.3])
    msg.child_frame_id = "imu"
    with pytest.raises(WrongFrameError):
        cv.odometry_from_msg(msg)
    msg2 = Odometry()
    msg2.header.frame_id = "map"
    msg2.child_frame_id = "base_link"
    with pytest.raises(WrongFrameError):
        cv.odometry_from_msg(msg2)


def test_pose_round_trip_se3_and_frame():
    c, s = math.cos(0.3), math.sin(0.3)
    p = PoseValue(3, "odom", [1.0, -2.0, 0.5], [c, 0.0, 0.0, s])
    msg = cv.pose_to_msg(p)
    back = cv.pose_from_msg(msg, expected_frame="odom")
    np.testing.assert_allclose(back.as_matrix(), p.as_matrix(), atol=1e-15)
    assert back.stamp_ns == 3
    with pytest.raises(WrongFrameError):
        cv.pose_from_msg(msg, expected_frame="base_link")
    bad = PoseStamped()
    bad.header.frame_id = "odom"
    bad.pose.position.y = math.inf
    with pytest.raises(NonFiniteValueError):
        cv.pose_from_msg(bad, "odom")
    zero_q = PoseStamped()
    zero_q.pose.orientation.w = 0.0
    with pytest.raises(InvalidQuaternionError):
        cv.pose_from_msg(zero_q)


def test_balance_command_round_trip_and_bad():
    cmd = BalanceCommand(100, 0.01, -0.2, 1.5, 3.0)
    msg = cv.balance_command_to_msg(cmd)
    assert msg.joint_names == ["theta"] and len(msg.points) == 1
    assert list(msg.points[0].effort) == [3.0]
    assert cv.balance_command_from_msg(msg) == cmd
    msg.points[0].velocities = [math.nan]
    with pytest.raises(NonFiniteValueError):
        cv.balance_command_from_msg(msg)
    msg = cv.balance_command_to_msg(cmd)
    msg.points.append(JointTrajectoryPoint())
    with pytest.raises(LengthMismatchError):
        cv.balance_command_from_msg(msg)
    msg = cv.balance_command_to_msg(cmd)
    msg.joint_names = ["phi"]
    with pytest.raises(UnknownJointError):
        cv.balance_command_from_msg(msg)
    msg = cv.balance_command_to_msg(cmd)
    msg.points[0].effort = []
    with pytest.raises(LengthMismatchError):
        cv.balance_command_from_msg(msg)


def test_com_state_round_trip_3d_and_planar():
    X = [1.0, 0.5, 0.02, 0.3, 0.1, -0.05, 4.0, 5.0]
    c = ComState(9, X)
    msg = cv.com_state_to_msg(c)
    assert list(msg.name) == list(names.COM_STATE_JOINTS)
    assert msg.velocity[3] == pytest.approx(0.3 * math.cos(0.5))
    back = cv.com_state_from_msg(msg)
    np.testing.assert_array_equal(back.state, X)
    assert back.stamp_ns == 9 and not back.planar
    # lookup is by name: a permuted message gives the same state
    perm = JointState(
        name=list(reversed(msg.name)),
        position=list(reversed(msg.position)),
        velocity=list(reversed(msg.velocity)),
    )
    np.testing.assert_array_equal(cv.com_state_from_msg(perm).state, X)
    cp = ComState(1, [1.0, 0.1, 0.2, 0.3], planar=True)
    np.testing.assert_array_equal(cv.com_state_from_msg(cv.com_state_to_msg(cp)).state, cp.state)
    missing = _js(["x", "psi", "theta", "x0"], [0.0] * 4, [0.0] * 4)
    with pytest.raises(MissingJointError):
        cv.com_state_from_msg(missing)
    extra = _js([*names.COM_STATE_JOINTS, "z"], [0.0] * 6, [0.0] * 6)
    with pytest.raises(UnknownJointError):
        cv.com_state_from_msg(extra)
    novel = _js(names.COM_STATE_JOINTS, [0.0] * 5)
    with pytest.raises(LengthMismatchError):
        cv.com_state_from_msg(novel)


def _plan(planar=False):
    n = 5
    t = np.arange(n) * 0.1
    rng = np.random.default_rng(0)
    if planar:
        return WipPlan(0, "odom", t, rng.normal(size=(n, 4)), rng.normal(size=(n, 1)), True)
    return WipPlan(2_000_000_000, "odom", t, rng.normal(size=(n, 8)), rng.normal(size=(n, 2)))


@pytest.mark.parametrize("planar", [False, True])
def test_plan_round_trip(planar):
    plan = _plan(planar)
    msg = cv.plan_to_msg(plan)
    assert msg.header.frame_id == "odom"
    assert list(msg.joint_names) == list(names.PLAN_JOINTS_PLANAR if planar else names.PLAN_JOINTS)
    back = cv.plan_from_msg(msg)
    assert back.planar == planar and back.stamp_ns == plan.stamp_ns
    np.testing.assert_array_equal(back.states, plan.states)
    np.testing.assert_array_equal(back.controls, plan.controls)
    np.testing.assert_allclose(back.times_s, plan.times_s, atol=1e-9)


@pytest.mark.parametrize("planar", [False, True])
def test_plan_path_follows_the_axle_midpoint_and_heading(planar):
    plan = _plan(planar)
    msg = cv.plan_path_msg(plan)
    assert msg.header.frame_id == "odom" and len(msg.poses) == len(plan.times_s)
    for t_s, X, pose in zip(plan.times_s, plan.states, msg.poses, strict=True):
        assert cv.time_msg_to_ns(pose.header.stamp) == plan.stamp_ns + round(t_s * 1e9)
        x0, y0, psi = (X[0], 0.0, 0.0) if planar else (X[6], X[7], X[1])
        p, q = pose.pose.position, pose.pose.orientation
        assert (p.x, p.y, p.z) == (x0, y0, 0.0)
        assert math.atan2(2 * q.w * q.z, 1 - 2 * q.z**2) == pytest.approx(
            math.atan2(math.sin(psi), math.cos(psi)), abs=1e-12
        )


def test_plan_lookup_by_name_and_bad_input():
    plan = _plan()
    msg = cv.plan_to_msg(plan)
    # permute the joint order in the message: values must follow the names
    order = [4, 2, 0, 1, 3]
    perm = JointTrajectory(header=msg.header, joint_names=[msg.joint_names[i] for i in order])
    for p in msg.points:
        perm.points.append(
            JointTrajectoryPoint(
                positions=[p.positions[i] for i in order],
                velocities=[p.velocities[i] for i in order],
                accelerations=[p.accelerations[i] for i in order],
                effort=[p.effort[i] for i in order],
                time_from_start=p.time_from_start,
            )
        )
    np.testing.assert_array_equal(cv.plan_from_msg(perm).states, plan.states)
    with pytest.raises(WrongFrameError):
        m = cv.plan_to_msg(plan)
        m.header.frame_id = "base_link"
        cv.plan_from_msg(m)
    m = cv.plan_to_msg(plan)
    m.points[2].positions = list(m.points[2].positions)[:4]
    with pytest.raises(LengthMismatchError):
        cv.plan_from_msg(m)
    m = cv.plan_to_msg(plan)
    m.points[1].velocities[0] = math.nan
    with pytest.raises(NonFiniteValueError):
        cv.plan_from_msg(m)
    m = cv.plan_to_msg(plan)
    m.joint_names = ["x", "psi", "theta", "x0"]
    with pytest.raises(InvalidInputErrorTypes):
        cv.plan_from_msg(m)
    m = cv.plan_to_msg(plan)
    m.points = []
    with pytest.raises(LengthMismatchError):
        cv.plan_from_msg(m)
    m = cv.plan_to_msg(plan)
    m.points[3].time_from_start = m.points[1].time_from_start
    with pytest.raises(LengthMismatchError):
        cv.plan_from_msg(m)


InvalidInputErrorTypes = (MissingJointError, LengthMismatchError)


def test_every_topic_has_the_contracts_qos_and_message_type():
    specs = qos.topic_specs()
    assert set(specs) == set(names.ALL_TOPICS)
    for t in (names.ROBOT_DESCRIPTION, names.PLAN, names.PLAN_PATH):
        q = specs[t].qos
        assert q.durability == DurabilityPolicy.TRANSIENT_LOCAL and q.depth == 1
        assert q.reliability == ReliabilityPolicy.RELIABLE
    for t in (names.JOINT_STATES, names.IMU, names.ODOM, names.EFFORT_COMMAND, names.COM_STATE):
        q = specs[t].qos
        assert q.durability == DurabilityPolicy.VOLATILE
        assert q.reliability == ReliabilityPolicy.RELIABLE
    assert specs[names.GOAL_POSE].qos.depth == 5
    assert specs[names.CLOCK].qos.reliability == ReliabilityPolicy.BEST_EFFORT
    for t, spec in specs.items():
        assert spec.msg_type.__module__.split(".")[0] == names.TOPIC_TYPE_NAMES[t].split("/")[0]
        assert spec.msg_type.__name__ == names.TOPIC_TYPE_NAMES[t].split("/")[-1]


def test_diagnostic_status_and_array_carry_level_values_and_stamp():
    st = make_status("wip_sim: x", DiagLevel.WARN, "clamped", {"count": 3, "pitch": 0.5})
    assert st.level == DiagnosticStatus.WARN
    assert status_level(st) == DiagLevel.WARN
    assert status_values(st) == {"count": "3", "pitch": "0.5"}
    arr = make_array(1_500_000_000, [st, make_status("b", DiagLevel.ERROR, "fell")])
    assert arr.header.stamp == Time(sec=1, nanosec=500_000_000)
    assert status_level(arr.status[1]) == DiagLevel.ERROR
