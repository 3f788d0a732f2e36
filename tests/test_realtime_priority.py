"""SCHED_FIFO for the control path (``wip_msgs_py.realtime``, ``config/realtime.yaml``): every
thread of a node's process moves, threads started later inherit it, a refusal is one WARN and
changes nothing, an out-of-range priority is a configuration error; bringup's realtime mode and
the by-hand file set the same parameters."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import pytest
import yaml
from wip_msgs_py.paths import config_path
from wip_sim_bridge.bringup.children import ROLE_NODES, realtime_parameters

from wip_msgs_py import names, realtime, sync_ros
from wip_sim_bridge import bringup

CHILD_ENV = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}

POLICIES = textwrap.dedent(
    """
    import json, os, threading
    from wip_msgs_py import realtime

    def policies():
        return sorted(
            (os.sched_getscheduler(t), os.sched_getparam(t).sched_priority)
            for t in realtime.thread_ids()
        )

    stop = threading.Event()
    before = threading.Thread(target=stop.wait)
    before.start()
    {prepare}
    try:
        moved = realtime.set_fifo_priority(7)
        error = None
    except PermissionError as exc:
        moved, error = 0, str(exc)
    after = threading.Thread(target=stop.wait)
    after.start()
    print(json.dumps({{"moved": moved, "error": error, "policies": policies()}}))
    stop.set()
    """
)


def _run_child(prepare: str = "") -> dict:
    import json

    script = POLICIES.format(prepare=prepare)
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, env=CHILD_ENV
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


BLAS_CHILD = textwrap.dedent(
    """
    import json, os
    import numpy, scipy.linalg
    from threadpoolctl import threadpool_info
    from wip_msgs_py import realtime

    def counts():
        return sorted({p["num_threads"] for p in threadpool_info()})

    before = counts()
    try:
        realtime.set_fifo_priority(7)
        error = None
    except PermissionError as exc:
        error = str(exc)
    env = [os.environ.get(v) for v in realtime.BLAS_THREAD_VARIABLES]
    print(json.dumps({"error": error, "before": before, "after": counts(), "env": env}))
    """
)


def test_on_sched_fifo_blas_runs_one_thread():
    """numpy's and scipy's OpenBLAS (2 threads each by default on 2 cores) run one thread once
    the process is on SCHED_FIFO, and a library loaded later reads 1 from the environment: a
    caller spinning for its worker on SCHED_FIFO is never preempted by it."""
    import json

    env = {k: v for k, v in os.environ.items() if k not in realtime.BLAS_THREAD_VARIABLES}
    out = subprocess.run(
        [sys.executable, "-c", BLAS_CHILD], capture_output=True, text=True, timeout=60, env=env
    )
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    if got["error"] is not None:
        pytest.skip(f"this process may not use SCHED_FIFO here: {got['error']}")
    assert max(got["before"]) == os.cpu_count() > 1, got  # the default: one thread per core
    assert got["after"] == [1] and got["env"] == ["1", "1", "1"], got


@pytest.mark.parametrize("priority", [0, 1, 50, 99])
def test_priorities_0_to_99_are_accepted(priority):
    assert realtime.check_priority(priority) == priority


@pytest.mark.parametrize("priority", [-1, 100, True, 50.0, "50"])
def test_other_priorities_are_a_configuration_error(priority):
    with pytest.raises(ValueError, match="realtime_priority must be an integer in"):
        realtime.check_priority(priority)
    with pytest.raises(ValueError):
        sync_ros.apply_realtime_priority(_FakeNode(), priority)


def test_every_thread_moves_and_a_thread_started_later_inherits_it():
    """The main thread, a thread started before and one started after the call: all SCHED_FIFO
    at the priority (the middleware's threads exist before a node reads its parameters)."""
    got = _run_child()
    if got["error"] is not None:
        pytest.skip(f"this process may not use SCHED_FIFO here: {got['error']}")
    assert got["moved"] == 2  # the main thread and the one started before
    assert got["policies"] == [[os.SCHED_FIFO, 7]] * 3


def test_without_the_privilege_it_raises_and_changes_nothing():
    """As an unprivileged user (no CAP_SYS_NICE, rtprio limit 0): PermissionError, and every
    thread stays on the normal policy."""
    if os.geteuid() == 0:  # give up root's capabilities as a user would not have them
        prepare = (
            "import resource; resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0)); "
            "os.setresuid(65534, 65534, 65534)"
        )
    else:
        soft, _ = __import__("resource").getrlimit(__import__("resource").RLIMIT_RTPRIO)
        if soft >= 7:
            pytest.skip(f"this user has an rtprio limit of {soft}: no refusal to test")
        prepare = ""
    got = _run_child(prepare)
    assert got["moved"] == 0 and "Operation not permitted" in got["error"], got
    assert got["policies"] == [[os.SCHED_OTHER, 0]] * 3


class _FakeLogger:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def warning(self, text: str) -> None:
        self.lines.append(("warning", text))

    def info(self, text: str) -> None:
        self.lines.append(("info", text))


class _FakeNode:
    def __init__(self) -> None:
        self.logger = _FakeLogger()

    def get_logger(self) -> _FakeLogger:
        return self.logger


def test_a_refusal_is_one_warning_and_the_node_runs_on(monkeypatch):
    def refuse(priority: int) -> int:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(sync_ros, "set_fifo_priority", refuse)
    node = _FakeNode()
    assert sync_ros.apply_realtime_priority(node, 50) == 0  # type: ignore[arg-type]
    ((level, text),) = node.logger.lines
    assert level == "warning" and "realtime_priority 50: SCHED_FIFO refused" in text
    assert "docs/running.md" in text


def test_priority_0_leaves_the_scheduling_alone(monkeypatch):
    def fail(priority: int) -> int:
        raise AssertionError("set_fifo_priority called for priority 0")

    monkeypatch.setattr(sync_ros, "set_fifo_priority", fail)
    node = _FakeNode()
    assert sync_ros.apply_realtime_priority(node, 0) == 0  # type: ignore[arg-type]
    assert node.logger.lines == []


def test_realtime_yaml_sections_are_the_stack_nodes_and_fifo_is_the_control_path_only():
    data = yaml.safe_load(config_path("realtime.yaml").read_text())
    assert set(data) == {names.params_file_key(n) for n in ROLE_NODES.values()}
    fifo = {
        role
        for role, node in ROLE_NODES.items()
        if "realtime_priority" in data[names.params_file_key(node)]["ros__parameters"]
    }
    assert fifo == {"sim", "wbc", "tvlqr", "mpc"}  # not the planner's DDP, not the responder
    sim = data[names.params_file_key(names.SIM_NODE)]["ros__parameters"]
    assert sim == {"mode": "realtime", "realtime_priority": 50}


def test_bringup_realtime_sets_the_files_parameters_in_its_namespace(tmp_path):
    def params(*extra: str) -> dict:
        opts = bringup.parse_options(["--scenario", "drive", "--mode", "realtime", *extra])
        return bringup.node_parameters(opts, bringup.resolve(opts))

    p = params()
    for role in ("sim", "wbc", "tvlqr"):
        assert p[role]["realtime_priority"] == 50, role
    assert "realtime_priority" not in p["planner"]
    assert p["wbc"]["qos_overrides"] == realtime_parameters("wbc", "")["qos_overrides"]
    ns = params("--namespace", "/r1", "--realtime-priority", "0")
    assert ns["wbc"]["realtime_priority"] == 0 and ns["sim"]["realtime_priority"] == 0
    assert set(ns["wbc"]["qos_overrides"]) == {
        "/r1/joint_states",
        "/r1/imu/data",
        "/r1/wip/balance_command",
    }
    assert set(ns["tvlqr"]["qos_overrides"]) == {"/r1/wip/com_state"}
    lockstep = bringup.parse_options(["--scenario", "drive"])
    lp = bringup.node_parameters(lockstep, bringup.resolve(lockstep))
    assert all("realtime_priority" not in v and "qos_overrides" not in v for v in lp.values())


def test_bringup_rejects_a_priority_out_of_range(capsys):
    with pytest.raises(SystemExit):
        bringup.parse_options(["--mode", "realtime", "--realtime-priority", "100"])
    assert "realtime_priority must be an integer in [0, 99]" in capsys.readouterr().err


# --- the nodes, started as the README starts them -------------------------------------------

BY_HAND = {  # module, its own file, the README's extra argument
    "sim": ("wip_sim_bridge.sim.sim_node", "sim.yaml", ()),
    "wbc": ("wip_wbc.wbc_node", "wbc.yaml", ("-p", "use_sim_time:=true")),
    "tvlqr": ("wip_tvlqr.tvlqr_node", "tvlqr.yaml", ("-p", "use_sim_time:=true")),
    "planner": ("wip_planner.planner_node", "planner.yaml", ("-p", "use_sim_time:=true")),
}


def _by_hand(role: str, *extra: str) -> list[str]:
    module, own, readme = BY_HAND[role]
    return [
        *(sys.executable, "-m", module, "--ros-args"),
        *("--params-file", str(config_path(own))),
        *("--params-file", str(config_path("realtime.yaml"))),
        *readme,
        *extra,
    ]


def _thread_policies(pid: int) -> set[tuple[int, int]]:
    out = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out.add((os.sched_getscheduler(int(tid)), os.sched_getparam(int(tid)).sched_priority))
        except ProcessLookupError:
            continue
    return out


@pytest.mark.dds
@pytest.mark.parametrize("role", sorted(BY_HAND))
def test_a_node_started_with_realtime_yaml_runs_its_threads_as_the_file_says(role, tmp_path):
    """sim, wbc, tvlqr: every thread SCHED_FIFO 50 once the node logs it; the planner: every
    thread on the normal policy (its DDP must not take a core from the control path)."""
    if role != "planner" and _run_child()["error"] is not None:
        pytest.skip("this process may not use SCHED_FIFO here")
    log = tmp_path / "node.log"
    with log.open("w") as f:
        proc = subprocess.Popen(_by_hand(role), stdout=f, stderr=subprocess.STDOUT, env=CHILD_ENV)
    try:
        deadline = time.monotonic() + 90
        ready = "SCHED_FIFO priority 50 on this process's" if role != "planner" else "planner"
        while ready not in log.read_text() and time.monotonic() < deadline:
            assert proc.poll() is None, log.read_text()
            time.sleep(0.2)
        time.sleep(1.0)  # the node spins: every thread it will have is there
        policies = _thread_policies(proc.pid)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    text = log.read_text()
    assert "Traceback" not in text and "[FATAL]" not in text, text
    if role == "planner":
        assert policies == {(os.SCHED_OTHER, 0)}, text
    else:
        assert ready in text and policies == {(os.SCHED_FIFO, 50)}, (policies, text)
