"""Replay as regression: a recorded run's inputs into a fresh ``wbc_node`` reproduce its output.

One lockstep run of the reach scenario (sim, planner, tvlqr, wbc processes) is recorded.  Its
``/joint_states``, ``/imu/data`` and ``/wip/balance_command`` (with the hand targets and
``/clock``) are then fed, stamp by stamp, to a new ``wbc_node`` process started with the run's
parameter files, and every ``/wbc/effort_command`` it answers must match the recorded one to
1e-9 N m.  ``WIP_TEST_WBC_MODULE`` selects the wbc implementation (see ``test_stack.py``).
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from test_stack import REACH_S, WBC_MODULE, recorded_reach_run
from wip_msgs_py.bag.rosglue import iter_deserialized
from wip_msgs_py.paths import config_path
from wip_msgs_py.qos import qos_for
from wip_msgs_py.sync_ros import spin_until
from wip_sim_bridge.bringup.supervisor import ChildSpec, Supervisor

from wip_msgs_py import conversions as cv
from wip_msgs_py import names

pytestmark = pytest.mark.dds

INPUTS = (names.JOINT_STATES, names.IMU, names.BALANCE_COMMAND)
TARGETS = (names.LEFT_HAND_TARGET, names.RIGHT_HAND_TARGET)
IN_BAG = {names.resolve_topic(t): t for t in (*INPUTS, *TARGETS, names.EFFORT_COMMAND)}
"""The recorded (absolute) topic names -> the nodes' (relative) ones."""


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_recorded_inputs_reproduce_recorded_efforts(tmp_path):
    run, s = recorded_reach_run(0)
    bag = run / "bag"
    assert s["sim_time_s"] == pytest.approx(REACH_S), s["_output"]
    end_ns = round(REACH_S * 1e9)

    inputs: dict[int, dict[str, object]] = defaultdict(dict)
    recorded: dict[int, np.ndarray] = {}
    targets = []
    for recorded_topic, _, msg in iter_deserialized(bag, list(IN_BAG)):
        topic = IN_BAG[recorded_topic]
        if topic in TARGETS:
            targets.append((topic, msg))
            continue
        t = _stamp(msg)
        if t > end_ns:
            continue
        if topic == names.EFFORT_COMMAND:
            recorded[t] = np.array(msg.effort)
        else:
            inputs[t][topic] = msg  # the re-published initial state is the same message
    stamps = sorted(t for t, d in inputs.items() if names.JOINT_STATES in d)
    assert stamps == list(range(0, end_ns + 1, 10_000_000))
    assert sorted(recorded) == stamps
    assert targets, "the run's hand target is in the bag"
    n_balance = sum(names.BALANCE_COMMAND in d for d in inputs.values())
    assert n_balance == 21  # 0, 0.1, ..., 2.0 s

    wbc = ChildSpec(
        "wbc",
        WBC_MODULE,
        (
            "--ros-args",
            "--params-file",
            str(config_path("wbc.yaml")),
            "--params-file",
            str(run / "params" / "wbc.yaml"),
        ),
        {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"},
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("replayer", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    pubs = {t: node.create_publisher(type(inputs[0][t]), t, qos_for(t)) for t in INPUTS}
    for topic, msg in targets:
        pubs[topic] = node.create_publisher(type(msg), topic, qos_for(topic))
    clock = node.create_publisher(Clock, names.CLOCK, qos_for(names.CLOCK))
    answers: dict[int, np.ndarray] = {}

    def on_effort(msg: JointState) -> None:
        answers[_stamp(msg)] = np.array(msg.effort)

    node.create_subscription(
        JointState, names.EFFORT_COMMAND, on_effort, qos_for(names.EFFORT_COMMAND)
    )
    try:
        with Supervisor([wbc], log_dir=tmp_path / "replay") as sup:
            assert spin_until(
                ex,
                lambda: (
                    all(p.get_subscription_count() > 0 for p in pubs.values())
                    and node.count_publishers(names.EFFORT_COMMAND) > 0
                ),
                90.0,
            ), "fresh wbc_node did not come up"
            sup.check_alive()
            for topic, msg in targets:
                pubs[topic].publish(msg)
                pubs[topic].wait_for_all_acked()
            for t in stamps:
                clock.publish(cv.clock_msg(t))
                d = inputs[t]
                if names.BALANCE_COMMAND in d:
                    pubs[names.BALANCE_COMMAND].publish(d[names.BALANCE_COMMAND])
                pubs[names.IMU].publish(d[names.IMU])
                pubs[names.JOINT_STATES].publish(d[names.JOINT_STATES])
                assert spin_until(ex, lambda t=t: t in answers, 30.0), f"no answer for {t} ns"
            codes = sup.stop()
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert codes == {"wbc": 0}
    worst = max(float(np.max(np.abs(answers[t] - recorded[t]))) for t in stamps)
    print(f"replay: {len(stamps)} efforts, max |difference| {worst:.3g} N m")
    assert worst <= 1e-9, f"replayed efforts differ from the recording by up to {worst} N m"
    # not trivially zero: the controller worked (balance and reach)
    assert max(float(np.max(np.abs(recorded[t]))) for t in stamps) > 1.0
