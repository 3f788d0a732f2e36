"""What a bringup run runs: :class:`Options` and the ``bringup`` command line (importing nothing
from ROS), and the scenario with the command line's overrides (:func:`resolve`)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from wip_sim_bridge.bringup.children import NODE_MODULES, parse_namespace
from wip_sim_bridge.bringup.scenario import Scenario, load_scenario, scenario_names

DESCRIPTION = (
    "Bring the whole stack up for a scenario, show progress, stop every process, print the metrics."
)
MODES = ("lockstep", "realtime")
HIGH_LEVELS = ("tvlqr", "mpc", "none")
LOW_LEVELS = ("res_clf_qp", "weighted_qp", "responder")


@dataclass
class Options:
    """What to run (the command-line options)."""

    scenario: str = "reach"
    robot: str | None = None
    mode: str = "lockstep"
    high_level: str = "tvlqr"
    low_level: str = "res_clf_qp"
    duration_s: float | None = None
    control_period_s: float | None = None
    record_dir: Path | None = None
    log_dir: Path | None = None
    progress: str = "auto"  # auto | bar | lines | off
    timeout_s: float | None = None
    stall_timeout_s: float = 30.0
    startup_timeout_s: float = 180.0
    summary_json: Path | None = None
    sim_params: dict[str, Any] = field(default_factory=dict)
    wbc_params: dict[str, Any] = field(default_factory=dict)
    node_modules: dict[str, str] = field(default_factory=dict)
    namespace: str = ""  # "" = the root namespace
    realtime_priority: int | None = None  # None: config/realtime.yaml's


def resolve(opts: Options) -> Scenario:
    """The scenario with the command line's overrides applied."""
    sc = load_scenario(opts.scenario)
    return sc.with_overrides(
        robot=opts.robot, duration_s=opts.duration_s, control_period_s=opts.control_period_s
    )


# --- command line --------------------------------------------------------------


def _kv(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition(":=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected name:=value, got {text!r}")
    return key, yaml.safe_load(value)


def _namespace(text: str) -> str:
    try:
        return parse_namespace(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _priority(text: str) -> int:
    from wip_msgs_py.realtime import check_priority

    try:
        return check_priority(int(text))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _module(text: str) -> tuple[str, str]:
    role, sep, module = text.partition("=")
    if not sep or role not in NODE_MODULES or not module:
        raise argparse.ArgumentTypeError(f"expected ROLE=MODULE with ROLE in {list(NODE_MODULES)}")
    return role, module


def build_parser() -> argparse.ArgumentParser:
    """The ``bringup`` argument parser (importing nothing from ROS)."""
    parser = argparse.ArgumentParser(
        prog="bringup",
        description=DESCRIPTION,
        epilog=f"scenarios in config/scenarios: {', '.join(scenario_names()) or 'none found'}",
    )
    parser.add_argument("--scenario", default="reach", help="name in config/scenarios or a path")
    parser.add_argument("--robot", choices=("krang", "krang_planar"), help="override the robot")
    parser.add_argument("--mode", choices=MODES, default="lockstep", help="sim stepping mode")
    parser.add_argument("--high-level", choices=HIGH_LEVELS, default="tvlqr")
    parser.add_argument(
        "--low-level",
        choices=LOW_LEVELS,
        default="res_clf_qp",
        help="wbc controller; 'responder' is a PD stand-in that does not balance (transport tests)",
    )
    parser.add_argument("--duration", type=float, help="sim seconds (default: the scenario's)")
    parser.add_argument("--control-period", type=float, help="sim/wbc period [s] override")
    parser.add_argument("--record", type=Path, metavar="DIR", help="record every topic to DIR")
    parser.add_argument("--log-dir", type=Path, help="children's logs, parameter files, summary")
    parser.add_argument(
        "--progress", choices=("auto", "bar", "lines", "off"), default="auto", help="display"
    )
    parser.add_argument("--timeout", type=float, help="wall-clock limit [s] (default: none)")
    parser.add_argument(
        "--stall-timeout", type=float, default=30.0, help="abort if sim time stalls this long [s]"
    )
    parser.add_argument(
        "--startup-timeout",
        type=float,
        default=180.0,
        help="abort if the sim has not stepped this long after the start [s]",
    )
    parser.add_argument("--summary-json", type=Path, help="write the summary here")
    parser.add_argument(
        "--namespace",
        type=_namespace,
        default="",
        metavar="NS",
        help="run the stack (its topics, nodes and the sim's clock) under NS, e.g. /robot1",
    )
    parser.add_argument(
        "--realtime-priority",
        type=_priority,
        metavar="N",
        help="realtime: SCHED_FIFO priority of sim, wbc and high level (default: "
        "config/realtime.yaml's 50; 0 = normal scheduling)",
    )
    parser.add_argument("--sim-param", type=_kv, action="append", default=[], metavar="NAME:=VALUE")
    parser.add_argument("--wbc-param", type=_kv, action="append", default=[], metavar="NAME:=VALUE")
    parser.add_argument(
        "--node-module",
        type=_module,
        action="append",
        default=[],
        metavar="ROLE=MODULE",
        help="run another Python module for a role (sim, planner, tvlqr, mpc, wbc, responder)",
    )
    return parser


def parse_options(argv: Sequence[str]) -> Options:
    """Options from command-line arguments (without the program name)."""
    ns = build_parser().parse_args(list(argv))
    return Options(
        scenario=ns.scenario,
        robot=ns.robot,
        mode=ns.mode,
        high_level=ns.high_level,
        low_level=ns.low_level,
        duration_s=ns.duration,
        control_period_s=ns.control_period,
        record_dir=ns.record,
        log_dir=ns.log_dir,
        progress=ns.progress,
        timeout_s=ns.timeout,
        stall_timeout_s=ns.stall_timeout,
        startup_timeout_s=ns.startup_timeout,
        summary_json=ns.summary_json,
        sim_params=dict(ns.sim_param),
        wbc_params=dict(ns.wbc_param),
        node_modules=dict(ns.node_module),
        namespace=ns.namespace,
        realtime_priority=ns.realtime_priority,
    )
