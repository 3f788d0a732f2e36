"""Goals at any time, over DDS, sent the way users send them.

The whole stack runs as separate processes (bringup); goals come from yet another process
(``tests/send_goals.py``: zero-stamped PoseStamped in odom, as ``ros2 topic pub /goal_pose``
sends) while the robot stands or drives toward an earlier goal, in lockstep and in realtime.
A goal sent at 4 s is reached within 2 cm and 0.02 rad without a fall, and the hand-over to its
plan is continuous: no step between consecutive balance commands beyond ``MAX_STEP`` (the
plans' own steps; the start of a new plan included).  Bursts keep the latest goal; goals that
are not a heading are rejected with one line; bringup's summary measures against the last
accepted goal.

A goal from another process lands at a wall-clock moment, so these runs differ from run to run
(the com state the goal refers to is whichever is newest when it arrives): they assert outcomes,
not bit equality.  bringup's own scheduled goals are stamped with their time and stay
reproducible (``test_scheduled_goal_lockstep_deterministic``).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from send_goals import goal_message
from test_stack import FULL, assert_identical, payloads, run_bringup
from trajectory_msgs.msg import JointTrajectory
from wip_msgs_py.bag.reader import BagReader
from wip_msgs_py.diagnostics import DiagLevel, status_level, status_values
from wip_msgs_py.qos import qos_for
from wip_msgs_py.sync_ros import spin_until
from wip_msgs_py.values import ComState
from wip_planner.planner_node import PlannerNode

from wip_msgs_py import conversions as cv
from wip_msgs_py import names

pytestmark = pytest.mark.dds

SENDER = [sys.executable, str(Path(__file__).with_name("send_goals.py"))]
RUN_S = 24.0
"""Sim time of a run: the 20 s plan of a goal sent at 4 s has settled to ~1 mm by then."""
REALTIME_RUN_S = 36.0
"""Realtime runs: on a loaded machine a plan's start may be several seconds after its goal."""
REALTIME_ARGS = ("--control-period", "0.02", "--wbc-param", "stale_timeout_s:=0.1")
REALTIME_ARGS += ("--sim-param", "command_timeout:=0.1", "--sim-param", "command_hold:=0.1")
"""As ``test_watchdog``'s realtime run: 50 Hz and 0.1 s timeouts, so that a shared 2-core
machine keeps up in realtime (at 100 Hz its low level misses the sim's 0.15 s watchdog now and
then while other jobs run, and the robot falls without any goal)."""
GOAL_TOLERANCE_M = 0.02
YAW_TOLERANCE_RAD = 0.02
MAX_STEP = (1.5, 3.0)
"""Largest allowed step of theta_ddot [rad/s^2] and tau0 [N m] between consecutive balance
commands.  The DDP plans' own steps (their first knot's control included) are up to 0.91 rad/s^2
and 1.8 N m in these runs; a plan taken over after the robot's timeline moved on stepped by
2.1-7.9 rad/s^2 and 6-13 N m in lockstep, 1.7-2.0 rad/s^2 and 6-8 N m in realtime."""
SLOW_ARGS = ("--stall-timeout", "60")  # lockstep waits for plans; a loaded machine is slow


@dataclass
class Run:
    """What a run left: bringup's summary, the planner's and tracker's logs, the bag's content."""

    summary: dict
    planner_log: str
    tracker_log: str
    senders: list[dict]
    commands: dict[int, tuple[float, float]] = field(default_factory=dict)
    com_states: dict[int, np.ndarray] = field(default_factory=dict)
    plans: list = field(default_factory=list)
    statuses: list[tuple[int, str, int, str, dict]] = field(default_factory=list)

    def status_values(self, name: str) -> list[dict]:
        return [v for _, n, _, _, v in self.statuses if n == name]

    def max_steps(self) -> tuple[float, float]:
        u = np.array([self.commands[s] for s in sorted(self.commands)])
        d = np.abs(np.diff(u, axis=0))
        return float(d[:, 0].max()), float(d[:, 1].max())


def run_with_goals(
    tmp_path: Path, mode: str, scenario: str, senders: list[list[str]], duration: float = RUN_S
) -> Run:
    """bringup (recorded) with each ``senders`` entry's goals sent from its own process
    (realtime: with ``REALTIME_ARGS``)."""
    procs = [
        subprocess.Popen(
            [*SENDER, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        for args in senders
    ]
    try:
        d = tmp_path / "run"
        args = ("--scenario", scenario, "--mode", mode, "--duration", str(duration))
        args += REALTIME_ARGS if mode == "realtime" else ()
        s = run_bringup(d, *FULL, *SLOW_ARGS, *args, "--record", str(d / "bag"), timeout=400.0)
        outputs = [p.communicate(timeout=30)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    sent = [json.loads(o.strip().splitlines()[-1]) for o in outputs]
    run = Run(s, (d / "planner.log").read_text(), (d / "tvlqr.log").read_text(), sent)
    balance, com_state, plan = (
        names.resolve_topic(t) for t in (names.BALANCE_COMMAND, names.COM_STATE, names.PLAN)
    )
    topics = [balance, com_state, plan, names.resolve_topic(names.DIAGNOSTICS)]
    for m, msg in BagReader(d / "bag").decoded(topics):
        if m.topic == balance:
            c = cv.balance_command_from_msg(msg)
            run.commands[c.stamp_ns] = (c.theta_ddot_rad_s2, c.tau0_nm)
        elif m.topic == com_state:
            com = cv.com_state_from_msg(msg)
            run.com_states[com.stamp_ns] = com.state
        elif m.topic == plan:
            run.plans.append(cv.plan_from_msg(msg))
        else:
            stamp = cv.time_msg_to_ns(msg.header.stamp)
            for st in msg.status:
                run.statuses.append(
                    (stamp, st.name, int(status_level(st)), st.message, status_values(st))
                )
    return run


def check_reached(run: Run, goal: tuple[float, float, float], label: str) -> None:
    """No fall, the goal reached, the hand-over continuous (no step between any two consecutive
    commands beyond ``MAX_STEP``, each switch at its plan's start); prints the figures."""
    s = run.summary
    x, y = s["final_position_m"]
    steps = run.max_steps()
    handovers = [v for v in run.status_values(names.DIAG_TVLQR) if "handover_late_s" in v]
    last = handovers[-1] if handovers else {}
    print(
        f"\n{label}: final ({x:.4f}, {y:.4f}, {s['final_yaw_rad']:.4f}) for goal {goal}: "
        f"error {s['goal_error_m'] * 1e3:.2f} mm, {s['goal_yaw_error_rad']:.2e} rad; "
        f"max command steps theta_ddot {steps[0]:.3f} rad/s^2, tau0 {steps[1]:.3f} N m; "
        f"last hand-over: late {last.get('handover_late_s')} s, theta_ddot step "
        f"{last.get('handover_theta_ddot_jump')}, theta reference step "
        f"{last.get('handover_theta_ref_jump')}, position reference step "
        f"{last.get('handover_position_ref_jump_m')} m; falls {s['falls']}, RTF "
        f"{s['real_time_factor']:.2f}"
    )
    assert s["falls"] == 0 and s["qp_failures"] == 0, s["_output"]
    assert s["sim_time_s"] == pytest.approx(run.summary["duration_s"]), s["_output"]
    assert steps[0] <= MAX_STEP[0] and steps[1] <= MAX_STEP[1], steps
    assert s["goal_error_m"] <= GOAL_TOLERANCE_M, s["_output"]
    assert s["goal_yaw_error_rad"] <= YAW_TOLERANCE_RAD, s["_output"]
    assert s["accepted_goal"] == pytest.approx(list(goal), abs=1e-9), s["_output"]
    assert handovers, "no hand-over reported"
    for v in handovers:
        jumps = abs(float(v["handover_theta_ddot_jump"])), abs(float(v["handover_tau0_jump"]))
        assert jumps[0] <= MAX_STEP[0] and jumps[1] <= MAX_STEP[1], v
        assert float(v["handover_late_s"]) == 0.0, v  # taken over at its start


def check_measured_handover(run: Run) -> None:
    """Lockstep: every mid-run plan planned from the com state at its start."""
    mid_run = [p for p in run.plans if p.stamp_ns > 0]
    assert mid_run
    for plan in mid_run:
        np.testing.assert_array_equal(plan.states[0], run.com_states[plan.stamp_ns])


@pytest.mark.slow
def test_goal_while_standing_lockstep(tmp_path):
    """Standing, a goal at 4 s from another process; at 8 s a goal 25 m away (rejected: beyond
    max_goal_distance_m) must not change what the summary measures against."""
    goal = (1.0, 0.3, 0.3)
    run = run_with_goals(
        tmp_path,
        "lockstep",
        "balance",
        [["--at", "4.0", "--goal", *map(str, goal)], ["--at", "8.0", "--goal", "25", "0", "0"]],
    )
    check_reached(run, goal, "lockstep, standing")
    check_measured_handover(run)
    assert run.summary["goals_seen"] == 2 and run.summary["plans"] == 1
    assert "exceeds max_goal_distance_m" in run.planner_log


@pytest.mark.slow
def test_goal_while_driving_lockstep(tmp_path):
    """Driving to the scenario's goal (1, 0) of t = 0, a new goal at 4 s from another process."""
    goal = (2.0, 0.5, 0.5)
    run = run_with_goals(
        tmp_path, "lockstep", "drive", [["--at", "4.0", "--goal", "2", "0.5", "0.5"]]
    )
    check_reached(run, goal, "lockstep, driving")
    check_measured_handover(run)
    assert run.summary["plans"] == 2


@pytest.mark.slow
def test_goal_while_standing_realtime(tmp_path):
    goal = (1.0, 0.3, 0.3)
    run = run_with_goals(
        tmp_path,
        "realtime",
        "balance",
        [["--at", "4.0", "--goal", "1", "0.3", "0.3"]],
        REALTIME_RUN_S,
    )
    check_reached(run, goal, "realtime, standing")


@pytest.mark.slow
def test_goal_while_driving_realtime(tmp_path):
    goal = (2.0, 0.5, 0.5)
    run = run_with_goals(
        tmp_path,
        "realtime",
        "drive",
        [["--at", "4.0", "--goal", "2", "0.5", "0.5"]],
        REALTIME_RUN_S,
    )
    check_reached(run, goal, "realtime, driving")


@pytest.mark.slow
def test_burst_of_200_goals_latest_wins(tmp_path):
    """200 goals in 1 s from another process while driving: the latest is reached, the others
    are superseded, counted and reported once; the planner keeps up (a few solves, not 200)."""
    burst = ["--at", "2.0", "--goal", "1.0", "0.2", "0.0", "--repeat", "200"]
    burst += ["--step", "0.005", "0.001", "0.002", "--rate", "200"]
    run = run_with_goals(tmp_path, "lockstep", "drive", [burst])
    (sent,) = run.senders
    last = (1.0 + 199 * 0.005, 0.2 + 199 * 0.001, 199 * 0.002)
    burst_plans = len(run.plans) - 1  # after the scenario's own plan of t = 0
    print(f"\nburst: {sent['sent']} goals sent in {sent['wall_s']:.3f} s, {burst_plans} plans")
    assert sent["sent"] == 200 and sent["wall_s"] <= 1.2
    check_reached(run, last, "lockstep, burst while driving")
    assert 1 <= burst_plans <= 3
    final = run.status_values(names.DIAG_PLANNER)[-1]
    received = int(final["goals_received"]) - 1
    superseded = int(final["goals_superseded"])
    lags = [float(v["latency_s"]) for v in run.status_values(names.DIAG_PLANNER)]
    superseded_lines = run.planner_log.count("rejected goal_pose: superseded")
    superseded_statuses = [
        m for _, n, _, m, _ in run.statuses if n == names.DIAG_PLANNER_INPUT and "superseded" in m
    ]
    print(
        f"burst: received {received}, superseded {superseded}, plans published {burst_plans}, "
        f"solves {final['solves']} (+{final['solves_abandoned']} abandoned), late replans "
        f"{final['late_replans']}; planner lag of the last goal {lags[-1]:.3f} s, max "
        f"{max(lags):.3f} s; superseded reported in {superseded_lines} log line(s) and "
        f"{len(superseded_statuses)} status(es)"
    )
    assert 0 < received <= 200 and superseded == received - burst_plans
    assert int(final["solves"]) <= 6 and max(lags) <= 5.0
    # one log line for the burst; the input status is WARN while it lasts, with the count
    assert superseded_lines == 1 and superseded_statuses


@pytest.mark.slow
def test_scheduled_goal_lockstep_deterministic(tmp_path):
    """A scenario goal at t > 0 (bringup's own, stamped with its time): two lockstep runs give
    identical commands, the hand-over included."""
    scenario = tmp_path / "late_goal.yaml"
    scenario.write_text(
        "name: late_goal\nrobot: krang\nduration_s: 6.0\ncontrol_period_s: 0.01\n"
        "goals:\n  - {time_s: 2.0, x: 0.5, y: 0.1, yaw: 0.2}\n"
    )
    end_ns = 6_000_000_000
    topics = ("/joint_states", "/wbc/effort_command", "/wip/balance_command")
    runs, logs = [], []
    for k in range(2):
        d = tmp_path / f"run{k}"
        s = run_bringup(
            d, *FULL, *SLOW_ARGS, "--scenario", str(scenario), "--record", str(d / "bag")
        )
        assert s["falls"] == 0 and s["plans"] == 1, s["_output"]
        runs.append(payloads(d / "bag", topics, end_ns))
        logs.append((d / "tvlqr.log").read_text())
    counts = assert_identical(*runs, 10_000_000, end_ns, topics)
    assert counts["/wip/balance_command"] == 61
    assert all("taken over at t = 2.300 s, at its start" in log for log in logs)


# --- the planner node alone (in-process, DDS) ---------------------------------------------


def test_goal_that_is_not_a_heading_is_rejected_with_one_line(capfd):
    """A goal pitched 90 deg is rejected with one clear line (a burst of them too), never
    planned as yaw 0; a goal tilted 0.005 rad (within goal_max_tilt_rad) is planned with its
    heading.  The node runs on sim time, as in the stack (its com states are sim-time stamped)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=["--ros-args", "-p", "use_sim_time:=true"])
    node = PlannerNode(context=ctx)
    probe = rclpy.create_node("probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    for n in (node, probe):
        ex.add_node(n)
    plans: list[JointTrajectory] = []
    diags: list[DiagnosticArray] = []
    probe.create_subscription(JointTrajectory, names.PLAN, plans.append, qos_for(names.PLAN))
    probe.create_subscription(
        DiagnosticArray, names.DIAGNOSTICS, diags.append, qos_for(names.DIAGNOSTICS)
    )
    pub_goal = probe.create_publisher(PoseStamped, names.GOAL_POSE, qos_for(names.GOAL_POSE))
    pub_com = probe.create_publisher(
        type(cv.com_state_to_msg(ComState(0, np.zeros(8), False))),
        names.COM_STATE,
        qos_for(names.COM_STATE),
    )

    def inputs():
        return [s for d in diags for s in d.status if s.name == names.DIAG_PLANNER_INPUT]

    try:
        spin_until(ex, lambda: False, 0.3)
        pub_com.publish(cv.com_state_to_msg(ComState(1_000_000_000, np.zeros(8), False)))
        assert spin_until(ex, lambda: node.scheduler.com is not None, 5.0)
        capfd.readouterr()
        for _ in range(5):
            pub_goal.publish(goal_message(1.0, 0.3, 0.3, pitch=math.pi / 2))
        assert not spin_until(ex, lambda: bool(plans), 5.0), "a pitched goal was planned"
        err = capfd.readouterr().err
        lines = [line for line in err.splitlines() if "not_yaw_only" in line]
        print(lines)
        assert len(lines) == 1 and "tilted 1.5708 rad" in lines[0], err
        status = inputs()[0]  # reported at once; WARN while such goals come, then OK
        assert status_level(status) == DiagLevel.WARN and "not_yaw_only" in status.message
        # nearly a heading (RViz sends exact ones; a float32 tool may not): planned
        pub_goal.publish(goal_message(1.0, 0.3, 0.3, pitch=0.005))
        assert spin_until(ex, lambda: len(plans) == 1, 30.0)
        final = cv.plan_from_msg(plans[0]).states[-1]
        assert final[1] == pytest.approx(0.3, abs=5e-3)  # the heading given, not 0
        assert np.hypot(final[6] - 1.0, final[7] - 0.3) < 0.05
        assert node.inputs.rejections.counts == {"goal_pose: not_yaw_only": 5}  # all counted
    finally:
        ex.shutdown()
        for n in (node, probe):
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
