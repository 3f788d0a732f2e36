"""The figures of a run (ROS-free): :class:`Metrics`, filled by :class:`MetricsCollector` from a
stream of samples -- in bringup the converted contents of the stack's messages
(``/wip/com_state``, ``/odom``, ``/diagnostics``; stamps up to the duration), in the experiments
the ground truth of each tick (:func:`wip_sim_bridge.experiments.metrics.compute_metrics`) --, the
scenario's expectations and bringup's summary table.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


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
    watchdog_hold_trips: int = 0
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
        self.m.goal_error_m = float(np.hypot(x - gx, y - gy))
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
            self.m.watchdog_hold_trips = max(
                self.m.watchdog_hold_trips, _count(values.get("hold_trips", "0"))
            )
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
        (
            "watchdog hold/fallback",
            f"{m.watchdog_hold_trips} / {m.watchdog_fallback_trips} trips",
        ),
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
