"""The command line as the README shows it: ``goal_publisher_node --x 1.0 --y 0.5 --yaw 0.5``,
one FATAL line for a missing parameter file, and SIGINT stopping every node without a
traceback while the stack runs (20 stops of each)."""

from __future__ import annotations

import math
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import JointTrajectory
from wip_msgs_py.paths import config_path
from wip_msgs_py.qos import clock_qos, qos_for
from wip_msgs_py.sync_ros import spin_until

from wip_msgs_py import conversions as cv
from wip_msgs_py import names

pytestmark = pytest.mark.dds

EXECUTABLES = {  # console script -> module
    "sim_node": "wip_sim_bridge.sim.sim_node",
    "wbc_node": "wip_wbc.wbc_node",
    "planner_node": "wip_planner.planner_node",
    "tvlqr_node": "wip_tvlqr.tvlqr_node",
    "mpc_node": "wip_tvlqr.mpc_node",
    "goal_publisher_node": "wip_sim_bridge.bringup.goal_publisher_node",
    "responder_node": "wip_sim_bridge.sim.responder_node",
}
CHILD_ENV = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
SIGINT_CHILD_ENV = {**CHILD_ENV, "PYTHONFAULTHANDLER": "1"}
"""The SIGINT rounds' children: a stack dump on SIGABRT (a child that does not stop)."""
PROBLEM = re.compile(r"Traceback|\[FATAL\]|Exception in |context is invalid")
"""What a clean stop never prints: a Python traceback, a FATAL log line, an executor's
"Exception in '...' callback", a publication on a context already shut down."""


def test_goal_publisher_short_form_sends_the_goal_and_exits():
    """``goal_publisher_node --x 1.0 --y 0.5 --yaw 0.5`` sends that goal to the planner (a node
    named ``wip_planner`` here) and exits with code 0; the goal is stamped 0 ("now" on the
    planner's clock), so a planner on sim time takes it as well as one on the wall clock."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    planner = rclpy.create_node(names.PLANNER_NODE, context=ctx)
    got: list[PoseStamped] = []
    planner.create_subscription(PoseStamped, names.GOAL_POSE, got.append, qos_for(names.GOAL_POSE))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(planner)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            EXECUTABLES["goal_publisher_node"],
            *["--x", "1.0", "--y", "0.5", "--yaw", "0.5"],
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=CHILD_ENV,
    )
    try:
        assert spin_until(ex, lambda: bool(got), 60.0), "no goal received"
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        ex.shutdown()
        planner.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert proc.returncode == 0 and not PROBLEM.search(out), out
    goal = got[0]
    assert (goal.pose.position.x, goal.pose.position.y) == (1.0, 0.5)
    q = goal.pose.orientation
    assert 2.0 * math.atan2(q.z, q.w) == pytest.approx(0.5, abs=1e-12)
    assert goal.header.frame_id == names.ODOM_FRAME and len(got) == 1
    assert cv.time_msg_to_ns(goal.header.stamp) == 0


@pytest.mark.parametrize("executable", sorted(EXECUTABLES))
def test_a_missing_params_file_is_one_fatal_line_and_exit_code_1(executable, tmp_path):
    missing = tmp_path / "no_such.yaml"
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            EXECUTABLES[executable],
            "--ros-args",
            "--params-file",
            str(missing),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=CHILD_ENV,
    )
    assert out.returncode == 1, out.stdout + out.stderr
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "[FATAL]" in lines[0] and str(missing) in lines[0], out.stderr
    assert "Traceback" not in out.stderr and not out.stdout.strip(), out.stdout + out.stderr


SIGINT_ROUNDS = 20
BRINGUP_EVERY = 4
"""A bringup (its own sim and responder children) runs beside the stack in every 4th round:
5 stops of it, 20 of each node, in a test that costs ~16 CPU-s a round."""


def _stack(ns: str, bag: Path) -> dict[str, list[str]]:
    """The command lines of one mid-run stack in ``ns``: sim (lockstep), wbc, tvlqr, planner
    and a goal publisher closing the loop, an mpc_node and a responder_node answering the same
    inputs on side topics (so each works at its rate without driving the robot), a recorder."""
    ros = ["--ros-args", "-r", f"__ns:={ns}", "-r", f"{names.CLOCK}:={ns}{names.CLOCK}"]
    sim_time = ["-p", "use_sim_time:=true"]

    def node(exe: str, *args: str) -> list[str]:
        return [sys.executable, "-m", EXECUTABLES[exe], *ros, *args]

    def params(file: str) -> list[str]:
        return ["--params-file", str(config_path(file))]

    return {
        "sim": node("sim_node", *params("sim.yaml")),
        "wbc": node("wbc_node", *params("wbc.yaml"), *sim_time),
        "tvlqr": node("tvlqr_node", *params("tvlqr.yaml"), *sim_time),
        "planner": node("planner_node", *params("planner.yaml"), *sim_time),
        "mpc": node(
            "mpc_node",
            *params("mpc.yaml"),
            *sim_time,
            "-r",
            f"{names.BALANCE_COMMAND}:=mpc/balance_command",
        ),
        "goal": node(
            "goal_publisher_node", "-p", "goal_x:=[0.3]", "-p", "at_sim_times:=[0.3]", *sim_time
        ),
        "responder": node(
            "responder_node", "-r", f"{names.EFFORT_COMMAND}:=responder/effort_command"
        ),
        "recorder": [
            sys.executable,
            "-m",
            "wip_msgs_py.bag",
            "record",
            "--all",
            "-x",
            f"^(?!{ns}/)",
            "-o",
            str(bag),
            *ros,
        ],
    }


def _sigint_round(ex, observer, k: int, tmp_path: Path, delay_s: float) -> dict[str, tuple]:
    """Start the stack of round ``k`` and a bringup, wait until it runs, SIGINT every process
    ``delay_s`` later; ``{role: (exit code, everything it printed)}``."""
    ns = f"/sig{os.getpid()}_{k}"
    clock = {"ns": -1}
    plans: list[JointTrajectory] = []
    sub_clock = observer.create_subscription(
        Clock, ns + names.CLOCK, lambda m: clock.update(ns=cv.time_msg_to_ns(m.clock)), clock_qos()
    )
    sub_plan = observer.create_subscription(
        JointTrajectory, names.resolve_topic(names.PLAN, ns), plans.append, qos_for(names.PLAN)
    )
    cmds = _stack(ns, tmp_path / f"bag{k}")
    bringup_dir = tmp_path / f"bringup{k}"
    with_bringup = k % BRINGUP_EVERY == 0
    if with_bringup:
        cmds["bringup"] = [
            *(sys.executable, "-m", "wip_sim_bridge.bringup", "--scenario", "balance"),
            *("--high-level", "none", "--low-level", "responder", "--duration", "100"),
            *("--progress", "lines", "--namespace", ns + "_b", "--log-dir", str(bringup_dir)),
        ]
    logs = {role: tmp_path / f"{role}{k}.log" for role in cmds}
    procs: dict[str, subprocess.Popen] = {}

    def running() -> bool:
        dead = {r: p.returncode for r, p in procs.items() if p.poll() is not None}
        assert not dead, f"round {k}: exited early {dead}"
        progress = not with_bringup or re.search(r"t = \d+\.\d+ / 100", logs["bringup"].read_text())
        return clock["ns"] >= 500_000_000 and bool(plans) and bool(progress)

    try:
        for role, cmd in cmds.items():
            with open(logs[role], "w") as fh:
                procs[role] = subprocess.Popen(
                    cmd, stdout=fh, stderr=subprocess.STDOUT, env=SIGINT_CHILD_ENV
                )
        assert spin_until(ex, running, 180.0), f"round {k}: the stack did not run"
        spin_until(ex, lambda: False, delay_s)  # anywhere mid-run
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 20.0
        for p in procs.values():
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                # still running 20 s after SIGINT: SIGABRT makes its faulthandler
                # (PYTHONFAULTHANDLER) print every thread's stack into its log, and the
                # round reports it (exit code -6) with that log
                p.send_signal(signal.SIGABRT)
                p.wait(timeout=10.0)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
        observer.destroy_subscription(sub_clock)
        observer.destroy_subscription(sub_plan)
    out = {role: (p.returncode, logs[role].read_text()) for role, p in procs.items()}
    if with_bringup:
        children = "".join(c.read_text() for c in sorted(bringup_dir.glob("*.log")))
        out["bringup"] = (out["bringup"][0], out["bringup"][1] + children)
    return out


@pytest.mark.slow
def test_sigint_stops_every_node_mid_run_without_a_traceback(tmp_path):
    """20 rounds: the whole stack (and, every ``BRINGUP_EVERY``-th round, a bringup beside it)
    runs in lockstep past 0.5 s of sim time and past the goal's plan, then every process gets
    SIGINT at once, mid-traffic.  Each exits with code 0 (bringup: 130, interrupted) within
    20 s, and nothing it (or a bringup child) printed holds a traceback or a FATAL line."""
    rng = random.Random(14)
    counts: dict[str, int] = {}
    problems: list[str] = []
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    observer = rclpy.create_node("sigint_observer", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(observer)
    try:
        for k in range(SIGINT_ROUNDS):
            results = _sigint_round(ex, observer, k, tmp_path, rng.uniform(0.0, 0.3))
            for role, (code, text) in results.items():
                ok = code == (130 if role == "bringup" else 0) and not PROBLEM.search(text)
                counts[role] = counts.get(role, 0) + ok
                if not ok:
                    problems.append(f"round {k} {role} (exit {code}):\n{text[-3000:]}")
    finally:
        ex.shutdown()
        observer.destroy_node()
        rclpy.try_shutdown(context=ctx)
    print(f"clean SIGINT stops of {SIGINT_ROUNDS}: {counts}")
    assert not problems, f"{len(problems)} unclean stops, {counts}:\n" + "\n".join(problems[:3])
