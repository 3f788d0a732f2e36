"""The stack over DDS, one process per node: lockstep determinism, start order, the full loop.

Determinism is checked on recorded bags: two runs of the same scenario must give, stamp by
stamp, byte-identical CDR payloads on ``/joint_states``, ``/wbc/effort_command`` and
``/wip/balance_command`` (only the first ``duration`` of each run; the initial state that the
sim re-publishes while waiting is the same message each time).

``WIP_TEST_WBC_MODULE`` (default ``wip_wbc.wbc_node``) selects the wbc implementation the
full-stack tests run, so a candidate fix can be tried without touching the tree.
"""

from __future__ import annotations

import atexit
import functools
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import pytest
from wip_msgs_py.bag.reader import BagReader

pytestmark = pytest.mark.dds

BRINGUP = [sys.executable, "-m", "wip_sim_bridge.bringup", "--progress", "lines"]
RESPONDER = ["--high-level", "none", "--low-level", "responder"]
WBC_MODULE = os.environ.get("WIP_TEST_WBC_MODULE", "wip_wbc.wbc_node")
FULL = ["--node-module", f"wbc={WBC_MODULE}", "--stall-timeout", "10"]
DETERMINISTIC_TOPICS = ("/joint_states", "/wbc/effort_command", "/wip/balance_command")


def run_bringup(run_dir: Path, *args: str, timeout: float = 180.0) -> dict:
    """Run bringup to completion; return its summary (asserting no child survived)."""
    proc = subprocess.run(
        [*BRINGUP, "--log-dir", str(run_dir), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=dict(os.environ),
    )
    summary_file = run_dir / "summary.json"
    assert summary_file.exists(), proc.stdout + proc.stderr
    summary = json.loads(summary_file.read_text())
    summary["_output"] = proc.stdout + proc.stderr
    summary["_returncode"] = proc.returncode
    pids = json.loads((run_dir / "children.json").read_text())
    for pid in pids.values():
        assert not Path(f"/proc/{pid}").exists() or _zombie(pid), f"orphan {pid}"
    return summary


def _zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def payloads(bag: Path, topics, end_ns: int) -> dict[str, dict[int, set[bytes]]]:
    """``{topic: {header stamp: {distinct CDR payloads}}}`` for stamps <= ``end_ns``."""
    out: dict[str, dict[int, set[bytes]]] = {t: defaultdict(set) for t in topics}
    for m, msg in BagReader(bag).decoded(topics):
        # the header stamp (publish_time is the receive time for a zero stamp)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if stamp <= end_ns:
            out[m.topic][stamp].add(bytes(m.data))
    return out


def assert_identical(a: dict, b: dict, period_ns: int, end_ns: int, topics) -> dict[str, int]:
    """Same stamps, one payload per stamp, identical between runs; return per-topic counts."""
    counts = {}
    for topic in topics:
        sa, sb = a[topic], b[topic]
        assert sa, f"{topic}: nothing recorded"
        assert sorted(sa) == sorted(sb), (
            f"{topic}: stamps differ: only in run 1 {sorted(set(sa) - set(sb))[:5]}, "
            f"only in run 2 {sorted(set(sb) - set(sa))[:5]}"
        )
        multi = {t: len(v) for t, v in sa.items() if len(v) > 1}
        assert not multi, f"{topic}: several payloads for one stamp in run 1: {multi}"
        differ = [t for t in sorted(sa) if sa[t] != sb[t]]
        assert not differ, (
            f"{topic}: {len(differ)} of {len(sa)} stamps differ, first at {differ[0] * 1e-9:.3f} s"
        )
        counts[topic] = len(sa)
    # the sensor stream covers every control period from 0 to the end
    js = sorted(a["/joint_states"])
    assert js == list(range(0, end_ns + 1, period_ns)), "recording has gaps"
    return counts


def test_lockstep_bit_identical_sim_and_responder(tmp_path):
    """Two lockstep runs (sim + PD responder, with a scheduled push): identical payloads."""
    args = [*RESPONDER, "--scenario", "push", "--duration", "1.2"]
    runs = []
    for k in range(2):
        d = tmp_path / f"run{k}"
        s = run_bringup(d, *args, "--record", str(d / "bag"))
        assert s["children_exit_codes"] == {"responder": 0, "sim": 0, "recorder": 0}, s["_output"]
        runs.append(payloads(d / "bag", DETERMINISTIC_TOPICS[:2], 1_200_000_000))
    counts = assert_identical(*runs, 10_000_000, 1_200_000_000, DETERMINISTIC_TOPICS[:2])
    assert counts == {"/joint_states": 121, "/wbc/effort_command": 121}  # 0 .. 1.2 s


def test_nodes_start_in_any_order(tmp_path):
    """The sim waits for its first command, the responder for its first state: either order."""
    from wip_msgs_py.paths import config_path
    from wip_sim_bridge.bringup.supervisor import ChildSpec, Supervisor

    sim = ChildSpec(
        "sim",
        "wip_sim_bridge.sim.sim_node",
        ("--ros-args", "--params-file", str(config_path("sim.yaml")), "-p", "end_time:=0.3"),
    )
    responder = ChildSpec("responder", "wip_sim_bridge.sim.responder_node")
    for order in ([sim, responder], [responder, sim]):
        log_dir = tmp_path / order[0].name
        with Supervisor([order[0]], log_dir=log_dir / "a") as first:
            time.sleep(0.5)  # the first one is starting or waiting
            first.check_alive()
            with Supervisor([order[1]], log_dir=log_dir / "b") as second:
                log = log_dir / ("a" if order[0] is sim else "b") / "sim.log"
                deadline = time.monotonic() + 60
                while "end_time 0.3 s reached" not in log.read_text():
                    assert time.monotonic() < deadline, log.read_text()
                    second.check_alive()
                    time.sleep(0.05)
                codes = second.stop()
            codes.update(first.stop())
        assert codes == {"sim": 0, "responder": 0}, order


REACH_S = 2.0
"""Duration of the recorded reach runs shared by this module, test_replay and
test_stack_inprocess (long enough for the 10 cm reach to converge)."""


@functools.cache
def recorded_reach_run(k: int) -> tuple[Path, dict]:
    """Run ``k`` of the full stack on the reach scenario, recorded: ``(run dir, summary)``.

    Cached for the test session (shared by the determinism, replay and in-process tests)."""
    d = Path(_session_dir()) / f"reach{k}"
    s = run_bringup(
        d, *FULL, "--scenario", "reach", "--duration", str(REACH_S), "--record", str(d / "bag")
    )
    return d, s


@functools.cache
def _session_dir() -> str:
    path = tempfile.mkdtemp(prefix="wip_stack_runs_")
    atexit.register(shutil.rmtree, path, True)
    return path


def test_full_stack_reach_lockstep_deterministic():
    """sim, planner, tvlqr and wbc as four processes: the reach scenario, twice, identical."""
    end_ns = round(REACH_S * 1e9)
    runs, summaries = [], []
    for k in range(2):
        d, s = recorded_reach_run(k)
        assert not any("stalled" in f or "exited" in f for f in s["failed"]), s["_output"]
        assert s["falls"] == 0 and s["sim_time_s"] == pytest.approx(REACH_S)
        summaries.append(s)
        runs.append(payloads(d / "bag", DETERMINISTIC_TOPICS, end_ns))
    counts = assert_identical(*runs, 10_000_000, end_ns, DETERMINISTIC_TOPICS)
    assert counts["/wbc/effort_command"] == 201  # every state 0 .. 2.0 s answered
    assert counts["/wip/balance_command"] == 21  # one per 0.1 s TVLQR period, 0 .. 2.0 s
    a, b = summaries
    for key in ("final_x_m", "max_abs_theta_rad", "ee_error_m", "clamps", "qp_failures"):
        assert a[key] == b[key], key


@pytest.mark.slow
def test_goal_pose_from_another_node_replans_and_drives_there(tmp_path):
    """A separate node sends an RViz-style goal (odom, yaw only, stamped with its clock on sim
    time) during the run:
    the planner replans from the current com state, TVLQR tracks, the robot drives there.

    The goal reaches the planner at a wall-clock moment, so the plan lands some 0.2-0.3 wall s
    (0.7-1 sim s at this stack's ~3x real time, more on a loaded machine) after its start
    stamp and the robot first catches up with it: 12 s of sim time leave room for that (at
    8 s, one CI run was still 15 cm short while local runs ended within 1 cm)."""
    from wip_sim_bridge.bringup.supervisor import ChildSpec, Supervisor

    goal = ChildSpec(
        "goal_publisher",
        "wip_sim_bridge.bringup.goal_publisher_node",
        (
            "--ros-args",
            "-p",
            "use_sim_time:=true",
            "-p",
            "goal_x:=[1.0]",
            "-p",
            "goal_y:=[0.3]",
            "-p",
            "goal_yaw:=[0.3]",
            "-p",
            "at_sim_times:=[0.5]",
            "-p",
            "exit_when_done:=true",
        ),
    )
    with Supervisor([goal], log_dir=tmp_path / "goal") as sup:
        s = run_bringup(tmp_path / "run", *FULL, "--scenario", "balance", "--duration", "12.0")
        sup.processes["goal_publisher"].wait(timeout=10)
        codes = sup.stop()
    assert codes == {"goal_publisher": 0}
    log = (tmp_path / "goal" / "goal_publisher.log").read_text()
    assert "goal 1: (1.000, 0.300) yaw 0.300 in odom" in log
    assert s["goals_seen"] == 1 and s["plans"] == 1, s["_output"]
    assert s["falls"] == 0 and s["qp_failures"] == 0
    x, y = s["final_position_m"]
    print(f"goal (1.0, 0.3, 0.3): final ({x:.4f}, {y:.4f}, {s['final_yaw_rad']:.4f})")
    assert s["goal_error_m"] < 0.05, s["_output"]
    assert s["goal_yaw_error_rad"] < 0.1, s["_output"]


@pytest.mark.slow
def test_mpc_and_weighted_qp_lockstep_deterministic(tmp_path):
    """The baselines of [8] over DDS (mpc_node, weighted QP, dense H): three runs, identical
    payloads.  (Before the wbc loaded proxsuite's portable build, about half of the run pairs
    differed from t = 0 by ~1e-12 N m: wip_wbc/qp_backend.py.)"""
    end_ns = 500_000_000
    runs = []
    for k in range(3):
        d = tmp_path / f"run{k}"
        args = ("--scenario", "reach", "--duration", "0.5", "--record", str(d / "bag"))
        s = run_bringup(d, *FULL, "--high-level", "mpc", "--low-level", "weighted_qp", *args)
        assert not any("stalled" in f or "exited" in f for f in s["failed"]), s["_output"]
        runs.append(payloads(d / "bag", DETERMINISTIC_TOPICS, end_ns))
    for other in runs[1:]:
        counts = assert_identical(runs[0], other, 10_000_000, end_ns, DETERMINISTIC_TOPICS)
        assert counts["/wbc/effort_command"] == 51


@pytest.mark.slow
def test_full_stack_drive_lockstep_deterministic(tmp_path):
    """A scenario with a t = 0 goal: bringup plans before the sim starts and waits until the
    high level has installed the plan, so the com state stamped 0 is answered along the plan
    in every run; two runs give identical payloads."""
    end_ns = 1_500_000_000
    runs = []
    for k in range(2):
        d = tmp_path / f"run{k}"
        args = ("--scenario", "drive", "--duration", "1.5", "--record", str(d / "bag"))
        s = run_bringup(d, *FULL, *args)
        assert s["plans"] == 1 and s["first_tracking_mode"] == "track", s["_output"]
        assert s["final_x_m"] > 0.01  # driving
        runs.append(payloads(d / "bag", DETERMINISTIC_TOPICS, end_ns))
    counts = assert_identical(*runs, 10_000_000, end_ns, DETERMINISTIC_TOPICS)
    assert counts["/wip/balance_command"] == 16
