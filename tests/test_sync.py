"""Stamp-synchronised input: the ROS-free StampBuffer and its rclpy glue over loopback DDS."""

import io
import math
import sys

import pytest
from wip_msgs_py.sync import PeriodGate, StampBuffer


def test_exact_and_latest_at_or_before():
    buf: StampBuffer[str] = StampBuffer(capacity=8)
    for s in (30, 10, 20):
        assert buf.push(s, f"v{s}")
    assert buf.stamps() == (10, 20, 30)
    assert buf.get(20) == "v20" and buf.get(25) is None
    assert 30 in buf and 31 not in buf
    assert buf.latest_at_or_before(25) == (20, "v20")
    assert buf.latest_at_or_before(30) == (30, "v30")
    assert buf.latest_at_or_before(9) is None
    assert buf.latest() == (30, "v30")
    assert list(buf) == [(10, "v10"), (20, "v20"), (30, "v30")]


def test_same_stamp_replaces():
    buf: StampBuffer[int] = StampBuffer(4)
    buf.push(5, 1)
    buf.push(5, 2)
    assert len(buf) == 1 and buf.get(5) == 2 and buf.replaced_count == 1


def test_bounded_drops_oldest_and_counts():
    buf: StampBuffer[int] = StampBuffer(capacity=3)
    for s in range(5):
        buf.push(s, s)
    assert buf.stamps() == (2, 3, 4) and buf.dropped_count == 2
    assert not buf.push(1, 1)  # older than everything kept in a full buffer
    assert buf.dropped_count == 3 and buf.stamps() == (2, 3, 4)
    assert buf.push(10, 10) and buf.stamps() == (3, 4, 10)


def test_drop_older_pop_clear():
    buf: StampBuffer[int] = StampBuffer(10)
    for s in (1, 2, 3, 4):
        buf.push(s, s * 10)
    assert buf.drop_older_than(3) == 2 and buf.stamps() == (3, 4)
    assert buf.dropped_count == 0
    assert buf.pop(3) == 30 and buf.pop(3) is None and buf.stamps() == (4,)
    buf.clear()
    assert len(buf) == 0 and buf.latest() is None


def test_capacity_validated():
    with pytest.raises(ValueError):
        StampBuffer(0)


@pytest.mark.dds
def test_period_gate_one_sample_per_period_and_repeats():
    gate = PeriodGate(10)
    assert [s for s in range(0, 40, 2) if gate.due(s)] == [0, 10, 20, 30]
    odd = PeriodGate(10)  # a stream period (3) that does not divide the gate's
    assert [s for s in range(0, 40, 3) if odd.due(s)] == [0, 12, 21, 30]
    again = PeriodGate(10)
    assert again.due(0) and again.due(0)  # a re-published sample goes out again
    assert not again.due(5) and again.due(10) and again.due(10) and not again.due(5)
    every = PeriodGate(0)
    assert all(every.due(s) for s in range(5))
    with pytest.raises(ValueError):
        PeriodGate(-1)


@pytest.mark.dds
def test_make_executor_choice(monkeypatch):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from wip_msgs_py.sync_ros import EXECUTOR_ENV, make_executor

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        monkeypatch.delenv(EXECUTOR_ENV, raising=False)
        assert not isinstance(make_executor(ctx), SingleThreadedExecutor)  # EventsExecutor
        with monkeypatch.context() as m:  # no file descriptor for faulthandler: single
            m.setattr(sys, "stderr", io.StringIO())
            assert isinstance(make_executor(ctx), SingleThreadedExecutor)
        monkeypatch.setenv(EXECUTOR_ENV, "single")
        assert isinstance(make_executor(ctx), SingleThreadedExecutor)
        monkeypatch.setenv(EXECUTOR_ENV, "fast")
        with pytest.raises(ValueError, match=EXECUTOR_ENV):
            make_executor(ctx)
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.dds
def test_stamped_input_over_dds_waits_for_exact_stamp():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from wip_msgs_py.qos import state_qos
    from wip_msgs_py.sync_ros import StampedInput, spin_until
    from wip_msgs_py.validation import NamedArrays

    from wip_msgs_py import conversions as cv

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        pub_node = rclpy.create_node("sync_pub", context=ctx)
        sub_node = rclpy.create_node("sync_sub", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(pub_node)
        ex.add_node(sub_node)
        invalid = []
        inp = StampedInput(
            sub_node,
            JointState,
            "/sync_test",
            state_qos(),
            cv.joint_state_to_named,
            on_invalid=lambda msg, exc: invalid.append(exc),
        )
        pub = pub_node.create_publisher(JointState, "/sync_test", state_qos())
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 10.0)
        for k in (1, 2, 3):
            pub.publish(
                cv.named_to_joint_state(NamedArrays(("a",), [float(k)], stamp_ns=k * 10_000_000))
            )
        bad = cv.named_to_joint_state(NamedArrays(("a",), [0.0], stamp_ns=99))
        bad.position = [math.nan]
        pub.publish(bad)
        got = inp.wait_for(ex, 30_000_000, timeout_s=10.0)
        assert got is not None and got.position_of("a") == 3.0
        assert inp.wait_at_or_before(ex, 25_000_000, 1.0)[0] == 20_000_000
        assert spin_until(ex, lambda: inp.rejected_count == 1, 5.0)
        assert 99 not in inp.buffer and len(invalid) == 1
        assert inp.wait_for(ex, 40_000_000, timeout_s=0.2) is None  # never sent: times out
        ex.shutdown()
        pub_node.destroy_node()
        sub_node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_joiner_joins_by_exact_stamp_once():
    from wip_msgs_py.sync import StampJoiner

    j = StampJoiner(("joints", "imu"))
    assert j.push("joints", 10, "j10") is None
    assert j.push("joints", 20, "j20") is None
    assert j.push("imu", 20, "i20") == {"joints": "j20", "imu": "i20"}
    assert j.last_joined_ns == 20
    # the unjoined stamp 10 is older than the join: discarded, and late arrivals too
    assert j.discarded_count == 1 and j.pending_stamps() == ()
    assert j.push("imu", 10, "i10") is None and j.discarded_count == 2
    assert j.push("imu", 30, "i30") is None and j.pending_stamps() == (30,)
    assert j.push("joints", 30, "j30") == {"joints": "j30", "imu": "i30"}
    with pytest.raises(ValueError):
        StampJoiner(("a", "a"))
    with pytest.raises(KeyError):
        j.push("odom", 40, None)


@pytest.mark.dds
def test_fresh_clock_is_the_newest_clock_received_while_the_executor_is_busy():
    """A node whose executor has not dispatched /clock yet (a long callback): its ROS clock
    is the old one, FreshClock the newest /clock already received (the middleware receives
    while the executor is busy), so stamps are not judged against a stale now."""
    import time

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from wip_msgs_py.conversions import ns_to_time_msg
    from wip_msgs_py.qos import clock_qos
    from wip_msgs_py.sync_ros import FreshClock, spin_until

    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=["--ros-args", "-p", "use_sim_time:=true"])
    try:
        node = rclpy.create_node("fresh_clock_node", context=ctx)
        fresh = FreshClock(node)
        peer = rclpy.create_node("clock_peer", context=ctx)
        pub = peer.create_publisher(Clock, "/clock", clock_qos())
        ex = SingleThreadedExecutor(context=ctx)
        for n in (node, peer):
            ex.add_node(n)
        # the two time sources (use_sim_time for the context) and the FreshClock
        assert spin_until(ex, lambda: pub.get_subscription_count() == 3, 5.0)
        pub.publish(Clock(clock=ns_to_time_msg(1_000_000_000)))
        assert spin_until(ex, lambda: node.get_clock().now().nanoseconds == 1_000_000_000, 5.0)
        pub.publish(Clock(clock=ns_to_time_msg(5_000_000_000)))  # not dispatched: no spin
        time.sleep(0.3)
        assert node.get_clock().now().nanoseconds == 1_000_000_000
        assert fresh.now_ns() == 5_000_000_000
        ex.shutdown()
    finally:
        rclpy.try_shutdown(context=ctx)
    wall = rclpy.Context()
    rclpy.init(context=wall)
    try:
        node = rclpy.create_node("wall_clock_node", context=wall)
        assert abs(FreshClock(node).now_ns() - time.time_ns()) < 1_000_000_000  # the wall clock
    finally:
        rclpy.try_shutdown(context=wall)
