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
from wip_sim_bridge.bringup.supervisor import native_stacks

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


def _teardown_watchdog_in_middleware(text: str) -> bool:
    """Whether ``text`` holds the dump of ``sync_ros.tear_down``'s watchdog (faulthandler's
    "Timeout (...)!") with the main thread (the one in ``run_node``) stopped inside rclpy, or
    in the C++ executor's shutdown called from ``tear_down``: the documented bounded exit
    when Fast DDS's participant deletion spins (docs/faults.md), not a hang in this code."""
    if "Timeout (" not in text:
        return False
    dump = text[text.index("Timeout (") :]
    for block in re.split(r"\n(?=Thread 0x|Current thread)", dump):
        if " in run_node" in block:
            frames = [ln for ln in block.splitlines() if ln.startswith("  File ")]
            return bool(frames) and ("/rclpy/" in frames[0] or frames[0].endswith(" in tear_down"))
    return False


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


def _fatal_line(executable: str, *ros_args: str) -> str:
    """The one line a node started with ``ros_args`` prints before it exits with code 1."""
    out = subprocess.run(
        [sys.executable, "-m", EXECUTABLES[executable], "--ros-args", *ros_args],
        capture_output=True,
        text=True,
        timeout=120,
        env=CHILD_ENV,
    )
    assert out.returncode == 1, out.stdout + out.stderr
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "[FATAL]" in lines[0], out.stderr
    assert "Traceback" not in out.stderr and not out.stdout.strip(), out.stdout + out.stderr
    return lines[0]


@pytest.mark.parametrize("executable", sorted(EXECUTABLES))
def test_a_missing_params_file_is_one_fatal_line_and_exit_code_1(executable, tmp_path):
    missing = tmp_path / "no_such.yaml"
    assert str(missing) in _fatal_line(executable, "--params-file", str(missing))


@pytest.mark.parametrize("executable", ["sim_node", "wbc_node", "tvlqr_node", "mpc_node"])
def test_a_realtime_priority_out_of_range_is_one_fatal_line_and_exit_code_1(executable):
    line = _fatal_line(executable, "-p", "realtime_priority:=100")
    assert "realtime_priority must be an integer in [0, 99], got 100" in line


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


def _append_native_stacks(pid: int, log: Path) -> None:
    """Append every thread's native backtrace of process ``pid`` to ``log``."""
    with open(log, "a") as fh:
        fh.write("\n--- native stacks (gdb) ---\n" + native_stacks(pid))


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
        for role, p in procs.items():
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                # still running 20 s after SIGINT: the native stacks of its threads (where a
                # lock is held: faulthandler shows Python frames only) go into its log, then
                # SIGABRT makes its faulthandler (PYTHONFAULTHANDLER) print the Python stacks,
                # and the round reports it (exit code -6) with that log
                _append_native_stacks(p.pid, logs[role])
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
    20 s, and nothing it (or a bringup child) printed holds a traceback or a FATAL line; or,
    counted apart and printed, a node ends by the teardown watchdog while Fast DDS's
    participant deletion spins (exit 1, its dump showing the main thread in rclpy's teardown:
    ``_teardown_watchdog_in_middleware``), the bounded stop docs/faults.md describes."""
    rng = random.Random(14)
    counts: dict[str, int] = {}
    bounded: dict[str, int] = {}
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
                watchdog = _teardown_watchdog_in_middleware(text)
                clean_code = 130 if role == "bringup" else 0  # bringup: a child's dump only
                expected = clean_code if role == "bringup" or not watchdog else 1
                ok = code == expected and not PROBLEM.search(text)
                ok = ok and (watchdog or "Timeout (" not in text)
                counts[role] = counts.get(role, 0) + (ok and not watchdog)
                if ok and watchdog:
                    bounded[role] = bounded.get(role, 0) + 1
                if not ok:
                    problems.append(f"round {k} {role} (exit {code}):\n{text[-12000:]}")
    finally:
        ex.shutdown()
        observer.destroy_node()
        rclpy.try_shutdown(context=ctx)
    print(f"clean SIGINT stops of {SIGINT_ROUNDS}: {counts}; ended by the watchdog: {bounded}")
    assert not problems, f"{len(problems)} unclean stops, {counts}:\n" + "\n".join(problems[:3])


# A node whose teardown does not end: ``sum`` over a huge range runs in C holding the GIL, as
# Fast DDS's spinning participant deletion does (so no Python thread could end it either).
STUCK_TEARDOWN = """
import sys
from rclpy.node import Node
from wip_msgs_py import sync_ros
sync_ros.TEARDOWN_TIMEOUT_S = 1.0
class Stuck(Node):
    def __init__(self):
        super().__init__("stuck_teardown")
        print("up", flush=True)
    def destroy_node(self):
        if sys.argv[1] == "stuck":
            sum(range(10**13))
        super().destroy_node()
sync_ros.run_node(Stuck, [])
print("returned", flush=True)
import time
time.sleep(1.5)  # past TEARDOWN_TIMEOUT_S: the watchdog was cancelled
"""


@pytest.mark.parametrize("teardown", ["stuck", "normal"])
def test_a_teardown_that_does_not_end_ends_the_process_after_the_timeout(teardown):
    """SIGINT, then a teardown stuck in C with the GIL held: the process exits with code 1
    within the timeout (1 s here) plus start-up slack, its stack (``destroy_node``) on stderr;
    a teardown that ends returns from ``run_node``, and the cancelled watchdog never fires."""
    proc = subprocess.Popen(
        [sys.executable, "-c", STUCK_TEARDOWN, teardown],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=CHILD_ENV,
    )
    assert proc.stdout is not None and proc.stdout.readline() == "up\n"
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    if teardown == "stuck":
        assert proc.returncode == 1, err
        assert time.monotonic() - t0 < 10.0
        assert "Timeout (0:00:01)!" in err and "in destroy_node" in err, err
        assert not _teardown_watchdog_in_middleware(err)  # stuck in this node's own code
        assert "returned" not in out
    else:
        assert proc.returncode == 0, err
        assert out == "returned\n" and "Timeout" not in err, err


WATCHDOG_DUMP = """[INFO] [1.0] [wbc]: stopping
Timeout (0:00:08)!
Thread 0x00007fc0a5ffb6c0 (most recent call first):
  File "/usr/lib/python3.12/threading.py", line 355 in wait
  File "/usr/lib/python3.12/threading.py", line 1030 in _bootstrap
Thread 0x00007fc0ae4c24c0 (most recent call first):
  File "/venv/lib/python3.12/site-packages/rclpy/node.py", line 1965 in destroy_node
  File "/repo/wip_msgs_py/wip_msgs_py/sync_ros.py", line 170 in tear_down
  File "/repo/wip_msgs_py/wip_msgs_py/sync_ros.py", line 230 in run_node
  File "/repo/wip_wbc/wip_wbc/wbc_node.py", line 676 in main
"""


def test_the_watchdog_dump_is_told_apart_from_a_hang_in_this_code():
    """The SIGINT test's classifier: the main thread stopped in rclpy (or in the executor's
    C++ shutdown, whose innermost Python frame is ``tear_down``) is the middleware's spin; in
    a node's own code, or no dump at all, it is not."""
    assert _teardown_watchdog_in_middleware(WATCHDOG_DUMP)
    in_executor = WATCHDOG_DUMP.replace(
        '  File "/venv/lib/python3.12/site-packages/rclpy/node.py", line 1965 in destroy_node\n', ""
    )
    assert _teardown_watchdog_in_middleware(in_executor)
    ours = WATCHDOG_DUMP.replace("/venv/lib/python3.12/site-packages/rclpy/node.py", "/repo/x.py")
    assert not _teardown_watchdog_in_middleware(ours)
    assert not _teardown_watchdog_in_middleware(WATCHDOG_DUMP.split("Timeout")[0])
    no_main = WATCHDOG_DUMP.replace(" in run_node", " in spin")
    assert not _teardown_watchdog_in_middleware(no_main)
