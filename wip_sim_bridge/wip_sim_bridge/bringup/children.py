"""The children of a bringup run and their parameters (ROS-free): which module each role runs,
the parameters bringup sets on top of the role's ``config/`` file (written to
``<log dir>/params/``), and the ROS arguments that put a child in the run's namespace.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from wip_msgs_py import names
from wip_sim_bridge.bringup.supervisor import ChildSpec

if TYPE_CHECKING:
    from wip_sim_bridge.bringup.options import Options
    from wip_sim_bridge.bringup.scenario import Scenario

# (module, params file in config/) per role
NODE_MODULES = {
    "sim": ("wip_sim_bridge.sim.sim_node", "sim.yaml"),
    "planner": ("wip_planner.planner_node", "planner.yaml"),
    "tvlqr": ("wip_tvlqr.tvlqr_node", "tvlqr.yaml"),
    "mpc": ("wip_tvlqr.mpc_node", "mpc.yaml"),
    "wbc": ("wip_wbc.wbc_node", "wbc.yaml"),
    "responder": ("wip_sim_bridge.sim.responder_node", None),
}
# Single-threaded BLAS in every child: reproducible sums and no oversubscription.
CHILD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "PYTHONUNBUFFERED": "1",
}


_NAMESPACE = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")


def parse_namespace(text: str) -> str:
    """A ROS namespace as bringup uses it: absolute (``robot1`` -> ``/robot1``), no trailing
    slash, ``""`` for the root (``""`` or ``/``); ValueError for an invalid one."""
    ns = "/" + text.strip("/") if text.strip("/") else ""
    if ns and not _NAMESPACE.fullmatch(ns):
        raise ValueError(f"invalid ROS namespace {text!r} (tokens: letters, digits, _)")
    return ns


def namespace_ros_args(namespace: str) -> list[str]:
    """ROS arguments that put a node of the stack in ``namespace`` (none for the root): the
    namespace, and the sim's ``/clock`` under it (see the module docstring)."""
    if not namespace:
        return []
    return ["-r", f"__ns:={namespace}", "-r", f"{names.CLOCK}:={namespace}{names.CLOCK}"]


def recorder_args(output: Path | str, namespace: str = "") -> list[str]:
    """``bag record`` arguments recording every topic of the stack in ``namespace`` to
    ``output``: all topics at the root, the namespace's topics only otherwise."""
    args = ["record", "--all", "-o", str(output)]
    if namespace:
        args += [
            "-x",
            f"^(?!{re.escape(namespace)}/)",
            "--ros-args",
            *namespace_ros_args(namespace),
        ]
    return args


def _write_params(path: Path, params: dict[str, Any]) -> Path:
    """A ROS 2 parameter file applying ``params`` to any node name (``/**``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}, sort_keys=True))
    return path


def _ros_args(base_yaml: str | None, override: Path, extra: Sequence[str] = ()) -> list[str]:
    from wip_msgs_py.paths import config_path

    args = ["--ros-args"]
    if base_yaml is not None:
        args += ["--params-file", str(config_path(base_yaml))]
    args += ["--params-file", str(override), *extra]
    return args


LOCKSTEP_WAIT_S = 30.0
"""lockstep: wall seconds the wbc waits at a boundary for the balance command of that stamp."""
LOCKSTEP_PLAN_WAIT_S = 20.0
"""lockstep: wall seconds the high level holds the state at an announced plan's start for the
plan, and the planner waits for that state (less than ``LOCKSTEP_WAIT_S``)."""
LOCKSTEP_PLAN_LEAD_S = 0.3
"""lockstep: sim time from a goal to its plan's start (the loop waits there for the plan, so
the lead only has to cover the goal's way to the planner and its announcement)."""


ROLE_NODES = {
    "sim": names.SIM_NODE,
    "planner": names.PLANNER_NODE,
    "tvlqr": names.TVLQR_NODE,
    "mpc": names.MPC_NODE,
    "wbc": names.WBC_NODE,
    "responder": names.RESPONDER_NODE,
}
"""The node name of each role (its section key in ``config/*.yaml``)."""
REALTIME_FILE = "realtime.yaml"
"""realtime: the parameters every role gets on top of its own file, by hand and in bringup
(``config/realtime.yaml``: best-effort stream subscriptions, ``SCHED_FIFO`` on the control
path; the file's comments say why)."""


def realtime_parameters(role: str, namespace: str, priority: int | None = None) -> dict[str, Any]:
    """``role``'s section of ``config/realtime.yaml`` for a stack in ``namespace``: its
    ``qos_overrides`` topic keys (written for the root namespace) resolved there, and its
    ``realtime_priority`` replaced by ``priority`` unless that is None."""
    from wip_msgs_py.paths import config_path

    data = yaml.safe_load(config_path(REALTIME_FILE).read_text())
    section = data.get(names.params_file_key(ROLE_NODES[role]))
    out = dict(section["ros__parameters"]) if section else {}
    if "qos_overrides" in out:
        out["qos_overrides"] = {
            names.resolve_topic(topic.lstrip("/"), namespace or "/"): qos
            for topic, qos in out["qos_overrides"].items()
        }
    if priority is not None and "realtime_priority" in out:
        out["realtime_priority"] = priority
    return out


def high_level_period_s(high_level: str) -> float:
    """``control_period_s`` of the high level's config file (0 for none)."""
    if high_level == "none":
        return 0.0
    from wip_msgs_py.paths import config_path

    base = NODE_MODULES[high_level][1]
    if base is None:
        raise ValueError(f"{high_level!r} is not a high level")
    data = yaml.safe_load(config_path(base).read_text())
    (section,) = data.values()
    return float(section["ros__parameters"]["control_period_s"])


def node_parameters(opts: Options, sc: Scenario) -> dict[str, dict[str, Any]]:
    """Per role, the parameters bringup sets on top of the role's ``config/`` file."""
    from wip_sim_bridge.bringup.scenario import start_parameters  # MuJoCo, Pinocchio: late

    # the sim publishes its first state once bringup's monitor (and the recorder) subscribe
    observers = [names.MONITOR_STATE_NODE] + (
        [names.RECORDER_NODE] if opts.record_dir is not None else []
    )
    sim = {
        **sc.sim_parameters(),
        "mode": opts.mode,
        "wait_for_nodes": observers,
        "end_time": float(sc.duration_s),
        **opts.sim_params,
    }
    planar = sc.planar
    out: dict[str, dict[str, Any]] = {"sim": sim}
    # as in the experiments: the wbc models the tray and cup, the high level plans with the
    # simplified model lumped from the full one at the start (wip.* win over model_file)
    payload, wip = start_parameters(sc)
    if opts.high_level != "none":
        out["planner"] = {"use_sim_time": True, "planar": planar, "wip": wip}
        out[opts.high_level] = {"use_sim_time": True, "planar": planar, "wip": wip}
        if opts.mode == "lockstep":
            # a goal's plan starts from the measured state at its start, where the loop waits
            # for it: exact hand-over, the same run every time for the scenario's goals
            out["planner"].update(
                start_wait_s=LOCKSTEP_PLAN_WAIT_S,
                plan_lead_s=LOCKSTEP_PLAN_LEAD_S,
                planning_nice=0,  # nothing runs while the loop waits for the plan
            )
            out[opts.high_level]["plan_wait_s"] = LOCKSTEP_PLAN_WAIT_S
    if opts.low_level == "responder":
        out["responder"] = {"use_sim_time": True}
    else:
        out["wbc"] = {
            "use_sim_time": True,
            "robot": sc.robot,
            "controller": opts.low_level,
            "control_period_s": float(sc.control_period_s),
            # at each high-level period boundary, wait for the balance command with that stamp
            # (lockstep: as long as it takes, so runs are reproducible)
            "balance_period_s": high_level_period_s(opts.high_level),
            "balance_wait_s": LOCKSTEP_WAIT_S if opts.mode == "lockstep" else 0.0,
            **payload,
            **opts.wbc_params,
        }
    if opts.mode == "realtime":  # bringup's own settings win over the file's
        for role, params in out.items():
            rt = realtime_parameters(role, opts.namespace, opts.realtime_priority)
            out[role] = {**rt, **params}
    return out


def child_specs(opts: Options, sc: Scenario, run_dir: Path) -> tuple[list[ChildSpec], ChildSpec]:
    """``(controllers and recorder, sim)``: the two start-up stages' children."""
    params = node_parameters(opts, sc)
    first: list[ChildSpec] = []
    sim_spec = None
    for role, p in params.items():
        module, base = NODE_MODULES[role]
        module = opts.node_modules.get(role, module)
        override = _write_params(run_dir / "params" / f"{role}.yaml", p)
        ros_args = _ros_args(base, override, namespace_ros_args(opts.namespace))
        spec = ChildSpec(role, module, tuple(ros_args), CHILD_ENV)
        if role == "sim":
            sim_spec = spec
        else:
            first.append(spec)
    if opts.record_dir is not None:
        first.append(
            ChildSpec(
                "recorder",
                "wip_msgs_py.bag",
                # not --use-sim-time: the recorder's graph-polling timer would then wait for
                # /clock, whose publisher it would never discover (log time = receive time;
                # publish time = the header stamp = sim time either way)
                tuple(recorder_args(opts.record_dir, opts.namespace)),
                CHILD_ENV,
            )
        )
    assert sim_spec is not None
    return first, sim_spec
