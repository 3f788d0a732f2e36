"""bringup: scenario files, child parameters, the run's summary, and no orphans on any exit.

The DDS runs here use the sim with the PD ``responder_node`` as low level (``--high-level none
--low-level responder``): they pin bringup's process handling and metrics, independent of the
controllers (the full stack is in ``test_stack*.py``).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from wip_sim_bridge.bringup.scenario import (
    ScenarioError,
    load_scenario,
    parse_scenario,
    scenario_names,
)
from wip_sim_bridge.sim.sim_node import PARAMETERS as SIM_PARAMETERS

from wip_sim_bridge import bringup

BRINGUP = [sys.executable, "-m", "wip_sim_bridge.bringup"]
RESPONDER = ["--high-level", "none", "--low-level", "responder", "--progress", "lines"]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie still answers kill(0): look at its state
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def _wait_gone(pids, timeout_s: float = 15.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        left = [p for p in pids if _alive(p)]
        if not left:
            return []
        time.sleep(0.05)
    return [p for p in pids if _alive(p)]


def test_help_exits_zero_without_ros():
    proc = subprocess.run([*BRINGUP, "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    for option in ("--scenario", "--robot", "--mode", "--high-level", "--low-level"):
        assert option in proc.stdout
    for option in ("--duration", "--record"):
        assert option in proc.stdout
    assert "reach" in proc.stdout  # the shipped scenarios are listed
    # the ROS-free parts import without rclpy
    code = (
        "import sys, wip_sim_bridge.bringup, wip_sim_bridge.bringup.scenario; "
        "print('rclpy' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "False", out.stderr


def test_every_shipped_scenario_loads_and_maps_to_sim_parameters():
    found = scenario_names()
    assert {"reach", "balance", "push", "drive", "tray_cup"} <= set(found)
    for name in found:
        sc = load_scenario(name)
        assert sc.name == name
        params = sc.sim_parameters()
        assert set(params) <= set(SIM_PARAMETERS), name
        if sc.pushes:
            assert len(params["push_forces"]) == 3 * len(params["push_start_times"])


@pytest.mark.parametrize(
    "data, text",
    [
        ({"name": "x", "robots": "krang"}, "unknown keys"),
        ({"name": "x", "robot": "atlas"}, "robot must be"),
        ({"name": "x", "duration_s": -1}, "duration_s"),
        (
            {"name": "x", "hand_targets": [{"hand": "middle", "time_s": 0, "offset_m": [0, 0, 0]}]},
            "hand",
        ),
        ({"name": "x", "hand_targets": [{"hand": "left", "time_s": 0, "offset_m": [0, 0]}]}, "3"),
        ({"name": "x", "goals": [{"time_s": -1.0, "x": 1.0}]}, "time"),
        (
            {"name": "x", "robot": "krang_planar", "goals": [{"time_s": 0, "x": 1, "y": 1}]},
            "planar",
        ),
        ({"description": "no name"}, "name"),
    ],
)
def test_bad_scenarios_rejected(data, text):
    with pytest.raises(ScenarioError, match=text):
        parse_scenario(data)


def test_child_parameters_follow_options(tmp_path):
    opts = bringup.parse_options(
        [
            "--scenario",
            "push",
            "--mode",
            "realtime",
            "--high-level",
            "mpc",
            "--low-level",
            "weighted_qp",
            "--duration",
            "1.5",
            "--record",
            str(tmp_path / "bag"),
            "--sim-param",
            "command_hold:=0.25",
        ]
    )
    sc = bringup.resolve(opts)
    assert sc.duration_s == 1.5 and sc.name == "push"
    first, sim = bringup.child_specs(opts, sc, tmp_path)
    roles = [c.name for c in first]
    assert roles == ["planner", "mpc", "wbc", "recorder"]
    assert sim.module == "wip_sim_bridge.sim.sim_node"
    modules = {c.name: c.module for c in first}
    assert modules["mpc"] == "wip_tvlqr.mpc_node" and modules["wbc"] == "wip_wbc.wbc_node"

    def override(role):
        return yaml.safe_load((tmp_path / "params" / f"{role}.yaml").read_text())["/**"][
            "ros__parameters"
        ]

    p = override("sim")
    assert p["mode"] == "realtime" and p["command_hold"] == 0.25
    assert p["push_start_times"] == [1.0] and p["push_forces"] == [40.0, 0.0, 0.0]
    assert "use_sim_time" not in p  # the sim is the clock
    w = override("wbc")
    assert w["controller"] == "weighted_qp" and w["use_sim_time"] is True
    assert w["control_period_s"] == sc.control_period_s
    assert override("planner")["use_sim_time"] is True
    # realtime: the stream subscriptions best-effort (a paused consumer cannot stall its
    # producer's publish), by the standard QoS overrides; the sim's effort input stays reliable
    best_effort = {"subscription": {"reliability": "best_effort"}}
    assert w["qos_overrides"] == {
        "/joint_states": best_effort,
        "/imu/data": best_effort,
        "/wip/balance_command": best_effort,
    }
    for role in ("planner", "mpc"):
        assert override(role)["qos_overrides"] == {"/wip/com_state": best_effort}
    assert "qos_overrides" not in p
    # no tray here: no payload; the high level gets the simplified model lumped at the start
    assert not any(k.startswith("payload") for k in w)
    wip = override("planner")["wip"]
    assert wip == override("mpc")["wip"] and wip["com_distance_m"] == pytest.approx(0.505, abs=2e-3)
    # each child gets its config/ file first, then the override, and single-threaded BLAS
    args = sim.args
    assert args[0] == "--ros-args" and args[2].endswith("sim.yaml")
    assert args[4].endswith("params/sim.yaml")
    assert sim.env["OMP_NUM_THREADS"] == "1"
    rec = next(c for c in first if c.name == "recorder")
    assert rec.args[:2] == ("record", "--all")


def test_tray_scenario_gives_the_wbc_its_payload_and_the_high_level_the_lumped_model():
    """As in the experiments (payload_model tray_and_cup, simplified_model lumped): wbc_node's
    model built from the payload parameters lumps, at the start state, to the simplified model
    the planner and TVLQR are given."""
    from wip_planner.params import WipParameters
    from wip_sim_bridge.bringup.scenario import scenario_simulator
    from wip_wbc.model import FullBodyModel

    sc = load_scenario("tray_cup")
    params = bringup.node_parameters(bringup.Options(scenario="tray_cup"), sc)
    w = params["wbc"]
    assert w["payload_frame"] == "left_hand" and w["payload_mass_kg"] == pytest.approx(0.8)
    model = FullBodyModel.load("krang")
    model.attach_payload(
        w["payload_frame"], w["payload_mass_kg"], w["payload_com_m"], w["payload_inertia_kgm2"]
    )
    expected, _ = WipParameters.from_lumped(model.lumped_body(scenario_simulator(sc).full_state()))
    assert WipParameters.from_dict(params["planner"]["wip"]) == expected
    assert WipParameters.from_dict(params["tvlqr"]["wip"]) == expected


def test_expectations_checked_with_numbers():
    m = bringup.Metrics(duration_s=1.0, falls=1, max_abs_theta_rad=0.1)
    failed = bringup.check_expectations(m, {"falls": 0, "max_abs_theta_rad": 0.2})
    assert failed == ["falls = 1 > 0"]
    assert bringup.check_expectations(m, {"final_ee_error_m": 0.01}) == [
        "final_ee_error_m = nan > 0.01"
    ]


def _run_bringup(tmp_path: Path, *args: str, timeout: float = 90.0) -> tuple[dict, str]:
    log_dir = tmp_path / "run"
    proc = subprocess.run(
        [*BRINGUP, *RESPONDER, "--log-dir", str(log_dir), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=dict(os.environ),
    )
    summary = json.loads((log_dir / "summary.json").read_text())
    pids = json.loads((log_dir / "children.json").read_text())
    assert _wait_gone(pids.values(), 5.0) == [], f"orphans after exit: {pids}"
    return summary, proc.stdout + proc.stderr


@pytest.mark.dds
def test_lockstep_run_summary_and_clean_exit(tmp_path):
    summary, out = _run_bringup(tmp_path, "--scenario", "balance", "--duration", "0.5")
    assert "summary of balance" in out and "real-time factor" in out
    assert summary["sim_time_s"] == pytest.approx(0.5)
    assert summary["wall_time_s"] > 0 and summary["real_time_factor"] > 0
    x, y = summary["final_position_m"]
    assert math.isfinite(x) and math.isfinite(y)
    assert summary["clamps"] > 0  # the PD stand-in saturates; the sim reports each clamp
    assert math.isfinite(summary["sim_rtf_reported"])
    # SIGINT stopped every child cleanly
    assert summary["children_exit_codes"] == {"responder": 0, "sim": 0}, out
    # the scenario expects no fall; the PD stand-in does not balance for long, but 0.5 s is fine
    assert summary["falls"] == 0 and summary["exit_code"] == 0, out
    # every process's CPU, over the stepped periods (the first step bringup saw to the end)
    cpu, periods = summary["cpu_s"], summary["cpu_window_periods"]
    assert set(cpu) == {"sim", "responder", "monitor"}, summary
    assert all(0.0 <= c <= 2.0 * summary["cpu_window_wall_s"] for c in cpu.values()), summary
    assert sum(cpu.values()) > 0.0 and 0 < periods <= 50, summary
    assert summary["cpu_us_per_period"]["sim"] == pytest.approx(cpu["sim"] / periods * 1e6)
    assert summary["stack_cores"] == pytest.approx(sum(cpu.values()) / summary["wall_time_s"])
    assert "CPU per control period" in out


@pytest.mark.dds
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_no_orphans_when_bringup_is_interrupted_or_killed(tmp_path, sig):
    log_dir = tmp_path / "run"
    out_file = tmp_path / "bringup.out"
    with open(out_file, "w") as out_fh:
        proc = subprocess.Popen(
            [
                *BRINGUP,
                *RESPONDER,
                "--log-dir",
                str(log_dir),
                "--duration",
                "50",
            ],
            stdout=out_fh,
            stderr=subprocess.STDOUT,
            text=True,
            env=dict(os.environ),
        )
    try:
        deadline = time.monotonic() + 60
        # running (lockstep, as fast as it goes): a progress line at t >= 5 s (one per 5 s)
        while not any(
            float(t) >= 5.0 for t in re.findall(r"t = (\d+\.\d+) / 50\.00", out_file.read_text())
        ):
            assert proc.poll() is None and time.monotonic() < deadline, out_file.read_text()
            time.sleep(0.05)
        pids = json.loads((log_dir / "children.json").read_text())
        assert set(pids) == {"responder", "sim"}
        assert all(_alive(p) for p in pids.values())
        proc.send_signal(sig)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    out = out_file.read_text()
    assert _wait_gone(pids.values()) == [], f"orphans: {pids}"
    if sig == signal.SIGINT:
        assert proc.returncode == 130, out
        summary = json.loads((log_dir / "summary.json").read_text())
        assert summary["children_exit_codes"] == {"responder": 0, "sim": 0}, out
        assert "interrupted" in " ".join(summary["failed"])
        assert 5.0 <= summary["sim_time_s"] < 50.0
    else:
        assert proc.returncode == -signal.SIGKILL


def test_launch_file_is_valid_python_and_mirrors_bringup():
    import ast

    path = Path(bringup.__file__).resolve().parents[2] / "launch" / "bringup.launch.py"
    tree = ast.parse(path.read_text())
    functions = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in functions
    text = path.read_text()
    arguments = ("scenario", "mode", "high_level", "low_level", "duration", "record", "robot")
    for arg in (*arguments, "namespace"):
        assert f'"{arg}"' in text
    assert "node_parameters" in text  # the same parameters as bringup


def test_metrics_collector_counts_faults_from_diagnostics():
    c = bringup.MetricsCollector(duration_s=1.0)
    c.status(10, "wip_sim: fall detection", 0, "upright", {})
    c.status(20, "wip_sim: effort clamp", 1, "2 joint(s) clamped", {"clamp_count": "5"})
    c.status(30, "wbc: controller", 2, "qp failed", {"qp_status": "error"})
    c.status(40, "wbc: controller", 0, "ok", {"qp_status": "ok"})
    c.status(50, "wbc: controller", 2, "qp failed", {"qp_status": "error"})
    c.status(60, "wip_sim: fall detection", 2, "fallen", {})
    c.status(2_000_000_000, "wbc: controller", 2, "after the run", {"qp_status": "error"})
    c.com_state(70, 0.5, -0.25)
    c.com_state(2_000_000_000, 9.0, 9.0)  # after the duration: ignored
    m = c.m
    assert (m.falls, m.clamps, m.qp_failures, m.wbc_errors) == (1, 5, 2, 2)
    assert (m.final_x_m, m.max_abs_theta_rad, m.com_states) == (0.5, 0.25, 1)
    c.status(80, "wbc: controller", 0, "ok", {"qp_error_ticks": "7"})  # a counter wins
    assert c.m.qp_failures == 7


def test_cpu_account_per_control_period_and_in_cores():
    c = bringup.MetricsCollector(duration_s=5.0)
    before = {"sim": 1.0, "wbc": 2.0, "monitor": 0.5}
    after = {"sim": 1.3, "wbc": 2.5, "monitor": 0.6, "late": 9.0}  # not in before: left out
    c.cpu(before, after, wall_s=2.0, sim_s=2.0, control_period_s=0.01)
    m = c.m
    assert m.cpu_window_periods == 200 and m.cpu_window_wall_s == 2.0
    assert m.cpu_s == pytest.approx({"sim": 0.3, "wbc": 0.5, "monitor": 0.1})
    assert m.cpu_us_per_period == pytest.approx({"sim": 1500.0, "wbc": 2500.0, "monitor": 500.0})
    assert m.stack_cores == pytest.approx(0.45)
    assert "sim 1500 us" in bringup.format_summary(m, "", [])


def test_summary_measures_against_the_last_accepted_goal():
    """The goal error is measured against the goal of the planner's last published plan: a goal
    seen later but rejected (here 25 m away) or superseded changes nothing."""
    c = bringup.MetricsCollector(duration_s=10.0)
    plan = {"goal_x": "1.0", "goal_y": "0.3", "goal_yaw": "0.3", "plans": "1", "reason": "goal"}
    c.status(10, "wip_planner: plan", 0, "plan published", plan)
    c.goal()  # the 25 m goal on the bus
    c.status(20, "wip_planner: goal input", 2, "goal (25.000, 0.000) rejected", {})
    c.odom(30, 1.001, 0.3, 0.31, 0.0)
    assert c.m.accepted_goal == (1.0, 0.3, 0.3) and c.m.goals_seen == 1
    assert c.m.goal_error_m == pytest.approx(0.001) and c.m.goal_yaw_error_rad == pytest.approx(
        0.01
    )
    # a replan keeps the goal; a late plan (WARN) still counts; a failed plan (ERROR) does not
    c.status(40, "wip_planner: plan", 0, "replan published", {**plan, "reason": "replan"})
    c.status(50, "wip_planner: plan", 2, "NotConverged", {"plans": "2", "reason": "goal"})
    assert c.m.accepted_goal == (1.0, 0.3, 0.3) and c.m.plans == 1
    c.status(60, "wip_planner: plan", 1, "plan published", {**plan, "goal_x": "2.0", "plans": "3"})
    assert c.m.accepted_goal == (2.0, 0.3, 0.3) and c.m.goal_error_m == pytest.approx(0.999)


def test_metrics_collector_reads_counters_it_cannot_parse_as_zero():
    """Well-typed diagnostics with counters that are not finite numbers, from any publisher:
    read as 0, never a crash (bringup's monitor writes its summary whatever it receives)."""
    c = bringup.MetricsCollector(duration_s=1.0)
    for text in ("nan", "inf", "-1e400", "x", ""):
        c.status(10, "wip_sim: effort clamp", 1, "", {"clamp_count": text})
        c.status(10, "wip_sim: command watchdog", 2, "", {"fallback_trips": text})
        c.status(10, "wip_planner: plan", 0, "", {"plans": text})
        c.status(10, "wbc: controller", 7, "", {"qp_error_ticks": text})
    m = c.m
    assert (m.clamps, m.watchdog_fallback_trips, m.plans, m.qp_failures) == (0, 0, 0, 0)
    assert m.wbc_errors == 5


def test_metrics_collector_counts_the_sim_watchdogs_hold_and_fallback_trips():
    """The sim's command watchdog reports its trips cumulatively: the summary keeps the largest
    count of each, so a run with a held command (a late answer) is told from a clean one."""
    c = bringup.MetricsCollector(duration_s=1.0)
    c.status(10, "wip_sim: command watchdog", 0, "ok", {"hold_trips": "0", "fallback_trips": "0"})
    c.status(20, "wip_sim: command watchdog", 1, "hold", {"hold_trips": "2", "fallback_trips": "0"})
    c.status(30, "wip_sim: command watchdog", 2, "fb", {"hold_trips": "3", "fallback_trips": "1"})
    c.status(40, "wip_sim: command watchdog", 0, "ok", {"hold_trips": "3", "fallback_trips": "1"})
    assert (c.m.watchdog_hold_trips, c.m.watchdog_fallback_trips) == (3, 1)


def _com_state_bytes(stamp_ns: int, x: float, theta: float) -> bytes:
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from wip_msgs_py import conversions as cv
    from wip_msgs_py import names

    msg = JointState(header=cv.make_header(stamp_ns), name=list(names.COM_STATE_JOINTS))
    msg.position = [x, 0.0, theta, 0.0, 0.0]
    msg.velocity = [0.0] * 5
    return bytes(serialize_message(msg))


@pytest.mark.dds
def test_monitor_reads_com_states_from_their_bytes():
    """bringup's monitor takes /wip/com_state serialized: x and theta of each state (the largest
    |theta|), a wall-clock stamp rejected, and a non-finite state, which the decoder rejects,
    read as a message object as before (its NaN theta is the final one, the maximum stays)."""
    import rclpy
    from wip_sim_bridge.bringup.monitor_node import StackMonitor

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    sc = load_scenario("balance")
    monitor = StackMonitor(sc, bringup.MetricsCollector(sc.duration_s), context=ctx)
    try:
        monitor._on_com_state(_com_state_bytes(10_000_000, 0.5, -0.05))
        monitor._on_com_state(_com_state_bytes(20_000_000, 0.6, 0.02))
        m = monitor.collector.m
        assert (m.final_x_m, m.final_theta_rad, m.max_abs_theta_rad) == (0.6, 0.02, 0.05)
        monitor._on_com_state(_com_state_bytes(time.time_ns(), 9.0, 9.0))  # wall clock
        assert monitor.rejections.counts == {"wip/com_state: wrong_clock": 1}
        monitor._on_com_state(_com_state_bytes(30_000_000, 0.7, math.nan))
        assert m.final_x_m == 0.7 and math.isnan(m.final_theta_rad)
        assert m.max_abs_theta_rad == 0.05 and m.com_states == 3
    finally:
        monitor.destroy_node()
        rclpy.try_shutdown(context=ctx)
