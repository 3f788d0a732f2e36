"""sim_node as its own process with the real MuJoCo simulator, configured from config/sim.yaml."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from wip_msgs_py.diagnostics import DiagLevel, status_level, status_values
from wip_msgs_py.paths import config_path
from wip_msgs_py.qos import clock_qos, latched_qos, state_qos
from wip_msgs_py.sync_ros import spin_until
from wip_sim_bridge.sim.sim_node import PARAMETERS, SimNode

from wip_msgs_py import conversions as cv
from wip_msgs_py import names

SIM_CMD = [sys.executable, "-m", "wip_sim_bridge.sim.sim_node"]


def _close(ex, node, ctx, proc: subprocess.Popen) -> str:
    """Shut the probe down, SIGINT the sim_node process; everything it printed (a sim_node
    that does not exit within 15 s is killed and fails the test)."""
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=15)[0]
    except subprocess.TimeoutExpired:
        proc.kill()
        out = proc.communicate()[0]
        pytest.fail(f"sim_node did not exit on SIGINT:\n{out}")


def test_help_exits_zero_without_ros():
    proc = subprocess.run(
        [*SIM_CMD, "--help"], capture_output=True, text=True, timeout=60, env=dict(os.environ)
    )
    assert proc.returncode == 0, proc.stderr
    assert "usage" in proc.stdout.lower() and "control_period" in proc.stdout


def test_sim_yaml_matches_declared_defaults():
    key = names.params_file_key(names.SIM_NODE)
    params = yaml.safe_load(config_path("sim.yaml").read_text())[key]["ros__parameters"]
    concrete = {k for k, (d, _) in PARAMETERS.items() if not isinstance(d, Parameter.Type)}
    assert concrete <= set(params), "config/sim.yaml lacks declared parameters"
    for key, value in params.items():
        default = PARAMETERS[key][0]
        if isinstance(default, float) and math.isnan(default):
            assert math.isnan(value), key
        else:
            assert value == default, key


@pytest.mark.dds
def test_sim_process_lockstep_with_params_file():
    env = dict(os.environ)
    proc = subprocess.Popen(
        [
            *SIM_CMD,
            "--ros-args",
            "--params-file",
            str(config_path("sim.yaml")),
            "-p",
            "robot:=krang_planar",
            "-p",
            "control_period:=0.02",
            "-p",
            "republish_period:=0.1",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("sim_process_peer", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got: dict[str, list] = {"desc": [], "js": [], "imu": [], "odom": [], "clock": []}
    try:
        node.create_subscription(String, names.ROBOT_DESCRIPTION, got["desc"].append, latched_qos())
        node.create_subscription(JointState, names.JOINT_STATES, got["js"].append, state_qos())
        node.create_subscription(Imu, names.IMU, got["imu"].append, state_qos())
        node.create_subscription(Odometry, names.ODOM, got["odom"].append, state_qos())
        node.create_subscription(Clock, names.CLOCK, got["clock"].append, clock_qos())
        pub = node.create_publisher(JointState, names.EFFORT_COMMAND, state_qos())
        # late joiner: the description is latched, the initial state is re-published
        assert spin_until(ex, lambda: all(got.values()), 30.0), proc.poll()
        assert "<robot" in got["desc"][0].data
        first = got["js"][-1]
        assert cv.time_msg_to_ns(first.header.stamp) == 0
        actuated = [n for n in first.name]
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 10.0)
        period_ns = 20_000_000
        for k in range(5):
            # answer the state stamped k * period; wait for the next one
            stamp = k * period_ns
            effort = np.zeros(len(actuated))
            pub.publish(cv.effort_command_msg(stamp, actuated, effort))
            assert spin_until(
                ex,
                lambda s=stamp: any(
                    cv.time_msg_to_ns(m.header.stamp) == s + period_ns for m in got["js"]
                ),
                10.0,
            ), f"no state after command {k}"
        stamps = sorted({cv.time_msg_to_ns(m.header.stamp) for m in got["js"]})
        assert stamps == [k * period_ns for k in range(6)]
        # imu and odom of every state carry the same sim time (they may arrive after joints)
        for topic in ("imu", "odom"):
            assert spin_until(
                ex,
                lambda t=topic: {cv.time_msg_to_ns(m.header.stamp) for m in got[t]} >= set(stamps),
                5.0,
            ), topic
        assert {m.header.frame_id for m in got["imu"]} == {names.BASE_LINK_FRAME}
        odom = got["odom"][-1]
        assert (odom.header.frame_id, odom.child_frame_id) == (names.ODOM_FRAME, "base_link")
        assert spin_until(
            ex, lambda: any(cv.time_msg_to_ns(c.clock) == 5 * period_ns for c in got["clock"]), 5.0
        )
        # a bad command is rejected and the process keeps running
        bad = cv.effort_command_msg(5 * period_ns, actuated, np.zeros(len(actuated)))
        bad.effort[0] = math.nan
        pub.publish(bad)
        time.sleep(0.3)
        assert proc.poll() is None
        pub.publish(cv.effort_command_msg(5 * period_ns, actuated, np.zeros(len(actuated))))
        assert spin_until(
            ex,
            lambda: any(cv.time_msg_to_ns(m.header.stamp) == 6 * period_ns for m in got["js"]),
            10.0,
        )
    finally:
        out = _close(ex, node, ctx, proc)
    assert proc.returncode == 0, out
    assert "rejected wbc/effort_command: non_finite: effort: non-finite" in out


@pytest.mark.dds
def test_real_krang_in_process_effort_applied_by_name_and_clamped():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    sim = SimNode(context=ctx)  # robot krang, the declared defaults
    peer = rclpy.create_node("krang_peer", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    try:
        states: list[JointState] = []
        diags: list[DiagnosticArray] = []
        peer.create_subscription(JointState, names.JOINT_STATES, states.append, state_qos())
        peer.create_subscription(DiagnosticArray, names.DIAGNOSTICS, diags.append, state_qos())
        pub = peer.create_publisher(JointState, names.EFFORT_COMMAND, state_qos())
        ex.add_node(sim)
        ex.add_node(peer)
        actuated = list(sim.simulator.actuated_joint_names)
        limits = dict(zip(actuated, sim.simulator.effort_limits, strict=True))
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 10.0)
        # command in reversed name order; one joint far beyond its limit
        wanted = {n: 0.01 * (i + 1) for i, n in enumerate(actuated)}
        wanted[actuated[-1]] = 1e6
        order = list(reversed(actuated))
        pub.publish(cv.effort_command_msg(0, order, [wanted[n] for n in order]))
        assert spin_until(
            ex, lambda: any(cv.time_msg_to_ns(m.header.stamp) == 10_000_000 for m in states), 10.0
        )
        state = next(m for m in states if cv.time_msg_to_ns(m.header.stamp) == 10_000_000)
        applied = cv.joint_state_to_named(state)
        assert set(actuated) <= set(applied.names)
        for n in actuated[:-1]:
            assert applied.effort_of(n) == pytest.approx(wanted[n])
        assert applied.effort_of(actuated[-1]) == pytest.approx(limits[actuated[-1]])
        assert sim.simulator.clamp_count == 1

        def clamp_reported():
            for arr in diags:
                for st in arr.status:
                    if (
                        st.name == names.DIAG_SIM_EFFORT_CLAMP
                        and status_level(st) == DiagLevel.WARN
                    ):
                        return status_values(st)["clamp_count"] == "1"
            return False

        assert spin_until(ex, clamp_reported, 5.0)
    finally:
        ex.shutdown()
        sim.destroy_node()
        peer.destroy_node()
        rclpy.try_shutdown(context=ctx)


@pytest.mark.dds
def test_mujoco_divergence_is_an_error_and_a_stop_not_a_teleport():
    """A scheduled 1e8 N push at t = 0.05 s makes MuJoCo report "Nan, Inf or huge value in
    QACC".  sim_node logs one ERROR, reports it on /diagnostics (stepping ERROR: the warning,
    joint and sim time) and stops stepping: no state or /odom after it, every /odom finite and
    where the robot was (MuJoCo's own reset would put it back at the start and step on)."""
    proc = subprocess.Popen(
        [
            *SIM_CMD,
            *("--ros-args", "--params-file", str(config_path("sim.yaml"))),
            *("-p", "robot:=krang", "-p", "odom_period:=0.0", "-p", "republish_period:=0.1"),
            *("-p", "push_start_times:=[0.05]", "-p", "push_forces:=[1.0e8, 0.0, 0.0]"),
            *("-p", "push_durations:=[0.01]"),
        ],
        env=dict(os.environ),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("divergence_peer", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    states: list[JointState] = []
    odoms: list[Odometry] = []
    stepping: list[tuple[DiagLevel, str, dict]] = []

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == names.DIAG_SIM_STEPPING:
                stepping.append((status_level(st), st.message, status_values(st)))

    try:
        pub = node.create_publisher(JointState, names.EFFORT_COMMAND, state_qos())
        node.create_subscription(JointState, names.JOINT_STATES, states.append, state_qos(100))
        node.create_subscription(Odometry, names.ODOM, odoms.append, state_qos(100))
        node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diag, state_qos(100))
        assert spin_until(ex, lambda: states and pub.get_subscription_count() > 0, 30.0)
        actuated = list(states[0].name)
        answered: set[int] = set()

        def answer_and_check() -> bool:
            for m in states:
                stamp = cv.time_msg_to_ns(m.header.stamp)
                if stamp not in answered:
                    answered.add(stamp)
                    pub.publish(cv.effort_command_msg(stamp, actuated, np.zeros(len(actuated))))
            return any(level == DiagLevel.ERROR for level, _, _ in stepping)

        assert spin_until(ex, answer_and_check, 30.0), "no stepping ERROR"
        _, message, values = next(s for s in stepping if s[0] == DiagLevel.ERROR)
        assert "mjWARN_BADQACC" in message and "Nan, Inf or huge value in QACC" in message
        assert values["divergence_warning"] == "mjWARN_BADQACC"
        assert 0.05 <= float(values["divergence_time_s"]) < 0.06
        # stepping stopped at the last good state: a few more commands change nothing
        last = max(answered)
        for _ in range(3):
            pub.publish(cv.effort_command_msg(last, actuated, np.zeros(len(actuated))))
        spin_until(ex, lambda: False, 0.5)
        stamps = sorted({cv.time_msg_to_ns(m.header.stamp) for m in states})
        assert stamps == [k * 10_000_000 for k in range(6)], stamps  # 0 .. 0.05 s
        assert {cv.time_msg_to_ns(m.header.stamp) for m in odoms} <= set(stamps)
        positions = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for m in odoms])
        assert np.all(np.isfinite(positions)) and np.all(np.abs(positions) < 0.01)
        assert stepping[-1][0] == DiagLevel.ERROR  # and it stays reported
        assert proc.poll() is None
    finally:
        out = _close(ex, node, ctx, proc)
    assert proc.returncode == 0, out
    errors = [line for line in out.splitlines() if "ERROR" in line and "diverged" in line]
    assert len(errors) == 1, out
