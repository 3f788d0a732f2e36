"""Namespaces and names as ROS users use them: ``-r __ns:=/robot1`` moves a node's every topic,
the parameter files apply in any namespace, every node has its documented ``wip_<role>`` name,
and two robots (two bringups, two sims) share one ROS domain without cross-talk."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.node import Node
from wip_msgs_py.bag.reader import BagReader
from wip_msgs_py.paths import config_path
from wip_msgs_py.sync_ros import spin_until
from wip_sim_bridge.bringup.supervisor import ChildSpec, Supervisor

from wip_msgs_py import names

ROS_GLOBAL_TOPICS = {"/rosout", "/parameter_events", names.CLOCK}
"""Topics that stay at the root whatever the namespace (ROS's own, and the sim clock)."""
BRINGUP = [sys.executable, "-m", "wip_sim_bridge.bringup", "--progress", "lines"]
CHILD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}

NODE_FILES = [  # (config file, node name)
    ("sim.yaml", names.SIM_NODE),
    ("planner.yaml", names.PLANNER_NODE),
    ("tvlqr.yaml", names.TVLQR_NODE),
    ("mpc.yaml", names.MPC_NODE),
    ("wbc.yaml", names.WBC_NODE),
]


def _flat(d: dict, prefix: str = "") -> set[str]:
    out: set[str] = set()
    for k, v in d.items():
        out |= _flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}"}
    return out


@pytest.mark.dds
@pytest.mark.parametrize("file, node_name", NODE_FILES)
def test_config_files_apply_in_any_namespace(file, node_name):
    """``--params-file config/<file> -r __ns:=/robot1``: the node in /robot1 gets the file's
    parameters (a section keyed by the bare node name would only match at the root)."""
    data = yaml.safe_load(config_path(file).read_text())
    assert list(data) == [names.params_file_key(node_name)], file
    expected = _flat(data[names.params_file_key(node_name)]["ros__parameters"])
    for ns in ("/robot1", "/"):
        ctx = rclpy.Context()
        args = ["--ros-args", "--params-file", str(config_path(file)), "-r", f"__ns:={ns}"]
        rclpy.init(context=ctx, args=args)
        try:
            node = Node(
                node_name,
                context=ctx,
                automatically_declare_parameters_from_overrides=True,
                start_parameter_services=False,
            )
            assert node.get_fully_qualified_name() == f"{ns.rstrip('/')}/{node_name}"
            got = set(node.list_parameters([], 0).names) - {
                "use_sim_time",
                "start_type_description_service",
            }
            assert got == expected, (ns, sorted(expected - got))
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=ctx)


def _graph_of(observer: Node, name: str, ns: str) -> set[str]:
    if (name, ns) not in observer.get_node_names_and_namespaces():
        return set()
    pubs = observer.get_publisher_names_and_types_by_node(name, ns)
    subs = observer.get_subscriber_names_and_types_by_node(name, ns)
    return {t for t, _ in (*pubs, *subs)}


@pytest.mark.dds
def test_every_node_moves_with_its_namespace(tmp_path):
    """Each executable, started by hand with ``-r __ns:=<ns>``, is ``<ns>/wip_<role>`` and has
    every topic under ``<ns>`` (only /clock, /rosout, /parameter_events stay at the root)."""
    tag = f"ns{os.getpid()}"
    cases = {  # role -> (module, ROS arguments, node name, relative topics it must have)
        "sim": (
            "wip_sim_bridge.sim.sim_node",
            ("--params-file", str(config_path("sim.yaml"))),
            names.SIM_NODE,
            {names.JOINT_STATES, names.IMU, names.ODOM, names.EFFORT_COMMAND},
        ),
        "wbc": (
            "wip_wbc.wbc_node",
            ("--params-file", str(config_path("wbc.yaml"))),
            names.WBC_NODE,
            {names.JOINT_STATES, names.EFFORT_COMMAND, names.COM_STATE, names.DIAGNOSTICS},
        ),
        "planner": (
            "wip_planner.planner_node",
            ("--params-file", str(config_path("planner.yaml"))),
            names.PLANNER_NODE,
            {names.GOAL_POSE, names.PLAN, names.COM_STATE},
        ),
        "tvlqr": (
            "wip_tvlqr.tvlqr_node",
            ("--params-file", str(config_path("tvlqr.yaml"))),
            names.TVLQR_NODE,
            {names.PLAN, names.COM_STATE, names.BALANCE_COMMAND},
        ),
        "mpc": (
            "wip_tvlqr.mpc_node",
            ("--params-file", str(config_path("mpc.yaml"))),
            names.MPC_NODE,
            {names.PLAN, names.COM_STATE, names.BALANCE_COMMAND},
        ),
        "goal": (
            "wip_sim_bridge.bringup.goal_publisher_node",
            ("-p", "goal_x:=[1.0]"),
            names.GOAL_PUBLISHER_NODE,
            {names.GOAL_POSE},
        ),
        "responder": (
            "wip_sim_bridge.sim.responder_node",
            (),
            names.RESPONDER_NODE,
            {names.JOINT_STATES, names.EFFORT_COMMAND},
        ),
    }
    specs = [
        ChildSpec(role, module, ("--ros-args", *args, "-r", f"__ns:=/{tag}_{role}"), CHILD_ENV)
        for role, (module, args, _, _) in cases.items()
    ]
    specs.append(
        ChildSpec(
            "recorder",
            "wip_msgs_py.bag",
            ("record", "--all", "-o", str(tmp_path / "bag"), "--ros-args", "-r", f"__ns:=/{tag}"),
        )
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    observer = rclpy.create_node("ns_observer", context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(observer)
    try:
        with Supervisor(specs, log_dir=tmp_path / "logs") as sup:

            def all_up() -> bool:
                sup.check_alive()
                return (
                    all(
                        {names.resolve_topic(t, f"/{tag}_{role}") for t in topics}
                        <= _graph_of(observer, name, f"/{tag}_{role}")
                        for role, (_, _, name, topics) in cases.items()
                    )
                    and (names.RECORDER_NODE, f"/{tag}") in observer.get_node_names_and_namespaces()
                )

            assert spin_until(ex, all_up, 120.0), {
                role: sorted(_graph_of(observer, name, f"/{tag}_{role}"))
                for role, (_, _, name, _) in cases.items()
            }
            for role, (_, _, name, _) in cases.items():
                ns = f"/{tag}_{role}"
                outside = {t for t in _graph_of(observer, name, ns) if not t.startswith(ns + "/")}
                assert outside <= ROS_GLOBAL_TOPICS, (role, sorted(outside))
            # nothing of theirs at the root: the contract topics there have no endpoint
            for topic in names.ALL_TOPICS:
                if topic != names.CLOCK:
                    root = names.resolve_topic(topic)
                    assert observer.count_publishers(root) == 0, root
                    assert observer.count_subscribers(root) == 0, root
            codes = sup.stop()
    finally:
        ex.shutdown()
        observer.destroy_node()
        rclpy.try_shutdown(context=ctx)
    logs = {r: (tmp_path / "logs" / f"{r}.log").read_text() for r, c in codes.items() if c != 0}
    assert codes == dict.fromkeys([*cases, "recorder"], 0), (codes, logs)


def _bringup(run_dir: Path, *args: str) -> subprocess.Popen:
    run_dir.mkdir(parents=True)
    out = open(run_dir / "bringup.out", "w")  # noqa: SIM115 (closed by the process's end)
    return subprocess.Popen(
        [*BRINGUP, "--log-dir", str(run_dir), "--record", str(run_dir / "bag"), *args],
        stdout=out,
        stderr=subprocess.STDOUT,
        env=dict(os.environ),
    )


def _finish(proc: subprocess.Popen, run_dir: Path, timeout_s: float = 300.0) -> dict:
    try:
        proc.wait(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    out = (run_dir / "bringup.out").read_text()
    assert (run_dir / "summary.json").exists(), out
    summary = json.loads((run_dir / "summary.json").read_text())
    summary["_output"] = out
    return summary


def _payloads(bag: Path, topics: dict[str, str]) -> dict[str, dict[int, set[bytes]]]:
    """``{relative topic: {header stamp: {CDR payloads}}}``, ``topics``: absolute -> relative."""
    out: dict[str, dict[int, set[bytes]]] = {t: {} for t in topics.values()}
    for m, msg in BagReader(bag).decoded(list(topics)):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        out[topics[m.topic]].setdefault(stamp, set()).add(bytes(m.data))
    return out


@pytest.mark.dds
@pytest.mark.slow
def test_two_robots_share_a_domain_without_cross_talk(tmp_path):
    """Two bringups in one domain, ``--namespace /<a>`` driving to (1, 0) for 8 s and
    ``--namespace /<b>`` balancing in place for 2 s, each with its own sim and clock.  Each
    reaches its own result, each bag holds its own namespace only, and robot b's run beside
    robot a is bit-identical to the same scenario run alone at the root (``/joint_states``)."""
    tag = f"r{os.getpid()}"
    a, b = f"/{tag}_a", f"/{tag}_b"
    proc_a = _bringup(tmp_path / "a", "--scenario", "drive", "--namespace", a)
    proc_b = _bringup(tmp_path / "b", "--scenario", "balance", "--namespace", b)
    sa = _finish(proc_a, tmp_path / "a")
    sb = _finish(proc_b, tmp_path / "b")
    for s, ns in ((sa, a), (sb, b)):
        assert s["exit_code"] == 0 and s["falls"] == 0, s["_output"]
        assert s["namespace"] == ns
        assert set(s["children_exit_codes"].values()) == {0}, s["_output"]
    # each robot ran on its own clock to its own end, toward its own goal
    assert sa["sim_time_s"] == pytest.approx(8.0) and sb["sim_time_s"] == pytest.approx(2.0)
    assert sa["goals_seen"] == 1 and sb["goals_seen"] == 0
    assert sa["goal_error_m"] < 0.2 and sa["final_position_m"][0] > 0.8
    assert max(abs(v) for v in sb["final_position_m"]) < 1e-3
    print(
        f"robot a ({a}): final {sa['final_position_m']}, goal error {sa['goal_error_m']:.4f} m, "
        f"yaw {sa['final_yaw_rad']:.4f}, "
        f"max |theta| {sa['max_abs_theta_rad']:.4f}, max |pitch| {sa['max_abs_pitch_rad']:.4f}; "
        f"robot b ({b}): final {sb['final_position_m']}, max |theta| "
        f"{sb['max_abs_theta_rad']:.4f}, max |pitch| {sb['max_abs_pitch_rad']:.4f}"
    )
    for run, ns in (("a", a), ("b", b)):
        topics = list(BagReader(tmp_path / run / "bag").info().counts())
        assert topics and all(t.startswith(ns + "/") for t in topics), (run, topics)
        assert ns + names.CLOCK in topics  # the sim's clock under its namespace
    # robot b alone, at the root: the topics have their root names, and the run is the same
    solo = _finish(_bringup(tmp_path / "solo", "--scenario", "balance"), tmp_path / "solo")
    assert solo["exit_code"] == 0, solo["_output"]
    compared = (names.JOINT_STATES, names.EFFORT_COMMAND, names.BALANCE_COMMAND)
    beside = _payloads(tmp_path / "b" / "bag", {names.resolve_topic(t, b): t for t in compared})
    alone = _payloads(tmp_path / "solo" / "bag", {names.resolve_topic(t): t for t in compared})
    end_ns = 2_000_000_000
    for t in compared:
        got = {k: v for k, v in beside[t].items() if k <= end_ns}
        ref = {k: v for k, v in alone[t].items() if k <= end_ns}
        assert got and got == ref, f"{t}: {len(got)} vs {len(ref)} stamps, or payloads differ"
        assert all(len(v) == 1 for v in got.values()), t
    assert len(beside[names.JOINT_STATES]) == 201  # 0 .. 2 s, nothing from robot a's sim


def test_bringup_namespace_option_reaches_every_child(tmp_path):
    """The children's ROS arguments and the recorder's filter (no DDS)."""
    from wip_sim_bridge import bringup

    opts = bringup.parse_options(
        ["--scenario", "balance", "--namespace", "robot7", "--record", "x"]
    )
    assert opts.namespace == "/robot7"
    first, sim = bringup.child_specs(opts, bringup.resolve(opts), tmp_path)
    for spec in (*first, sim):
        args = " ".join(spec.args)
        assert "-r __ns:=/robot7 -r /clock:=/robot7/clock" in args, spec
    recorder = next(s for s in first if s.name == "recorder")
    assert recorder.args[:6] == ("record", "--all", "-o", "x", "-x", "^(?!/robot7/)")
    realtime = bringup.parse_options(["--namespace", "robot7", "--mode", "realtime"])
    params = bringup.node_parameters(realtime, bringup.resolve(realtime))
    assert set(params["wbc"]["qos_overrides"]) == {
        "/robot7/joint_states",
        "/robot7/imu/data",
        "/robot7/wip/balance_command",
    }
    plain = bringup.parse_options(["--scenario", "balance"])
    first, sim = bringup.child_specs(plain, bringup.resolve(plain), tmp_path)
    assert all("__ns" not in " ".join(s.args) for s in (*first, sim))
    with pytest.raises(SystemExit):
        bringup.parse_options(["--namespace", "/1robot"])


class _Recorded:
    """Stand-in for a launch action: keeps its keyword arguments."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration:
    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: dict[str, str]) -> str:
        return context[self.name]


def _load_launch_file(monkeypatch) -> object:
    """``bringup.launch.py`` imported against stand-ins of ``launch`` and ``launch_ros`` (not
    installable here), which record what the file asks them for."""
    import importlib.util
    import types

    from wip_sim_bridge import bringup

    modules = {
        "launch": {"LaunchDescription": _Recorded},
        "launch.actions": {
            "DeclareLaunchArgument": _Recorded,
            "ExecuteProcess": _Recorded,
            "OpaqueFunction": _Recorded,
        },
        "launch.substitutions": {"LaunchConfiguration": _LaunchConfiguration},
        "launch_ros": {},
        "launch_ros.actions": {"Node": _Recorded},
    }
    for name, attrs in modules.items():
        monkeypatch.setitem(sys.modules, name, types.SimpleNamespace(**attrs))
    path = Path(bringup.__file__).resolve().parents[2] / "launch" / "bringup.launch.py"
    spec = importlib.util.spec_from_file_location("bringup_launch", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("namespace", ["", "/robot1"])
def test_launch_file_puts_every_node_and_the_clock_in_the_namespace(monkeypatch, namespace):
    launch = _load_launch_file(monkeypatch)
    description = launch.generate_launch_description()
    declared = {a.args[0]: a.kwargs["default_value"] for a in description.args[0][:-1]}
    (opaque,) = description.args[0][-1:]
    context = {**declared, "scenario": "drive", "record": "/tmp/bag", "namespace": namespace}
    actions = opaque.kwargs["function"](context)
    nodes = [a for a in actions if "executable" in a.kwargs]
    assert {n.kwargs["executable"] for n in nodes} == {
        "sim_node",
        "planner_node",
        "tvlqr_node",
        "wbc_node",
        "goal_publisher_node",
    }
    for n in nodes:
        assert n.kwargs["namespace"] == (namespace or None), n.kwargs
        expected = [(names.CLOCK, f"{namespace}{names.CLOCK}")] if namespace else []
        assert n.kwargs["remappings"] == expected, n.kwargs
    (record,) = [a for a in actions if "cmd" in a.kwargs]
    cmd = record.kwargs["cmd"]
    assert cmd[:7] == ["ros2", "run", "wip_msgs_py", "bag", "record", "--all", "-o"]
    assert (f"__ns:={namespace}" in cmd) == bool(namespace)
