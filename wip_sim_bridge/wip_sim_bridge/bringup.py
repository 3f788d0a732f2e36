"""Bring the whole stack up for a scenario, show progress, stop every process, print the metrics.

``bringup --scenario reach`` starts ``sim_node``, ``planner_node``, ``tvlqr_node`` (or
``mpc_node``), ``wbc_node`` (and with ``--record DIR`` the bag recorder) as child processes of
this one, each with its YAML parameter file from ``config/`` plus the scenario's overrides
(written to ``<log dir>/params/``).  Children die with bringup whatever happens (SIGINT
cascade, then SIGTERM / SIGKILL; PDEATHSIG if bringup itself is killed): see
:mod:`wip_sim_bridge.supervisor`.

Start-up is staged so that a lockstep run of a scenario is reproducible: first every controller
(and the recorder), then -- once they are discovered -- the scenario's t = 0 events (the goal,
planned before the first state exists, and the hand targets), and only then the simulator.
Events later than t = 0 are published when ``/clock`` reaches them.  The run ends when the sim
clock reaches the scenario duration (or on SIGINT, a child exiting, a stall); then the children
are stopped and a summary of the run's metrics is printed (and written as JSON).

The summary (``summary.json``) is written whatever ends the run, a failure of bringup itself
included (its error is in ``failed``).

Metrics (from ``/wip/com_state``, ``/odom`` and ``/diagnostics``, stamps up to the duration):
final x (heading distance), final odom position, max |theta|, end-effector errors (frame 0,
measured from the sensor messages), falls, effort clamps, QP failures, watchdog trips, sim time
/ wall time.  Base pitch and end-effector errors are sampled every 0.1 s of sim time; theta at
every control period.  The CPU time of every process of the stack (each child, and bringup
itself as ``monitor``; ``/proc/<pid>/stat``) from the first step bringup sees to the end of the
run: per control period stepped (``cpu_us_per_period``) and in all per wall second
(``stack_cores``).

``--namespace /robot1`` puts the whole stack under ``/robot1``: every child and the monitor get
``-r __ns:=/robot1`` and the sim's clock with it (``-r /clock:=/robot1/clock``: this sim is the
robot's own, and a second robot's sim in the same domain must not drive its clock), and the
recorder records that namespace's topics only.  Two bringups with different namespaces run side
by side in one ROS domain.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import sys
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from wip_msgs_py import names
from wip_sim_bridge.scenario import Scenario, ScenarioError, load_scenario, scenario_names
from wip_sim_bridge.supervisor import ChildFailedError, ChildSpec, Supervisor

FRAME0_ID = "frame0"
"""Frame id of hand targets given in the controller's frame 0 (wbc_node ``frame0_id``)."""
MODES = ("lockstep", "realtime")
HIGH_LEVELS = ("tvlqr", "mpc", "none")
LOW_LEVELS = ("res_clf_qp", "weighted_qp", "responder")

# (module, params file in config/) per role
NODE_MODULES = {
    "sim": ("wip_sim_bridge.sim_node", "sim.yaml"),
    "planner": ("wip_planner.planner_node", "planner.yaml"),
    "tvlqr": ("wip_tvlqr.tvlqr_node", "tvlqr.yaml"),
    "mpc": ("wip_tvlqr.mpc_node", "mpc.yaml"),
    "wbc": ("wip_wbc.wbc_node", "wbc.yaml"),
    "responder": ("wip_sim_bridge.responder_node", None),
}
# Single-threaded BLAS in every child: reproducible sums and no oversubscription.
CHILD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "PYTHONUNBUFFERED": "1",
}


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


# --- children and their parameters (ROS-free) ----------------------------------------------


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
    from wip_sim_bridge.runner import start_parameters  # MuJoCo and Pinocchio: not for --help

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


def resolve(opts: Options) -> Scenario:
    """The scenario with the command line's overrides applied."""
    sc = load_scenario(opts.scenario)
    return sc.with_overrides(
        robot=opts.robot, duration_s=opts.duration_s, control_period_s=opts.control_period_s
    )


# --- metrics (ROS-free) --------------------------------------------------------------------


@dataclass
class Metrics:
    """Figures of one run, filled from the stack's messages (stamps up to the duration)."""

    duration_s: float
    sim_time_s: float = 0.0
    wall_time_s: float = math.nan
    final_x_m: float = math.nan
    final_theta_rad: float = math.nan
    final_position_m: tuple[float, float] = (math.nan, math.nan)
    final_yaw_rad: float = math.nan
    max_abs_theta_rad: float = 0.0
    max_abs_pitch_rad: float = 0.0
    ee_error_m: float = math.nan
    max_ee_error_m: float = math.nan
    falls: int = 0
    clamps: int = 0
    qp_failures: int = 0
    wbc_errors: int = 0
    watchdog_fallback_trips: int = 0
    plans: int = 0
    com_states: int = 0
    sim_rtf_reported: float = math.nan
    real_time_factor: float = math.nan
    goal_error_m: float = math.nan
    goal_yaw_error_rad: float = math.nan
    goals_seen: int = 0
    accepted_goal: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    first_tracking_mode: str = ""
    rejected_inputs: dict[str, int] = field(default_factory=dict)
    """Messages bringup's monitor could not use, per cause (wrong clock, wrong joints, ...)."""
    cpu_window_wall_s: float = math.nan
    """Wall time of the CPU account: from the first step bringup saw to the end of the run."""
    cpu_window_periods: int = 0
    """Control periods the sim stepped in that window."""
    cpu_s: dict[str, float] = field(default_factory=dict)
    """CPU time [s] (user + system, all threads) of each process of the stack in the window:
    the children by role, ``monitor`` for bringup itself (its monitor node and metrics)."""
    cpu_us_per_period: dict[str, float] = field(default_factory=dict)
    """``cpu_s`` per control period stepped in the window [us]."""
    stack_cores: float = math.nan
    """CPU of the whole stack (every ``cpu_s``) per wall second of the window [cores]."""

    def as_dict(self) -> dict[str, Any]:
        """Flat JSON-friendly dict (tuples as lists)."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["final_position_m"] = list(self.final_position_m)
        d["accepted_goal"] = list(self.accepted_goal)
        return d


_FAIL_KEY = re.compile(r"^qp_(fail|error_ticks)", re.IGNORECASE)


def _num(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


def _count(text: str) -> int:
    """A counter reported as text; 0 when it is not a finite number."""
    n = _num(text)
    return int(n) if math.isfinite(n) else 0


class MetricsCollector:
    """Feeds :class:`Metrics` from converted message contents (see :class:`StackMonitor`)."""

    def __init__(self, duration_s: float) -> None:
        """Collect up to sim time ``duration_s``."""
        self.m = Metrics(duration_s)
        self._limit_ns = round(duration_s * 1e9)
        self._goal: tuple[float, float, float] | None = None
        self._qp_counter = 0
        self._qp_error_reports = 0

    def goal(self) -> None:
        """A ``/goal_pose`` seen on the bus (from bringup or any other node; accepted or not)."""
        self.m.goals_seen += 1

    def accepted_goal(self, x: float, y: float, yaw: float) -> None:
        """The goal of a plan the planner published: the newest one is the goal the final pose
        is compared with (a goal the planner rejected or superseded never is)."""
        self._goal = (x, y, yaw)
        self.m.accepted_goal = (x, y, yaw)
        if math.isfinite(self.m.final_position_m[0]):
            self._goal_error()

    def _goal_error(self) -> None:
        if self._goal is None:
            return
        gx, gy, gyaw = self._goal
        x, y = self.m.final_position_m
        self.m.goal_error_m = math.hypot(x - gx, y - gy)
        self.m.goal_yaw_error_rad = abs(math.remainder(self.m.final_yaw_rad - gyaw, math.tau))

    def cpu(
        self,
        before: dict[str, float],
        after: dict[str, float],
        wall_s: float,
        sim_s: float,
        control_period_s: float,
    ) -> None:
        """The CPU account of a window of ``wall_s`` wall and ``sim_s`` sim seconds: each
        process's CPU times [s] at its start (``before``) and its end (``after``)."""
        periods = round(sim_s / control_period_s)
        m = self.m
        m.cpu_window_wall_s, m.cpu_window_periods = wall_s, periods
        m.cpu_s = {n: after[n] - before[n] for n in after if n in before}
        m.cpu_us_per_period = {
            n: (c / periods * 1e6 if periods > 0 else math.nan) for n, c in m.cpu_s.items()
        }
        m.stack_cores = sum(m.cpu_s.values()) / wall_s if wall_s > 0 else math.nan

    def within(self, stamp_ns: int) -> bool:
        """True for a stamp inside the run."""
        return stamp_ns <= self._limit_ns

    def com_state(self, stamp_ns: int, x: float, theta: float) -> None:
        """One ``/wip/com_state`` (x, theta)."""
        if not self.within(stamp_ns):
            return
        self.m.com_states += 1
        self.m.final_x_m, self.m.final_theta_rad = x, theta
        self.m.max_abs_theta_rad = max(self.m.max_abs_theta_rad, abs(theta))

    def odom(self, stamp_ns: int, x: float, y: float, yaw: float, pitch: float) -> None:
        """One ``/odom`` sample (position, heading, base pitch)."""
        if not self.within(stamp_ns):
            return
        self.m.sim_time_s = max(self.m.sim_time_s, stamp_ns * 1e-9)
        self.m.final_position_m = (x, y)
        self.m.final_yaw_rad = yaw
        self.m.max_abs_pitch_rad = max(self.m.max_abs_pitch_rad, abs(pitch))
        self._goal_error()

    def hand_errors(self, stamp_ns: int, errors: dict[str, float]) -> None:
        """End-effector position errors measured at ``stamp_ns`` (see :class:`HandErrorMeter`)."""
        if not self.within(stamp_ns) or not errors:
            return
        self.m.ee_error_m = max(errors.values())
        prev = self.m.max_ee_error_m
        self.m.max_ee_error_m = (
            self.m.ee_error_m if math.isnan(prev) else max(prev, self.m.ee_error_m)
        )

    def status(self, stamp_ns: int, name: str, level: int, message: str, values: dict) -> None:
        """One DiagnosticStatus of ``/diagnostics``."""
        if not self.within(stamp_ns):
            return
        if name.startswith("wip_sim: fall"):
            if level >= 2:
                self.m.falls = 1
        elif name.startswith("wip_sim: effort clamp"):
            self.m.clamps = max(self.m.clamps, _count(values.get("clamp_count", "0")))
        elif name.startswith("wip_sim: stepping"):
            rtf = _num(values.get("real_time_factor_total", "nan"))
            if math.isfinite(rtf):
                self.m.sim_rtf_reported = rtf
        elif name.startswith("wip_sim: command watchdog"):
            self.m.watchdog_fallback_trips = max(
                self.m.watchdog_fallback_trips, _count(values.get("fallback_trips", "0"))
            )
        elif name.startswith("wip_planner: plan") and level <= 1 and "goal_x" in values:
            # a published plan (WARN: taken over late)
            self.m.plans = max(self.m.plans, _count(values.get("plans", "0")))
            if values.get("reason") == "goal":
                goal = (_num(values["goal_x"]), _num(values["goal_y"]), _num(values["goal_yaw"]))
                self.accepted_goal(*goal)
        elif name.startswith(("wip_tvlqr: tracking", "wip_mpc: tracking")):
            if not self.m.first_tracking_mode:
                self.m.first_tracking_mode = message
        elif name.startswith(("wbc", "wip_wbc")):
            # the wbc reports every diagnostics period (0.1 s): ERROR reports, and the reports
            # whose QP status is "error"; a cumulative counter (a key like "qp_error_ticks" or
            # "qp_failures") is used instead when the node publishes one
            if level >= 2:
                self.m.wbc_errors += 1
            numbers = [_num(v) for k, v in values.items() if _FAIL_KEY.search(k)]
            counters = [int(n) for n in numbers if math.isfinite(n)]
            if counters:
                self._qp_counter = max(self._qp_counter, *counters)
            elif values.get("qp_status") == "error":
                self._qp_error_reports += 1
            self.m.qp_failures = max(self._qp_counter, self._qp_error_reports)


class HandErrorMeter:
    """End-effector position errors |p - p_target| in frame 0 from the sensor messages.

    Targets: every hand's initial pose (what the wbc latches), moved by the scenario's hand
    events once their time has come.  The pose comes from the joint encoders and the IMU
    (:class:`wip_wbc.estimator.StateEstimator`, whose frame-0 kinematics need no history) and
    the full-body model.  ROS-free; builds the model and the simulator's initial state once.
    """

    def __init__(self, sc: Scenario) -> None:
        """Prepare the model and the initial hand poses of scenario ``sc``."""
        from wip_wbc.estimator import StateEstimator
        from wip_wbc.model import FullBodyModel

        from wip_sim_bridge.scenario import end_effector_of, initial_hand_poses

        self.sc = sc
        self.model = FullBodyModel.load(sc.robot)
        self._data = self.model.create_data()
        self._est = StateEstimator.for_model(self.model)
        self.targets = initial_hand_poses(sc)
        self._events = [
            (round(ev.time_s * 1e9), end_effector_of(sc.robot, ev.hand), ev)
            for ev in sc.hand_targets
        ]
        self._initial = {k: v.copy() for k, v in self.targets.items()}

    @property
    def initial_poses(self) -> dict[str, Any]:
        """4x4 frame-0 pose of every end effector at the initial state."""
        return self._initial

    def measure(
        self,
        stamp_ns: int,
        joint_names: Sequence[str],
        positions: Sequence[float],
        velocities: Sequence[float],
        imu_wxyz: Sequence[float],
        imu_angular_velocity: Sequence[float],
    ) -> dict[str, float]:
        """Errors [m] per end effector at the state stamped ``stamp_ns``."""
        from wip_sim_bridge.scenario import hand_target_pose

        while self._events and self._events[0][0] <= stamp_ns:
            _, ee, ev = self._events.pop(0)
            self.targets[ee] = hand_target_pose(self.sc, ev, self._initial)
        state = self._est.update(
            stamp_ns * 1e-9,
            list(joint_names),
            list(positions),
            list(velocities),
            list(imu_wxyz),
            list(imu_angular_velocity),
        ).state
        terms = self.model.compute(self._data, state)
        return {
            ee: float(math.dist(terms.frames[ee].pose_in_frame0[:3, 3], self.targets[ee][:3, 3]))
            for ee in self.model.end_effectors
        }


def check_expectations(m: Metrics, expect: dict[str, float]) -> list[str]:
    """Failed expectations of a scenario (``expect:`` block), as readable lines."""
    bounds = {
        "falls": m.falls,
        "max_abs_theta_rad": m.max_abs_theta_rad,
        "final_ee_error_m": m.ee_error_m,
        "final_position_error_m": m.goal_error_m,
        "final_yaw_error_rad": m.goal_yaw_error_rad,
        "qp_failures": m.qp_failures,
    }
    failed = []
    for key, limit in expect.items():
        value = bounds.get(key)
        if value is None:
            failed.append(f"{key}: unknown expectation")
        elif not (value <= limit):  # NaN fails
            failed.append(f"{key} = {value:.6g} > {limit:.6g}")
    return failed


def format_summary(m: Metrics, header: str, failed: Sequence[str]) -> str:
    """Human-readable summary table."""
    rows = [
        ("sim time / wall time", f"{m.sim_time_s:.3f} s / {m.wall_time_s:.3f} s"),
        ("real-time factor", f"{m.real_time_factor:.3f} (sim reports {m.sim_rtf_reported:.3f})"),
        ("final x (heading distance)", f"{m.final_x_m:.4f} m"),
        (
            "final odom position, yaw",
            f"({m.final_position_m[0]:.4f}, {m.final_position_m[1]:.4f}) m, "
            f"{m.final_yaw_rad:.4f} rad",
        ),
        ("max |theta| (COM angle)", f"{m.max_abs_theta_rad:.4f} rad"),
        ("max |base pitch|", f"{m.max_abs_pitch_rad:.4f} rad"),
        ("EE error final / max", f"{m.ee_error_m:.4g} m / {m.max_ee_error_m:.4g} m"),
        (
            "goal error position / yaw",
            f"{m.goal_error_m:.4g} m / {m.goal_yaw_error_rad:.4g} rad from the last accepted "
            f"goal ({m.accepted_goal[0]:.4g}, {m.accepted_goal[1]:.4g}, "
            f"yaw {m.accepted_goal[2]:.4g}); {m.goals_seen} goal(s) seen",
        ),
        ("falls", str(m.falls)),
        ("effort clamps", str(m.clamps)),
        ("QP failures / wbc ERRORs", f"{m.qp_failures} / {m.wbc_errors}"),
        ("watchdog fallback trips", str(m.watchdog_fallback_trips)),
        (
            "CPU per control period",
            ", ".join(f"{n} {us:.0f} us" for n, us in sorted(m.cpu_us_per_period.items()))
            + f" ({m.stack_cores:.2f} cores in all, {m.cpu_window_periods} periods)"
            if m.cpu_us_per_period
            else "not measured",
        ),
        ("plans", str(m.plans)),
        (
            "inputs left out (monitor)",
            ", ".join(f"{c} {n}" for c, n in sorted(m.rejected_inputs.items())) or "none",
        ),
    ]
    width = max(len(k) for k, _ in rows)
    lines = [header, *(f"  {k:<{width}}  {v}" for k, v in rows)]
    lines.append("  result: " + ("FAILED: " + "; ".join(failed) if failed else "ok"))
    return "\n".join(lines)


# --- the run (ROS) -----------------------------------------------------------------------------


class _Progress:
    """tqdm bar on a terminal, plain lines otherwise, or nothing."""

    def __init__(self, kind: str, total_s: float, label: str) -> None:
        if kind == "auto":
            kind = "bar" if sys.stderr.isatty() else "lines"
        self.kind, self.total, self.label = kind, total_s, label
        self._bar = None
        self._shown = 0.0
        self._next_line = 0.0
        if kind == "bar":
            from tqdm import tqdm

            self._bar = tqdm(
                total=round(total_s, 3),
                unit="sim s",
                desc=label,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} sim s "
                "[{elapsed}<{remaining}{postfix}]",
                mininterval=0.25,
            )

    def update(self, t_s: float, postfix: str) -> None:
        t_s = min(t_s, self.total)
        if self._bar is not None:
            if t_s > self._shown:
                self._bar.update(t_s - self._shown)
                self._shown = t_s
                self._bar.set_postfix_str(postfix, refresh=False)
        elif self.kind == "lines" and t_s >= self._next_line:
            print(f"[bringup] {self.label}: t = {t_s:.2f} / {self.total:.2f} s {postfix}")
            self._next_line = t_s + max(self.total / 10.0, 1e-9)
            sys.stdout.flush()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def run(opts: Options) -> tuple[int, Metrics]:
    """Run the stack once; return (exit code, metrics).  Exit codes: 0 ok, 1 an expectation or
    the run failed, 130 interrupted."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    sc = resolve(opts)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run_dir = opts.log_dir or Path("runs") / "bringup" / f"{sc.name}-{stamp}-{os.getpid()}"
    run_dir.mkdir(parents=True, exist_ok=True)
    first, sim_spec = child_specs(opts, sc, run_dir)
    stop = {"signal": 0}

    def on_signal(signum: int, frame: object) -> None:
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    ctx = rclpy.Context()
    ros_args = namespace_ros_args(opts.namespace)
    rclpy.init(
        args=["bringup", "--ros-args", *ros_args] if ros_args else None,
        context=ctx,
        signal_handler_options=SignalHandlerOptions.NO,
    )
    from wip_sim_bridge.monitor_node import StackMonitor  # rclpy side

    monitor = StackMonitor(sc, MetricsCollector(sc.duration_s), context=ctx)
    label = f"{sc.name} [{opts.mode}, {opts.high_level}, {opts.low_level}]"
    if opts.namespace:
        label += f" in {opts.namespace}"
    print(f"[bringup] {label}: {sc.robot}, {sc.duration_s} s, logs in {run_dir}", flush=True)
    code = 0
    error = ""
    progress = None
    exit_codes: dict[str, int | None] = {}
    try:
        with Supervisor(first, log_dir=run_dir) as controllers:
            _print_pids(controllers, run_dir)
            if opts.low_level != "responder":  # (model + initial state: while children start)
                meter = HandErrorMeter(sc)
                target_msg = hand_target_message_factory(sc, meter.initial_poses)
                monitor.set_hand_tools(target_msg if sc.hand_targets else None, meter)
            roles = [s.name for s in first]
            if not monitor.wait_ready(roles, opts, lambda: bool(stop["signal"]), controllers):
                raise ChildFailedError("controllers not ready: " + monitor.last_wait_text)
            hl_log = run_dir / f"{opts.high_level}.log" if opts.high_level != "none" else None
            monitor.deliver_initial_events(lambda: bool(stop["signal"]), controllers, hl_log)
            with Supervisor([sim_spec], log_dir=run_dir) as sim:
                _print_pids(sim, run_dir, {**controllers.processes, **sim.processes})
                progress = _Progress(opts.progress, sc.duration_s, label)
                code, error = monitor.run_until_done(
                    opts, progress, lambda: stop["signal"], (controllers, sim)
                )
                progress.close()
                exit_codes.update(sim.stop())  # the sim first: nothing steps any more
            exit_codes.update(controllers.stop())
    except ChildFailedError as exc:
        code, error = 1, str(exc)
    except Exception as exc:  # a failure of bringup itself: the children stop, the summary says
        traceback.print_exc()
        code, error = 1, f"bringup failed: {type(exc).__name__}: {exc}"
    finally:
        if progress is not None:
            progress.close()
        for s, h in old.items():
            signal.signal(s, h)
        metrics = monitor.collector.m
        monitor.destroy_node()
        rclpy.try_shutdown(context=ctx)
    if stop["signal"]:
        code, error = 130, f"interrupted by signal {stop['signal']}"
    failed = check_expectations(metrics, sc.expect)
    if error:
        failed = [error, *failed]
    if failed and code == 0:
        code = 1
    if exit_codes:
        print(f"[bringup] children stopped, exit codes {exit_codes}", flush=True)
    print(format_summary(metrics, f"[bringup] summary of {label}:", failed), flush=True)
    summary = {
        "scenario": sc.name,
        "robot": sc.robot,
        "mode": opts.mode,
        "high_level": opts.high_level,
        "low_level": opts.low_level,
        "namespace": opts.namespace,
        "exit_code": code,
        "failed": failed,
        "children_exit_codes": exit_codes,
        **metrics.as_dict(),
    }
    out = opts.summary_json or run_dir / "summary.json"
    out.write_text(json.dumps(summary, indent=2, allow_nan=True))
    return code, metrics


def hand_target_message_factory(sc: Scenario, initial: dict[str, Any] | None = None) -> Any:
    """``(target, stamp_ns) -> PoseStamped`` in the wbc's frame 0 (``FRAME0_ID``); ``initial``:
    the initial hand poses (computed when not given)."""
    from wip_msgs_py.geometry import se3_to_position_quat
    from wip_msgs_py.values import PoseValue

    from wip_msgs_py import conversions as cv
    from wip_sim_bridge.scenario import hand_target_pose, initial_hand_poses

    initial = initial if initial is not None else initial_hand_poses(sc)

    def make(target: Any, stamp_ns: int) -> Any:
        position, wxyz = se3_to_position_quat(hand_target_pose(sc, target, initial))
        return cv.pose_to_msg(PoseValue(stamp_ns, FRAME0_ID, position, wxyz))

    return make


def _print_pids(sup: Supervisor, run_dir: Path, all_procs: dict | None = None) -> None:
    for name, proc in sup.processes.items():
        print(f"[bringup] started {name} (pid {proc.pid})", flush=True)
    procs = all_procs if all_procs is not None else sup.processes
    (run_dir / "children.json").write_text(json.dumps({n: p.pid for n, p in procs.items()}))


# --- command line ------------------------------------------------------------------------------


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


def _module(text: str) -> tuple[str, str]:
    role, sep, module = text.partition("=")
    if not sep or role not in NODE_MODULES or not module:
        raise argparse.ArgumentTypeError(f"expected ROLE=MODULE with ROLE in {list(NODE_MODULES)}")
    return role, module


def build_parser() -> argparse.ArgumentParser:
    """The ``bringup`` argument parser (importing nothing from ROS)."""
    parser = argparse.ArgumentParser(
        prog="bringup",
        description=__doc__.split("\n\n")[0],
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
    )


def main(args: list[str] | None = None) -> None:
    """``bringup`` entry point; exits with :func:`run`'s code."""
    argv = sys.argv[1:] if args is None else list(args)
    if "--ros-args" in argv:
        argv = argv[: argv.index("--ros-args")]
    opts = parse_options(argv)
    try:
        code, _ = run(opts)
    except ScenarioError as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        code = 2
    sys.exit(code)


if __name__ == "__main__":
    main()
